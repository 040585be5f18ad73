"""The payload task's non-normalized generalized Nash equilibrium, written as a parametric MCP.

* :mod:`experts.game.model`: the layouts of the MCP vector and its parameters, and the game's equations
  (taken from :mod:`hrc_env.dynamics`);
* :mod:`experts.game.structure`: the KKT system of both players as an :class:`~experts.mcp.MCPProblem`,
  built once per ``(N, K, n_p)``;
* :mod:`experts.game.slack`: the soft obstacle constraint (the robot's slack, an exact penalty);
* :mod:`experts.game.screening`: the obstacles no plan of the horizon can reach, which a solve drops;
* :mod:`experts.game.solve`: :func:`solve_game`, one equilibrium from a measured state;
* :mod:`experts.game.rollout`: the plan of an unconverged iterate, made consistent (a late step's answer);
* :mod:`experts.game.oracles`: the two IPOPT references that verify the solver.
"""

from experts.game.slack import ObstacleSlack
from experts.game.solve import GameSolution, game_solver, solve_game
from experts.game.structure import GameStructure, build_game

__all__ = ["GameSolution", "GameStructure", "ObstacleSlack", "build_game", "game_solver", "solve_game"]
