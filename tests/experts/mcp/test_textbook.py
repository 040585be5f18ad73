"""The MCP solver on textbook problems with known solutions: a linear complementarity problem solved by hand
and the Nash–Cournot oligopoly of Murphy, Sherali & Soyster (Math. Program. 24, 1982).

Each solution is checked against the known one and, separately, by evaluating the problem's own ``F`` at it:
sign of the variables, sign of ``F``, and complementarity ``z·F = 0``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from experts.mcp import MCPProblem, MCPSolver, RowKind, SolverConfig
from tests.experts.mcp.test_solver import METHODS, assert_solution

COST = np.array([10.0, 8.0, 6.0, 4.0, 2.0])
"""Linear cost coefficients c_i of the five firms."""
SCALE = np.full(5, 5.0)
"""Cost scales L_i."""
ELASTICITY = np.array([1.2, 1.1, 1.0, 0.9, 0.8])
"""Cost exponents β_i."""
DEMAND = 1.1
"""Demand elasticity γ of the inverse demand p(Q) = 5000^{1/γ} Q^{-1/γ}."""
COURNOT = np.array([36.933, 41.818, 43.707, 42.659, 39.179])
"""The equilibrium outputs as reported by Harker (Math. Program. 41, 1988), to three decimals."""


def ncp(F: ca.SX, z: ca.SX, p: ca.SX) -> MCPProblem:
    n = z.shape[0]
    return MCPProblem(
        z=z, p=p, F=F, lower=np.zeros(n), upper=np.full(n, np.inf), row_kind=np.full(n, RowKind.COMPLEMENTARITY),
        n_primal=n,
    )  # fmt: skip


def check_ncp(z: np.ndarray, F: np.ndarray, tol: float = 1e-6) -> None:
    """The NCP conditions, each on its own: z ≥ 0, F ≥ 0 and z_i F_i = 0."""
    assert z.min() >= -tol
    assert F.min() >= -tol
    assert np.abs(z * F).max() <= tol * max(1.0, np.abs(z).max())


@pytest.mark.parametrize("method", METHODS)
def test_two_by_two_lcp_with_one_active_bound(method: str) -> None:
    """``0 ≤ z ⊥ Mz + q ≥ 0`` with M = [[2, 1], [1, 2]]: by hand, q = (−5, −6) gives z = (4/3, 7/3) (both
    positive, F = 0), and q = (1, −2) gives z = (0, 1) with F = (2, 0) (the first bound active)."""
    M = np.array([[2.0, 1.0], [1.0, 2.0]])
    z, q = ca.SX.sym("z", 2), ca.SX.sym("q", 2)
    solver = MCPSolver(ncp(ca.mtimes(ca.DM(M), z) + q, z, q), SolverConfig(codegen=False, method=method))
    for q_value, expected in (((-5.0, -6.0), (4 / 3, 7 / 3)), ((1.0, -2.0), (0.0, 1.0))):
        result = solver.solve(np.array(q_value))
        assert_solution(result)
        np.testing.assert_allclose(result.z, expected, atol=1e-7)
        check_ncp(result.z, M @ result.z + np.array(q_value))


def cournot(extra_costs: tuple[float, ...] = ()) -> tuple[MCPProblem, int]:
    """The firms' KKT system ``0 ≤ q_i ⊥ c_i'(q_i) − p(Q) − q_i p'(Q) ≥ 0`` (profit-maximising outputs),
    with optional extra firms of linear cost only (``c'(q) = c``)."""
    n = 5 + len(extra_costs)
    q = ca.SX.sym("q", n)
    Q = ca.sum1(q)
    price = 5000 ** (1 / DEMAND) * Q ** (-1 / DEMAND)
    slope = -price / (DEMAND * Q)
    marginal = [COST[i] + (q[i] / SCALE[i]) ** (1 / ELASTICITY[i]) for i in range(5)]
    marginal += [ca.SX(c) for c in extra_costs]
    F = ca.vertcat(*[marginal[i] - price - q[i] * slope for i in range(n)])
    return ncp(F, q, ca.SX.sym("unused", 1)), n


@pytest.mark.parametrize("method", METHODS)
def test_nash_cournot_oligopoly_matches_the_literature(method: str) -> None:
    problem, n = cournot()
    result = MCPSolver(problem, SolverConfig(codegen=False, method=method)).solve([0.0], np.full(n, 10.0))
    assert_solution(result)
    np.testing.assert_allclose(result.z, COURNOT, atol=1e-3)  # the reported digits
    F = np.asarray(ca.Function("F", [problem.z, problem.p], [problem.F])(result.z, 0.0)).ravel()
    check_ncp(result.z, F)
    assert np.all(result.z > 1.0)  # every firm produces: F = 0 is stationarity here


@pytest.mark.parametrize("method", METHODS)
def test_an_unprofitable_firm_produces_nothing_and_leaves_the_others_unchanged(method: str) -> None:
    """A sixth firm whose marginal cost (60) is above the equilibrium price (≈ 18) stays at its bound q = 0,
    with a strictly positive ``F`` (strict complementarity), and the five others keep their outputs."""
    problem, n = cournot(extra_costs=(60.0,))
    result = MCPSolver(problem, SolverConfig(codegen=False, method=method)).solve([0.0], np.full(n, 10.0))
    assert_solution(result)
    np.testing.assert_allclose(result.z[:5], COURNOT, atol=1e-3)
    assert abs(result.z[5]) <= 1e-8
    F = np.asarray(ca.Function("F", [problem.z, problem.p], [problem.F])(result.z, 0.0)).ravel()
    check_ncp(result.z, F)
    assert F[5] > 30.0  # 60 minus the price, which is about 18
