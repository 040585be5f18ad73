"""Experts of the payload task: the non-normalized GNE game, its MCP solver and the receding-horizon expert.

``solve_game`` solves the two-player non-normalized generalized Nash equilibrium of docs/formulation.md §2 from a
measured state (:func:`experts.game.solve.solve_game`); ``GNEExpert`` runs it in receding horizon
(:class:`experts.expert.GNEExpert`), with the paper's hard obstacle constraint or the soft one of
:mod:`experts.game.slack` (``ObstacleSlack``), and optionally estimating the human's responsibility online
(:mod:`experts.responsibility`, ``EstimatorConfig``).
"""

from experts.expert import GNEExpert
from experts.expert_stats import ExpertStats
from experts.game import GameSolution, GameStructure, ObstacleSlack, build_game, solve_game
from experts.responsibility import EstimatorConfig

__all__ = [
    "EstimatorConfig",
    "ExpertStats",
    "GNEExpert",
    "GameSolution",
    "GameStructure",
    "ObstacleSlack",
    "build_game",
    "solve_game",
]
