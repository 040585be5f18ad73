"""Experts of the payload task: the non-normalized GNE game, its MCP solver and the receding-horizon expert.

``solve_game`` solves the two-player non-normalized generalized Nash equilibrium of docs/formulation.md §2 from a
measured state (:func:`experts.game.solve.solve_game`); ``GNEExpert`` runs it in receding horizon
(:class:`experts.expert.GNEExpert`).
"""

from experts.expert import ExpertStats, GNEExpert
from experts.game import GameSolution, GameStructure, build_game, solve_game

__all__ = ["ExpertStats", "GNEExpert", "GameSolution", "GameStructure", "build_game", "solve_game"]
