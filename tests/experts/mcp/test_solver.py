"""Tests of the MCP solver (``experts.mcp.solver``): semismooth Newton, interior point, the ``auto`` combination."""

from __future__ import annotations

import math
import shutil
import time

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from experts.mcp import MCPProblem, MCPResult, MCPSolver, MCPStatus, RowKind, SolverConfig
from experts.mcp.problem import Counters

TOL = 1e-6
FAST = SolverConfig(codegen=False)  # interpreted kernels: build in milliseconds, same arithmetic
METHODS = ("semismooth", "interior", "auto")


# ----------------------------------------------------------------------------------------- helpers
def lcp(M: np.ndarray) -> MCPProblem:
    """``0 ≤ z ⊥ M z + q ≥ 0`` with ``q`` as the parameter."""
    n = M.shape[0]
    z, q = ca.SX.sym("z", n), ca.SX.sym("q", n)
    return MCPProblem(
        z=z,
        p=q,
        F=ca.mtimes(ca.DM(M), z) + q,
        lower=np.zeros(n),
        upper=np.full(n, np.inf),
        row_kind=np.full(n, RowKind.COMPLEMENTARITY),
        n_primal=n,
    )


def constructed_lcp(rng: np.random.Generator, M: np.ndarray, n_degenerate: int) -> tuple[np.ndarray, np.ndarray]:
    """``q`` such that a chosen ``z*`` solves the LCP: positive ``z*`` with ``F = 0``, zero ``z*`` with ``F > 0``,
    and ``n_degenerate`` rows with ``z* = F = 0``."""
    n = M.shape[0]
    order = rng.permutation(n)
    degenerate, active = order[:n_degenerate], order[n_degenerate : n_degenerate + (n - n_degenerate) // 2]
    z_star = rng.uniform(0.5, 2.0, n)
    w_star = rng.uniform(0.5, 2.0, n)
    z_star[active] = 0.0
    w_star[np.setdiff1d(np.arange(n), active)] = 0.0
    z_star[degenerate] = 0.0
    return w_star - M @ z_star, z_star


def assert_solution(result: MCPResult, tol: float = TOL) -> None:
    """Every residual separately (a wrong one cannot hide behind ``converged``)."""
    assert result.status is MCPStatus.CONVERGED, result.status
    assert result.residual <= tol
    assert result.stationarity <= 10 * tol
    assert result.feasibility <= 10 * tol
    assert result.complementarity <= 10 * tol


def kojima_shindo(x: ca.SX) -> ca.SX:
    """MCPLIB ``kojshin``: NCP with the solutions (1, 0, 3, 0) and (√6/2, 0, 0, 1/2)."""
    x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
    return ca.vertcat(
        3 * x1**2 + 2 * x1 * x2 + 2 * x2**2 + x3 + 3 * x4 - 6,
        2 * x1**2 + x1 + x2**2 + 3 * x3 + 2 * x4 - 2,
        3 * x1**2 + x1 * x2 + 2 * x2**2 + 2 * x3 + 3 * x4 - 1,
        x1**2 + 3 * x2**2 + 2 * x3 + 3 * x4 - 3,
    )


def josephy(x: ca.SX) -> ca.SX:
    """MCPLIB ``josephy``: NCP with the solution (√6/2, 0, 0, 1/2)."""
    x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
    return ca.vertcat(
        3 * x1**2 + 2 * x1 * x2 + 2 * x2**2 + x3 + 3 * x4 - 6,
        2 * x1**2 + x1 + x2**2 + 10 * x3 + 2 * x4 - 2,
        3 * x1**2 + x1 * x2 + 2 * x2**2 + 2 * x3 + 9 * x4 - 9,
        x1**2 + 3 * x2**2 + 2 * x3 + 3 * x4 - 3,
    )


def ncp(function, n: int = 4) -> MCPProblem:  # type: ignore[no-untyped-def]
    z, p = ca.SX.sym("z", n), ca.SX.sym("p", 1)
    return MCPProblem(
        z=z,
        p=p,
        F=function(z) + 0 * p,
        lower=np.zeros(n),
        upper=np.full(n, np.inf),
        row_kind=np.full(n, RowKind.COMPLEMENTARITY),
        n_primal=n,
    )


def box_qp(A: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> MCPProblem:
    """``min ½‖A x − y‖²`` over a box as an MCP with ``F = Aᵀ(A x − y)`` and ``y`` as the parameter."""
    m, n = A.shape
    x, y = ca.SX.sym("x", n), ca.SX.sym("y", m)
    return MCPProblem(
        z=x,
        p=y,
        F=ca.mtimes(ca.DM(A.T), ca.mtimes(ca.DM(A), x) - y),
        lower=lower,
        upper=upper,
        row_kind=np.full(n, RowKind.COMPLEMENTARITY),
        n_primal=n,
    )


# ----------------------------------------------------------------------------------------- LCPs
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n_degenerate", [0, 3])
@pytest.mark.parametrize("kind", ["monotone", "p_matrix"])
def test_constructed_lcp_recovers_known_solution(kind: str, n_degenerate: int, method: str) -> None:
    rng = np.random.default_rng(1 + n_degenerate)
    n = 12
    if kind == "monotone":  # positive definite symmetric part plus a skew part
        A = rng.normal(size=(n, n))
        S = rng.normal(size=(n, n))
        M = A @ A.T / n + 0.1 * np.eye(n) + (S - S.T)
    else:  # strictly row-diagonally dominant with positive diagonal: a (non-symmetric) P-matrix
        M = rng.uniform(-1.0, 1.0, (n, n))
        np.fill_diagonal(M, np.abs(M).sum(axis=1) + 0.5)
    q, z_star = constructed_lcp(rng, M, n_degenerate)
    result = MCPSolver(lcp(M), SolverConfig(codegen=False, method=method)).solve(q)
    assert_solution(result)
    np.testing.assert_allclose(result.z, z_star, atol=1e-5)
    assert np.all(result.z >= 0.0)  # projected into the box on exit


def test_fully_degenerate_lcp() -> None:
    """``q = 0``: ``z = 0`` with ``F = 0`` everywhere — every row sits on the FB kink."""
    M = np.array([[2.0, 1.0], [1.0, 2.0]])
    result = MCPSolver(lcp(M), FAST).solve(np.zeros(2), z0=np.array([1.0, 0.5]))
    assert_solution(result)
    np.testing.assert_allclose(result.z, 0.0, atol=1e-6)


# ----------------------------------------------------------------------------------------- nonlinear
@pytest.mark.parametrize("method", METHODS)
def test_kojima_shindo_reaches_one_of_its_two_solutions(method: str) -> None:
    solver = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False, method=method))
    solutions = [np.array([1.0, 0.0, 3.0, 0.0]), np.array([math.sqrt(6) / 2, 0.0, 0.0, 0.5])]
    for z0 in (np.zeros(4), np.ones(4), np.array([1.0, 0.0, 3.0, 0.0]) + 0.1):
        result = solver.solve([0.0], z0=z0)
        assert_solution(result)
        assert min(np.max(np.abs(result.z - s)) for s in solutions) < 1e-5


@pytest.mark.parametrize("method", METHODS)
def test_josephy_known_solution(method: str) -> None:
    result = MCPSolver(ncp(josephy), SolverConfig(codegen=False, method=method)).solve([0.0], z0=np.ones(4))
    assert_solution(result)
    # (1, 0, 3, 0) also solves it (F = (0, 31, 0, 4)); the interior point's central path reaches that one.
    expected = [1.0, 0.0, 3.0, 0.0] if method == "interior" else [math.sqrt(6) / 2, 0.0, 0.0, 0.5]
    np.testing.assert_allclose(result.z, expected, atol=1e-6)


def test_equality_qp_kkt_matches_linear_algebra() -> None:
    """``min ½xᵀQx + cᵀx s.t. A x = b`` as free primal + free multipliers; ``p = (c, b)``."""
    rng = np.random.default_rng(3)
    n, m = 8, 3
    B = rng.normal(size=(n, n))
    Q, A = B @ B.T + np.eye(n), rng.normal(size=(m, n))
    x, nu, p = ca.SX.sym("x", n), ca.SX.sym("nu", m), ca.SX.sym("p", n + m)
    c, b = p[:n], p[n:]
    F = ca.vertcat(ca.mtimes(ca.DM(Q), x) + c - ca.mtimes(ca.DM(A.T), nu), ca.mtimes(ca.DM(A), x) - b)
    kinds = np.r_[np.full(n, RowKind.STATIONARITY), np.full(m, RowKind.EQUALITY)]
    problem = MCPProblem(z=ca.vertcat(x, nu), p=p, F=F, lower=np.full(n + m, -np.inf),
                         upper=np.full(n + m, np.inf), row_kind=kinds, n_primal=n)  # fmt: skip
    cv, bv = rng.normal(size=n), rng.normal(size=m)
    result = MCPSolver(problem, SolverConfig(codegen=False, method="semismooth")).solve(np.r_[cv, bv])
    kkt = np.block([[Q, -A.T], [A, np.zeros((m, m))]])
    expected = np.linalg.solve(kkt, np.r_[-cv, bv])
    assert_solution(result)
    assert result.iterations == 1  # linear and free: one Newton step is exact
    np.testing.assert_allclose(result.primal, expected[:n], atol=1e-9)
    np.testing.assert_allclose(result.dual, expected[n:], atol=1e-9)


# ----------------------------------------------------------------------------------------- bounds
@pytest.mark.parametrize("method", METHODS)
def test_two_sided_and_one_sided_boxes_match_bounded_least_squares(method: str) -> None:
    rng = np.random.default_rng(4)
    m, n = 14, 8
    A = rng.normal(size=(m, n))
    lower = np.array([-0.2, -np.inf, 0.0, -0.1, -np.inf, -0.3, 0.0, -np.inf])
    upper = np.array([0.2, 0.1, np.inf, 0.1, np.inf, 0.3, 0.05, -0.05])  # two-sided, upper-only, lower-only
    solver = MCPSolver(box_qp(A, lower, upper), SolverConfig(codegen=False, method=method))
    for _ in range(3):
        y = 3.0 * rng.normal(size=m)
        result = solver.solve(y)
        reference = lsq_linear(A, y, bounds=(lower, upper), tol=1e-13, method="bvls").x
        assert_solution(result)
        np.testing.assert_allclose(result.z, reference, atol=1e-6)
        assert np.all(result.z >= lower) and np.all(result.z <= upper)
        assert np.any(np.isclose(result.z, upper)) and np.any(np.isclose(result.z, lower))


@pytest.mark.parametrize("method", METHODS)
def test_fixed_variable(method: str) -> None:
    A = np.eye(2)
    options = SolverConfig(codegen=False, method=method)
    result = MCPSolver(box_qp(A, np.array([0.5, -1.0]), np.array([0.5, 1.0])), options).solve([3.0, 0.2])
    assert_solution(result)
    np.testing.assert_allclose(result.z, [0.5, 0.2], atol=1e-9 if method == "semismooth" else 1e-6)


# ----------------------------------------------------------------------------------------- warm start
def test_warm_start_from_solution_and_determinism() -> None:
    solver = MCPSolver(ncp(josephy), FAST)
    cold = solver.solve([0.0], z0=np.ones(4))
    again = solver.solve([0.0], z0=np.ones(4))
    assert np.array_equal(cold.z, again.z) and cold.iterations == again.iterations
    assert cold.residual == again.residual
    warm = solver.solve([0.0], z0=cold.z)
    assert_solution(warm)
    assert warm.iterations == 0
    nudged = solver.solve([0.0], z0=cold.z + 1e-7)
    assert_solution(nudged)
    assert nudged.iterations <= 1


def test_parametric_resolve_reuses_the_build() -> None:
    rng = np.random.default_rng(5)
    M = rng.uniform(-1.0, 1.0, (6, 6))
    np.fill_diagonal(M, np.abs(M).sum(axis=1) + 0.5)
    solver = MCPSolver(lcp(M), FAST)
    assert solver.build_time > 0.0
    previous = None
    for _ in range(5):
        q, z_star = constructed_lcp(rng, M, 1)
        result = solver.solve(q, z0=previous)
        assert_solution(result)
        np.testing.assert_allclose(result.z, z_star, atol=1e-5)
        previous = result.z


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_pivots_of_a_previous_solve_are_an_input_like_the_warm_start(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A solve handed the pivots of an earlier one refactorises from them; with the same inputs it repeats exactly."""
    rng = np.random.default_rng(8)
    M = rng.uniform(-1.0, 1.0, (12, 12))
    np.fill_diagonal(M, np.abs(M).sum(axis=1) + 0.5)
    solver = MCPSolver(lcp(M), SolverConfig(cache_dir=str(tmp_path), method="semismooth"))
    assert solver.linear_solver == "lu"
    q1, _ = constructed_lcp(rng, M, 2)
    q2, z2 = constructed_lcp(rng, M, 2)
    first = solver.solve(q1, z0=np.zeros(12))
    assert_solution(first)
    assert first.pivots is not None
    carried = solver.solve(q2, z0=first.z, pivots=first.pivots)
    assert_solution(carried)
    np.testing.assert_allclose(carried.z, z2, atol=1e-6)
    solver.solve(q1, z0=np.ones(12))  # an unrelated solve in between changes nothing
    again = solver.solve(q2, z0=first.z, pivots=first.pivots)
    assert np.array_equal(again.z, carried.z) and again.iterations == carried.iterations
    fresh = solver.solve(q2, z0=first.z)  # without them: a factorisation, the same solution
    np.testing.assert_allclose(fresh.z, carried.z, atol=1e-8)


# ----------------------------------------------------------------------------------------- failures
def test_infeasible_lcp_returns_a_status() -> None:
    """``z ≥ 0, −z − 1 ≥ 0`` has no solution."""
    result = MCPSolver(lcp(-np.eye(2)), SolverConfig(codegen=False, max_iter=50)).solve([-1.0, -1.0])
    assert not result.converged
    assert result.status in (MCPStatus.LINE_SEARCH_FAILED, MCPStatus.STALLED, MCPStatus.MAX_ITERATIONS)
    assert result.residual > 1e-3 and result.feasibility > 1e-3


def _bounded_qp() -> MCPProblem:
    """KKT of ``min x² s.t. p₀ ≤ x ≤ p₁``: ``z = (x, λ₁, λ₂)``, infeasible when ``p₀ > p₁``."""
    z, p = ca.SX.sym("z", 3), ca.SX.sym("p", 2)
    F = ca.vertcat(2 * z[0] - z[1] + z[2], z[0] - p[0], p[1] - z[0])
    return MCPProblem(z=z, p=p, F=F, lower=np.array([-np.inf, 0.0, 0.0]), upper=np.full(3, np.inf),
                      row_kind=np.array([RowKind.STATIONARITY, RowKind.COMPLEMENTARITY, RowKind.COMPLEMENTARITY]),
                      n_primal=1)  # fmt: skip


@pytest.mark.parametrize("method", ("interior", "auto"))
def test_infeasible_constraints_end_early_as_infeasible(method: str) -> None:
    on = MCPSolver(_bounded_qp(), SolverConfig(codegen=False, method=method))
    off = MCPSolver(_bounded_qp(), SolverConfig(codegen=False, method=method, infeasible_multiplier=math.inf))
    for bounds in ([1.0, -1.0], [2.0, 1.9]):
        stopped, endless = on.solve(bounds), off.solve(bounds)
        assert stopped.status is MCPStatus.INFEASIBLE and stopped.iterations < 60
        assert stopped.feasibility > 0.01  # the iterate violates a bound ...
        assert not endless.converged and endless.iterations > 200  # ... and without the test the solve runs on
    feasible_on, feasible_off = on.solve([1.0, 3.0]), off.solve([1.0, 3.0])
    assert_solution(feasible_on)
    np.testing.assert_allclose(feasible_on.z, [1.0, 2.0, 0.0], atol=1e-6)  # x = 1, λ₁ = 2x
    assert np.array_equal(feasible_on.z, feasible_off.z)  # the test never touches a solve that converges


def test_nan_function_returns_numerical_error() -> None:
    z, p = ca.SX.sym("z", 2), ca.SX.sym("p", 1)
    problem = MCPProblem(z=z, p=p, F=ca.log(z) - p, lower=np.full(2, -np.inf), upper=np.full(2, np.inf),
                         row_kind=np.zeros(2, dtype=int), n_primal=2)  # fmt: skip
    solver = MCPSolver(problem, FAST)
    result = solver.solve([0.0])  # log(0) at the default start
    assert result.status is MCPStatus.NUMERICAL_ERROR and not result.converged
    recovered = solver.solve([0.0], z0=np.array([3.0, 0.2]))  # NaN trial points are backtracked
    assert_solution(recovered)
    np.testing.assert_allclose(recovered.z, 1.0, atol=1e-5)


# ----------------------------------------------------------------------------------------- validation
def test_bad_arguments_raise_value_error_naming_them() -> None:
    solver = MCPSolver(ncp(josephy), FAST)
    with pytest.raises(ValueError, match="p must have shape"):
        solver.solve([0.0, 1.0])
    with pytest.raises(ValueError, match="p must be finite"):
        solver.solve([math.nan])
    with pytest.raises(ValueError, match="z0 must have shape"):
        solver.solve([0.0], z0=np.zeros(3))
    with pytest.raises(ValueError, match="z0 must be finite"):
        solver.solve([0.0], z0=np.array([0.0, math.nan, 0.0, 0.0]))


@pytest.mark.parametrize(
    ("field", "value"),
    [("tol", 0.0), ("tol", math.nan), ("max_iter", 0), ("max_iter", 2.5), ("penalty", 1.5), ("armijo", 0.7),
     ("backtrack", 1.0), ("memory", 0), ("regularization", -1.0), ("lm_max", 1e-12), ("linear_solver", "nope"),
     ("codegen", 1), ("method", "newton"), ("ip_max_iter", 0), ("ip_proximal", -0.1), ("ip_retry", [1.0]),
     ("ip_mu0", 0.0), ("ip_switch", 1.0), ("polish_steps", -1), ("polish_from", 0.0), ("polish_shift", 0.0),
     ("warm_semismooth_iter", -1), ("cold_semismooth_iter", 1.5), ("infeasible_multiplier", 0.0),
     ("infeasible_multiplier", -1.0), ("infeasible_multiplier", True), ("infeasible_violation", 0.0),
     ("infeasible_violation", math.inf)],
)  # fmt: skip
def test_invalid_options(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        SolverConfig(**{field: value})  # type: ignore[arg-type]


def test_problem_validation() -> None:
    z, p = ca.SX.sym("z", 2), ca.SX.sym("p", 1)
    good = dict(z=z, p=p, F=z * p, lower=np.zeros(2), upper=np.ones(2), row_kind=np.full(2, 2), n_primal=2)
    MCPProblem(**good)  # type: ignore[arg-type]
    for change, message in [
        ({"lower": np.array([2.0, 0.0])}, "lower <= upper"),
        ({"upper": np.ones(3)}, "upper must have shape"),
        ({"F": ca.vertcat(z, z)}, "F must have shape"),
        ({"row_kind": np.array([0, 7])}, "row_kind"),
        ({"n_primal": 3}, "n_primal"),
        ({"F": z * ca.SX.sym("q")}, "F must depend on z and p only"),
    ]:
        with pytest.raises(ValueError, match=message):
            MCPProblem(**{**good, **change})  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------- codegen
@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_compiled_kernels_are_cached_and_agree(tmp_path) -> None:  # type: ignore[no-untyped-def]
    options = SolverConfig(codegen=True, cache_dir=str(tmp_path))
    compiled = MCPSolver(ncp(josephy), options)
    assert compiled.compiled
    libraries = sorted(tmp_path.glob("*.so"))
    assert len(libraries) == 2 and compiled.linear_solver == "lu"  # the kernels and the sparse LU
    again = MCPSolver(ncp(josephy), options)  # same source hash: loads, does not recompile
    assert sorted(tmp_path.glob("*.so")) == libraries and again.compiled
    a = compiled.solve([0.0], z0=np.ones(4))
    b = MCPSolver(ncp(josephy), FAST).solve([0.0], z0=np.ones(4))
    assert_solution(a)
    np.testing.assert_allclose(a.z, b.z, atol=1e-10)


# ----------------------------------------------------------------------------------------- interior point
def test_interior_point_on_equality_qp_needs_no_bounds() -> None:
    """Free rows only: the interior point is plain Newton; one step is exact."""
    rng = np.random.default_rng(3)
    n = 6
    B = rng.normal(size=(n, n))
    Q = B @ B.T + np.eye(n)
    x, c = ca.SX.sym("x", n), ca.SX.sym("c", n)
    problem = MCPProblem(z=x, p=c, F=ca.mtimes(ca.DM(Q), x) + c, lower=np.full(n, -np.inf),
                         upper=np.full(n, np.inf), row_kind=np.zeros(n, dtype=int), n_primal=n)  # fmt: skip
    cv = rng.normal(size=n)
    result = MCPSolver(problem, SolverConfig(codegen=False, method="interior", ip_proximal=0.0)).solve(cv)
    assert_solution(result)
    np.testing.assert_allclose(result.z, np.linalg.solve(Q, -cv), atol=1e-9)


def test_interior_point_is_deterministic_and_ignores_the_warm_flag() -> None:
    solver = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False, method="interior"))
    a = solver.solve([0.0], z0=np.ones(4), warm=True)
    b = solver.solve([0.0], z0=np.ones(4), warm=False)
    assert_solution(a)
    assert np.array_equal(a.z, b.z) and a.iterations == b.iterations and a.residual == b.residual


def test_auto_infeasible_problem_returns_a_status_within_the_iteration_budget() -> None:
    options = SolverConfig(codegen=False, max_iter=60, ip_max_iter=20, stall_iter=5)
    result = MCPSolver(lcp(-np.eye(2)), options).solve([-1.0, -1.0])
    assert not result.converged and result.residual > 1e-3
    assert 20 < result.iterations <= 61  # several phases ran, within the total budget (+1 for a polish)


def test_interior_first_skips_the_semismooth_lead(monkeypatch) -> None:
    """``interior_first`` starts an ``auto`` solve, warm or cold, with the interior point; semismooth stays last."""
    solver = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False))
    order: list[str] = []
    for name in ("_semismooth", "_interior_point"):
        original = getattr(solver, name)

        def spy(*args, _original=original, _name=name, **kwargs):
            order.append(_name)
            return _original(*args, **kwargs)

        monkeypatch.setattr(solver, name, spy)
    plain = solver.solve([0.0], z0=np.ones(4), warm=True)
    assert order[0] == "_semismooth"  # the default warm solve leads with semismooth Newton
    for warm in (True, False):
        order.clear()
        result = solver.solve([0.0], z0=np.ones(4), warm=warm, interior_first=True)
        assert_solution(result)
        assert order[0] == "_interior_point", warm
        np.testing.assert_allclose(result.z, plain.z, atol=1e-6)  # the same solution of this NCP
    interior = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False, method="interior"))
    a = interior.solve([0.0], z0=np.ones(4), interior_first=True)
    b = interior.solve([0.0], z0=np.ones(4))
    assert np.array_equal(a.z, b.z) and a.iterations == b.iterations  # the other methods ignore it


def test_the_deadline_check_stops_before_a_stretch_that_would_overrun(monkeypatch) -> None:
    """``Counters.expired`` predicts the next stretch from the longest one seen (a fake clock, 1 s per check)."""
    import experts.mcp.problem as problem_module
    from experts.mcp.problem import Counters

    clock = iter([0.0, 1.0, 2.0, 4.0, 5.0, 6.0, 7.0, 8.5])
    monkeypatch.setattr(problem_module.time, "perf_counter", lambda: next(clock))
    counters = Counters(deadline=8.0)
    # the stretches are 1, 1, 2, 1, 1, 1 s: at t = 6 the longest seen (2 s) would end at 8, within the deadline;
    # at t = 7 it would end at 9, past it, so the check says stop although the deadline itself is 1 s away
    assert [counters.expired() for _ in range(6)] == [False] * 6
    assert counters.expired()
    assert not Counters().expired()  # no deadline: never expired, and no clock read (the fake clock has one left)
    assert next(clock) == 8.5


def test_a_phase_starts_only_if_its_first_stretch_fits(monkeypatch) -> None:
    """``Counters.begin``: the first stretch of a phase is predicted from ``ahead`` (earlier solves), recorded
    apart from the general stretches, and the solve's first stretch counts from ``started`` (a fake clock)."""
    import experts.mcp.problem as problem_module
    from experts.mcp.problem import Counters

    clock = iter([3.0, 3.5, 5.0, 5.25, 5.5, 9.0])
    monkeypatch.setattr(problem_module.time, "perf_counter", lambda: next(clock))
    counters = Counters(deadline=10.0, started=2.0)
    assert not counters.expired()  # t = 3: the first stretch, 1 s from the start, is the longest so far
    assert not counters.begin("interior", ahead=1.5)  # t = 3.5: 1.5 s ahead ends at 5, within the deadline
    assert not counters.expired()  # t = 5: the phase's first stretch, 1.5 s, is not a general one
    assert counters.first_stretches == {"interior": 1.5}
    assert not counters.expired()  # t = 5.25: the longest general stretch is still 1 s (5.25 + 1 < 10)
    assert counters.begin("semismooth", ahead=5.0)  # t = 5.5: 5 s ahead would end past the deadline
    assert counters.expired()  # t = 9: the 3.5 s since t = 5.5 is general; 9 + 3.5 > 10
    assert not Counters().begin("interior", ahead=1e9)  # no deadline: never refused, and no clock read


def test_a_solve_remembers_the_first_stretch_of_its_phases() -> None:
    """Under a time limit the solver keeps each phase's longest first stretch across solves, decaying; a solve
    that an earlier one says cannot fit a phase does not start it."""
    from experts.mcp.solver import FIRST_STRETCH_DECAY

    solver = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False, cold_semismooth_iter=2))
    free = solver.solve([0.0], z0=np.full(4, 3.0), warm=False)
    assert solver._first_stretch == {}  # without a limit nothing is timed
    timed = solver.solve([0.0], z0=np.full(4, 3.0), warm=False, time_limit=60.0)
    assert_solution(timed)
    assert np.array_equal(timed.z, free.z) and timed.iterations == free.iterations  # the limit never bit
    assert solver._first_stretch.keys() == {"interior"} and solver._first_stretch["interior"] > 0
    solver._first_stretch["interior"] = 1e3  # an earlier solve's interior point took 1000 s to its first check
    late = solver.solve([0.0], z0=np.full(4, 3.0), warm=False, time_limit=60.0)
    assert late.status is MCPStatus.TIME_LIMIT and late.iterations == 2  # the capped lead only
    assert solver._first_stretch["interior"] == pytest.approx(FIRST_STRETCH_DECAY * 1e3)


def _expired() -> Counters:
    """Counters whose deadline has passed: every check says stop."""
    return Counters(deadline=time.perf_counter() - 1.0)


def test_a_line_search_stops_between_trials_at_the_deadline() -> None:
    """A step far too long fails its unit trial; past the deadline the search stops there with ``z`` unchanged,
    without one the same search backtracks to an accepted point."""
    solver = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False))
    newton = solver._semismooth_newton
    outcomes = []
    for counters in (_expired(), Counters()):
        newton.z[:] = 1.0
        assert newton._system()
        psi, gradient = float(newton._system.out[3][0]), newton._system.out[2].copy()
        direction = -1e3 * gradient
        outcomes.append(newton._line_search(direction, float(gradient @ direction), psi, counters))
        outcomes.append((newton.z.copy(), counters.fevals))
    (late, (z_late, fevals_late)), (free, (z_free, fevals_free)) = outcomes[:2], outcomes[2:]
    assert late is MCPStatus.TIME_LIMIT and np.array_equal(z_late, np.ones(4)) and fevals_late == 1
    assert isinstance(free, tuple) and free[0] < psi and fevals_free > 1 and not np.array_equal(z_free, np.ones(4))


def test_a_step_tries_no_other_direction_past_the_deadline(monkeypatch) -> None:
    solver = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False))
    newton = solver._semismooth_newton
    monkeypatch.setattr(newton, "_newton_direction", lambda: None)  # the Newton system fails
    calls: list[str] = []

    class Spy:  # a direction kernel that records being asked
        def __call__(self) -> bool:
            calls.append("asked")
            return False

    monkeypatch.setattr(newton, "_lm", Spy())
    monkeypatch.setattr(newton, "_gradient", Spy())
    newton.z[:] = 1.0
    counters = _expired()
    assert newton._step(1.0, 1.0, counters) is MCPStatus.TIME_LIMIT
    assert counters.fallback == 1 and calls == []
    # and a run that meets it reports the time limit, not a failed line search
    status, iterations = newton.run(_expired_after_one_check(), 10)
    assert status is MCPStatus.TIME_LIMIT and iterations == 1


def _expired_after_one_check() -> Counters:
    """Counters that let one iteration start, then expire."""

    class OneCheck(Counters):
        def expired(self) -> bool:
            self.checks = getattr(self, "checks", 0) + 1
            return self.checks > 1

    return OneCheck(deadline=time.perf_counter() + 60.0)


def test_the_polish_takes_no_step_past_the_deadline() -> None:
    solver = MCPSolver(ncp(kojima_shindo), SolverConfig(codegen=False))
    solution = solver.solve([0.0], z0=np.ones(4))
    assert_solution(solution)
    steps = []
    for counters in (_expired(), Counters()):
        solver._z[:] = solution.z + 1e-4  # near the solution: a polish would take steps
        natural = solver._polisher.run(1e-12, 5, counters)
        steps.append((counters.newton, natural))
    (late_steps, late_natural), (free_steps, free_natural) = steps
    assert late_steps == 0 and free_steps > 0 and free_natural < late_natural
