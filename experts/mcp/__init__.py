"""A general solver of parametric mixed complementarity problems (MCPs), built once and solved many times.

Nothing here knows the payload task: a model hands over an :class:`MCPProblem` (CasADi symbols for ``z``,
``p`` and ``F(z; p)`` with box bounds), :class:`MCPSolver` compiles its kernels once and solves it for any
parameters, and every solve returns an :class:`MCPResult` with a status, never an exception.

* :mod:`experts.mcp.problem`: the problem, the solver configuration, statuses and results;
* :mod:`experts.mcp.solver`: :class:`MCPSolver` and its method selection;
* :mod:`experts.mcp.interior`: the primal-dual interior point and the min-map Newton polish;
* :mod:`experts.mcp.semismooth`: semismooth Newton on the penalised Fischer–Burmeister function;
* :mod:`experts.mcp.lu`: the sparse LU of the Newton systems (refactorised while its pivots hold);
* :mod:`experts.mcp.kernels`: compiled CasADi kernels with zero-copy calls and an on-disk cache.
"""

from experts.mcp.problem import METHODS, MCPProblem, MCPResult, MCPStatus, RowKind, SolverConfig
from experts.mcp.solver import MCPSolver

__all__ = ["METHODS", "MCPProblem", "MCPResult", "MCPSolver", "MCPStatus", "RowKind", "SolverConfig"]
