"""Experts of the payload task: the non-normalized GNE game (:mod:`experts.game`) and its MCP solver.

``solve_game`` solves the two-player non-normalized generalized Nash equilibrium of SPEC §2 from a
measured state; see :func:`experts.game.solve_game`.
"""

from experts.game import GameSolution, GameStructure, build_game, solve_game

__all__ = ["GameSolution", "GameStructure", "build_game", "solve_game"]
