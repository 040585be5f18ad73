"""The non-normalized GNE game: layout, one model, F assembly, oracles, analytic case, caching, validation.

Every solver test checks stationarity, feasibility and complementarity separately. Instances come from
``random_scenario`` with an explicit generator; the starts are at rest on the band, so the velocities are
perturbed within the limits to make the instances non-trivial.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.optimize import brentq

from experts import GameSolution, build_game, solve_game
from experts.game import game_solver
from experts.game.oracles import unilateral_deviation, weighted_nlp
from experts.mcp import MCPStatus, RowKind, SolverConfig
from hrc_env import dynamics
from hrc_env.scenarios import paper_scenario, random_scenario

OPTIONS = SolverConfig(codegen=False, tol=1e-9)
"""Interpreted kernels (no gcc compilation in the default test run) and a tolerance tightened from the 1e-6
default: the KKT system is ill-conditioned (slack weight λ_s = 1e3), so a 1e-6 natural residual leaves the
plan ~3e-5 m from the exact equilibrium, more than the oracles' 1e-5 m."""
TOL = 1e-9
"""The natural-residual tolerance of :data:`OPTIONS`."""
SLOTS = 3
"""Every random instance is padded to 3 obstacle slots; the solutions are checked in that layout (the screened
solve of :mod:`experts.game.screening` embeds its smaller game's solution in it)."""


def _instance(seed: int, n_obstacles: int | None = None) -> dict:
    rng = np.random.default_rng(seed)
    count = int(rng.integers(0, 4)) if n_obstacles is None else n_obstacles
    scenario = random_scenario(rng, n_obstacles=count)
    x0 = scenario.initial_state()
    x0[:, 2:] = rng.uniform(-0.4, 0.4, (2, 2))
    return {
        "x0": x0,
        "targets": scenario.targets(3.0),
        "obstacles": scenario.obstacles,
        "alpha": float(rng.uniform(0.05, 0.95)),
        "beta": float(rng.uniform(0.05, 0.95)),
    }


def _solve(inst: dict, *, beta: float | None = None, **kwargs: object) -> GameSolution:
    kwargs = {"max_obstacles": SLOTS, "solver": OPTIONS, **kwargs}
    return solve_game(inst["x0"], inst["targets"], inst["obstacles"], inst["alpha"], beta, **kwargs)


def _assert_kkt(sol: GameSolution, tol: float = TOL) -> None:
    """Converged, and each condition checked separately (solver's numbers and our own re-evaluation)."""
    assert sol.converged, (sol.status, sol.residual)
    ours = sol.structure.residuals(sol.z, sol.parameters)
    for name in ("stationarity", "feasibility", "complementarity"):
        assert getattr(sol, name) <= tol, (name, getattr(sol, name))
        assert ours[name] <= tol, (name, ours[name])
    assert ours["natural"] == pytest.approx(sol.residual, abs=1e-12)


# ============================================================================================ layout
@pytest.mark.parametrize(("K", "n"), [(0, 270), (1, 380), (3, 600)])
def test_layout_sizes_bounds_and_row_kinds(K: int, n: int) -> None:
    s = build_game(10, K, 10)
    N, m0 = 10, 20 + K * 110
    assert s.n == n == 27 * N + K * N * 11
    assert s.n_primal == 13 * N and s.n_shared == m0
    kinds = s.problem.row_kind
    assert np.sum(kinds == RowKind.STATIONARITY) == 12 * N
    assert np.sum(kinds == RowKind.EQUALITY) == 8 * N
    assert np.sum(kinds == RowKind.COMPLEMENTARITY) == N + 4 * N + m0
    bounded = np.isfinite(s.problem.lower)
    np.testing.assert_array_equal(bounded, kinds == RowKind.COMPLEMENTARITY)
    assert np.all(s.problem.lower[bounded] == 0) and np.all(np.isinf(s.problem.upper))
    assert s.build_time > 0


def test_trajectories_include_the_initial_state_and_initial_guess_satisfies_dynamics() -> None:
    inst = _instance(3)
    s = build_game(10, SLOTS, 10)
    p = s.parameters(inst["x0"], inst["targets"], inst["obstacles"], 0.3)
    z = s.initial_guess(p)
    tr = s.trajectories(z, p)
    assert tr["positions"].shape == (2, 11, 2) and tr["velocities"].shape == (2, 11, 2)
    assert tr["accelerations"].shape == (2, 10, 2) and tr["slack"].shape == (10,)
    np.testing.assert_array_equal(tr["positions"][:, 0], inst["x0"][:, :2])
    np.testing.assert_array_equal(tr["velocities"][:, 0], inst["x0"][:, 2:])
    F = s.residual_vector(z, p)
    np.testing.assert_allclose(F[s.problem.row_kind == RowKind.EQUALITY], 0.0, atol=1e-12)


# ============================================================================================ one model
def test_game_rows_agree_with_the_numpy_model() -> None:
    """Evaluate the compiled game at a random primal and recompute every row with hrc_env.dynamics on numpy."""
    rng = np.random.default_rng(11)
    inst = _instance(5, n_obstacles=2)
    N, n_p = 10, 10
    s = build_game(N, SLOTS, n_p)
    dt, d, eps, lam_a, lam_s = 0.13, 2.7, 0.07, 0.2, 50.0
    v_max, a_max = (1.2, 2.5), (4.0, 20.0)
    p = s.parameters(
        inst["x0"], inst["targets"], inst["obstacles"], 0.3, 0.6, dt=dt, payload_length=d, band_tolerance=eps,
        lambda_a=lam_a, lambda_s=lam_s, v_max=v_max, a_max=a_max,
    )  # fmt: skip
    w = rng.normal(size=s.n_primal)
    w[-N:] = np.abs(w[-N:])
    out = dict(zip(("J1", "J2", "h1", "h2", "g1", "g2", "g"), s.model(w, p), strict=True))
    out = {k: np.asarray(v).ravel() for k, v in out.items()}
    tr = s.trajectories(w, p)
    x, v, a, slack = tr["positions"], tr["velocities"], tr["accelerations"], tr["slack"]
    for i in range(2):
        nxt_x, nxt_v = dynamics.step(x[i, :-1], v[i, :-1], a[i], dt)
        h = np.concatenate([(x[i, 1:] - nxt_x) / dt, (v[i, 1:] - nxt_v) / dt], axis=1)  # (N, 4)
        np.testing.assert_allclose(out[f"h{i + 1}"], h.ravel(), atol=1e-12)
        speed = dynamics.speed_constraint(v[i, 1:], v_max[i]) / (2 * v_max[i])
        accel = dynamics.acceleration_constraint(a[i], a_max[i]) / (2 * a_max[i])
        np.testing.assert_allclose(out[f"g{i + 1}"], np.r_[speed, accel], atol=1e-12)
        cost = dynamics.tracking_cost(x[i, 1:], inst["targets"][i]).sum() + dynamics.effort_cost(a[i], lam_a).sum()
        cost += lam_s * np.sum(slack**2) if i == 1 else 0.0
        assert out[f"J{i + 1}"][0] == pytest.approx(cost, rel=1e-12)
    lower, upper = dynamics.band_constraints(x[0, 1:], x[1, 1:], slack, d, eps)
    np.testing.assert_allclose(out["g"][: 2 * N], np.stack([lower, upper], axis=1).ravel() / (2 * d), atol=1e-12)
    obstacle_rows = out["g"][2 * N :].reshape(SLOTS, N, n_p + 1)
    for j, (cx, cy, r) in enumerate(inst["obstacles"]):
        clearance = dynamics.sampled_clearance(x[0, 1:], x[1, 1:], np.array([cx, cy]), r, n_p)
        np.testing.assert_allclose(obstacle_rows[j], clearance / (2 * r), atol=1e-12)
    np.testing.assert_array_equal(obstacle_rows[len(inst["obstacles"]) :], 1.0)  # absent slots: constant 1 ≥ 0


# ============================================================================================ F assembly
def test_f_assembly_at_the_ipopt_kkt_point() -> None:
    """At IPOPT's primal-dual solution of the weighted NLP (β = α), mapped to the MCP, F is ~0.

    Stationarity and feasibility are at rounding level; the natural residual is limited by IPOPT's
    interior-point complementarity (≈ √μ_final on weakly active rows).
    """
    nlp = weighted_nlp(10, SLOTS, 10)
    s = nlp.structure
    worst = dict.fromkeys(("natural", "stationarity", "feasibility", "complementarity"), 0.0)
    naturals = []
    for seed in range(30):
        inst = _instance(seed)
        p = s.parameters(inst["x0"], inst["targets"], inst["obstacles"], inst["alpha"])
        result = nlp.solve(p, inst["alpha"])
        assert result.success, (seed, result.status)
        z = nlp.to_mcp(result.w, result.lam_g, p, inst["alpha"])
        res = s.residuals(z, p)
        naturals.append(res["natural"])
        worst = {k: max(worst[k], res[k]) for k in worst}
    print(f"\nF at the IPOPT KKT points: worst of 30 {worst}, median natural {np.median(naturals):.1e}")
    assert worst["stationarity"] <= 1e-10, worst
    assert worst["feasibility"] <= 1e-9, worst
    assert np.median(naturals) <= 5e-8, naturals
    assert worst["complementarity"] <= 1e-6, worst  # min(λ, g) ~ √(λ·g) on weakly active rows
    assert worst["natural"] <= 1e-6, worst


# ============================================================================================ oracle 1
def test_oracle_weighted_nlp_matches_the_mcp_on_50_random_instances() -> None:
    """β = α: the game and ``min J_1/α + J_2/(1−α)`` from the same initial guess reach the same plan.

    Instances where either solver fails are skipped (and counted); if both converge to different local
    solutions, both must pass the unilateral-deviation oracle. 50 instances where both converged are required.
    """
    nlp = weighted_nlp(10, SLOTS, 10)
    s = nlp.structure
    stats = {"matched": 0, "different_local": 0, "mcp_failed": 0, "nlp_failed": 0}
    for seed in range(1000, 1200):
        inst = _instance(seed)
        sol = _solve(inst)
        reference = nlp.solve(sol.parameters, inst["alpha"])
        if not sol.converged:
            stats["mcp_failed"] += 1
            continue
        if not reference.success:
            stats["nlp_failed"] += 1
            continue
        _assert_kkt(sol)
        tr = s.trajectories(reference.w, sol.parameters)
        gap = max(np.max(np.abs(tr[k] - getattr(sol, k))) for k in ("positions", "velocities", "accelerations"))
        if gap <= 1e-5:
            stats["matched"] += 1
        else:
            stats["different_local"] += 1
            print(f"seed {seed}: MCP and NLP differ by {gap:.2e}")
            z_nlp = nlp.to_mcp(reference.w, reference.lam_g, sol.parameters, inst["alpha"])
            assert s.residuals(z_nlp, sol.parameters)["natural"] <= 1e-6
            for z in (sol.z, z_nlp):
                for player in (1, 2):
                    dev = unilateral_deviation(s, z, sol.parameters, player)
                    assert dev.moved <= 1e-5 and dev.improvement <= 1e-8, (seed, player, dev.moved, dev.improvement)
        if stats["matched"] + stats["different_local"] == 50:
            break
    print(f"\noracle 1 (weighted NLP): {stats}")
    assert stats["matched"] + stats["different_local"] == 50, stats
    assert stats["matched"] >= 45, stats


# ============================================================================================ oracle 2
@pytest.mark.parametrize("seed", range(8))
def test_oracle_unilateral_deviation_with_beta_different_from_alpha(seed: int) -> None:
    inst = _instance(2000 + seed, n_obstacles=1 + seed % 3)
    sol = _solve(inst, beta=inst["beta"])
    _assert_kkt(sol)  # converged (a failed solve fails the test: no seed may be skipped)
    for player in (1, 2):
        dev = unilateral_deviation(sol.structure, sol.z, sol.parameters, player)
        assert dev.nlp.success, dev.nlp.status
        assert dev.moved <= 1e-5, (player, dev.moved)
        assert dev.improvement <= 1e-8, (player, dev.improvement)


def test_oracle_unilateral_deviation_on_the_paper_obstacle_scenario() -> None:
    scenario = paper_scenario(2)
    sol = solve_game(scenario.initial_state(), scenario.targets(3.0), scenario.obstacles, 0.1, 0.05, solver=OPTIONS)
    _assert_kkt(sol)
    for player in (1, 2):
        dev = unilateral_deviation(sol.structure, sol.z, sol.parameters, player)
        assert dev.moved <= 1e-5 and dev.improvement <= 1e-8, (player, dev.moved, dev.improvement)


def test_beta_changes_the_equilibrium_only_through_the_obstacle_weights() -> None:
    inst = _instance(6, n_obstacles=1)  # its obstacle constraint is active (most random instances' are not)
    low, high = _solve(inst, beta=0.2), _solve(inst, beta=0.8)
    _assert_kkt(low)
    _assert_kkt(high)
    assert low.multipliers["obstacle"].max() > 1e-3  # an active obstacle row: β has something to act on
    assert np.abs(low.positions - high.positions).max() > 1e-3  # and the equilibrium moves with it
    # β is exactly the weight of the obstacle rows: the same per-row weights, given explicitly, agree
    s = low.structure
    w1 = np.r_[np.full(2 * s.horizon, inst["alpha"]), np.full(s.n_shared - 2 * s.horizon, 0.2)]
    np.testing.assert_allclose(_solve(inst, weights=(w1, 1 - w1)).z, low.z, atol=1e-12)
    # and without an obstacle β has no row to act on
    free = _instance(6, n_obstacles=0)
    np.testing.assert_array_equal(_solve(free, beta=0.2).z, _solve(free, beta=0.8).z)


# ============================================================================================ analytic case
def _one_step_band_game(alpha: float, T: float, c: float, lam_a: float, lam_s: float, d: float, eps: float):
    """N = 1, players at rest on a line pulling apart: hand-derived KKT with the upper band active.

    With ``a_1`` (human, along −u) and ``a_2`` (robot, along +u), ``D = d + c(a_1 + a_2)``, the scaled upper
    band ``G = ((d+ε)² + s − D²)/(2d)`` and ``q = σDc/d``: stationarity gives
    ``a_i = (2cT − w_i q)/(2c² + 2λ_a)``, the slack row ``s = (1−α)σ/(4dλ_s)``, so ``D(σ)`` is explicit and σ
    solves the monotone scalar equation ``D(σ)² = (d+ε)² + s(σ)``.
    """
    k = 2 * c * c + 2 * lam_a

    def distance(sigma: float) -> float:
        return (d + 4 * c * c * T / k) / (1 + sigma * c * c / (d * k))

    sigma = brentq(lambda sg: distance(sg) ** 2 - (d + eps) ** 2 - (1 - alpha) * sg / (4 * d * lam_s), 0.0, 1e6)
    D = distance(sigma)
    q = sigma * D * c / d
    return {"a1": (2 * c * T - alpha * q) / k, "a2": (2 * c * T - (1 - alpha) * q) / k, "sigma": sigma, "D": D,
            "s": (1 - alpha) * sigma / (4 * d * lam_s)}  # fmt: skip


@pytest.mark.parametrize("alpha", [0.1, 0.5, 0.8])
def test_analytic_one_step_game_with_the_band_active(alpha: float) -> None:
    dt, lam_a, lam_s, d, eps, T = 0.5, 0.01, 1e3, 3.0, 0.05, 0.3
    c = 0.5 * dt * dt
    theta = 0.7
    u = np.array([math.cos(theta), math.sin(theta)])
    x0 = np.array([[0.0, 0.0, 0.0, 0.0], [*(d * u), 0.0, 0.0]])
    targets = np.stack([-T * u, (d + T) * u])
    sol = solve_game(
        x0, targets, np.zeros((0, 3)), alpha, horizon=1, dt=dt, lambda_a=lam_a, lambda_s=lam_s, solver=OPTIONS
    )
    _assert_kkt(sol)
    ref = _one_step_band_game(alpha, T, c, lam_a, lam_s, d, eps)
    a1, a2 = sol.accelerations[0, 0], sol.accelerations[1, 0]
    np.testing.assert_allclose(a1, -ref["a1"] * u, atol=1e-7)
    np.testing.assert_allclose(a2, ref["a2"] * u, atol=1e-7)
    assert sol.slack[0] == pytest.approx(ref["s"], abs=1e-9)
    band = sol.multipliers["band"][0]
    assert band[0] == pytest.approx(0.0, abs=1e-9) and band[1] == pytest.approx(ref["sigma"], rel=1e-6)
    # Stationarity of each player along u, by hand, at the solver's point.
    dist = float(np.linalg.norm(sol.positions[0, 1] - sol.positions[1, 1]))
    assert dist == pytest.approx(ref["D"], abs=1e-8)
    sigma, na1, na2 = band[1], -float(a1 @ u), float(a2 @ u)
    for w, a in ((alpha, na1), (1 - alpha, na2)):
        assert -2 * c * (T - c * a) + 2 * lam_a * a + w * sigma * dist * c / d == pytest.approx(0.0, abs=1e-6)
    assert 2 * lam_s * sol.slack[0] - (1 - alpha) * sigma / (2 * d) == pytest.approx(0.0, abs=1e-6)
    # Feasibility: the upper band is active, the lower band and the limits are slack.
    upper = ((d + eps) ** 2 + sol.slack[0] - dist * dist) / (2 * d)
    assert upper == pytest.approx(0.0, abs=1e-8) and dist > d - eps
    assert np.linalg.norm(sol.velocities[:, 1], axis=1).max() < 1.5 and np.linalg.norm(a2) < 5.0
    # Complementarity: inactive limits carry no multiplier; the active band and the slack do.
    for group in ("speed", "acceleration"):
        np.testing.assert_allclose(sol.multipliers[group], 0.0, atol=1e-9)
    assert sigma > 0 and sol.slack[0] > 0
    # Responsibility: the human (weight α) gets closer to its target than the robot when α < ½.
    assert np.sign(na1 - na2) == np.sign(0.5 - alpha) or abs(alpha - 0.5) < 1e-12


def test_analytic_one_step_game_unconstrained_translation() -> None:
    """Same displacement for both: the band stays exactly at d, every multiplier is 0, a closed form."""
    dt, lam_a = 0.1, 0.1
    c = 0.5 * dt * dt
    x0 = np.array([[1.0, 2.0, 0.3, -0.2], [4.0, 2.0, 0.3, -0.2]])
    shift = np.array([2.0, -1.0])
    targets = x0[:, :2] + shift
    sol = solve_game(x0, targets, np.zeros((0, 3)), 0.3, horizon=1, dt=dt, lambda_a=lam_a, solver=OPTIONS)
    _assert_kkt(sol)
    e = x0[:, :2] + dt * x0[:, 2:] - targets
    np.testing.assert_allclose(sol.accelerations[:, 0], -c * e / (c * c + lam_a), atol=1e-9)
    assert sol.slack[0] == pytest.approx(0.0, abs=1e-12)
    for group, values in sol.multipliers.items():
        if group != "dynamics":
            np.testing.assert_allclose(values, 0.0, atol=1e-9, err_msg=group)


# ============================================================================================ warm start & cache
def test_warm_start_from_a_solution_and_shift() -> None:
    inst = _instance(21, n_obstacles=1)
    cold = _solve(inst)
    _assert_kkt(cold)
    again = _solve(inst, warm_start=cold)
    assert again.iterations == 0 and again.converged
    np.testing.assert_array_equal(again.z, cold.z)
    # Next receding-horizon step: measured state = the predicted x(1); the shifted plan warm-starts it.
    s = cold.structure
    x1 = np.concatenate([cold.positions[:, 1], cold.velocities[:, 1]], axis=1)
    shifted = cold.shifted()
    p_next = s.parameters(x1, inst["targets"], inst["obstacles"], inst["alpha"])
    F = s.residual_vector(shifted, p_next)
    np.testing.assert_allclose(F[s.problem.row_kind == RowKind.EQUALITY], 0.0, atol=1e-10)  # dynamics-consistent
    np.testing.assert_array_equal(s.trajectories(shifted, p_next)["positions"][:, 1:-1], cold.positions[:, 2:])
    warm = solve_game(x1, inst["targets"], inst["obstacles"], inst["alpha"], max_obstacles=SLOTS, solver=OPTIONS,
                      warm_start=shifted)  # fmt: skip
    fresh = solve_game(x1, inst["targets"], inst["obstacles"], inst["alpha"], max_obstacles=SLOTS, solver=OPTIONS)
    _assert_kkt(warm)
    assert warm.iterations < fresh.iterations
    np.testing.assert_allclose(warm.positions, fresh.positions, atol=1e-5)


@pytest.mark.parametrize("soft", [False, True])
def test_the_shift_advances_every_block_by_one_step(soft: bool) -> None:
    """``shift`` against its definition, block by block: step ``k`` takes step ``k + 1``, the last step repeats,
    except the last positions and velocities, which follow the dynamics with the last acceleration."""
    structure = build_game(4, 2, 3, soft)
    z = np.random.default_rng(0).normal(size=structure.n)
    before = z.copy()
    shifted = structure.shift(z, 0.1)
    np.testing.assert_array_equal(z, before)  # the input is not modified
    zl = structure.z_layout
    horizon_axis = {"mu1": 0, "mu2": 0, "lam1": 1, "lam2": 1, "band": 0, "obstacle": 1, "s": 0, "t": 1}
    for name in zl.offsets:
        block, out = zl.get(z, name), zl.get(shifted, name)
        axis = horizon_axis.get(name, 0)
        expected = np.concatenate([np.delete(block, 0, axis), np.take(block, [-1], axis)], axis)
        if name[0] in "xv":
            i = name[1]
            x_last, v_last = dynamics.step(zl.get(z, f"x{i}")[-1], zl.get(z, f"v{i}")[-1], zl.get(z, f"a{i}")[-1], 0.1)
            expected[-1] = x_last if name[0] == "x" else v_last
        np.testing.assert_array_equal(out, expected, err_msg=name)
    assert set(zl.offsets) == {*horizon_axis, "x1", "v1", "a1", "x2", "v2", "a2"} - ({"t"} if not soft else set())


def test_same_structure_reuses_the_compiled_problem_and_solver() -> None:
    inst = _instance(4, n_obstacles=1)
    first = _solve(inst, screen_obstacles=False)
    builds, solvers = build_game.cache_info(), game_solver.cache_info()
    start = time.perf_counter()
    # 0 of 3 slots used, solved on the padded structure itself (the mask)
    second = _solve({**inst, "alpha": 0.42, "obstacles": inst["obstacles"][:0]}, screen_obstacles=False)
    elapsed = time.perf_counter() - start
    assert second.structure is first.structure is build_game(10, SLOTS, 10)
    assert game_solver(first.structure.key, OPTIONS) is game_solver(second.structure.key, OPTIONS)
    assert build_game.cache_info().misses == builds.misses
    assert game_solver.cache_info().misses == solvers.misses
    assert game_solver(first.structure.key, OPTIONS) is game_solver(first.structure.key, solver=OPTIONS)
    assert elapsed < 0.5 and second.solve_time <= elapsed
    assert game_solver(first.structure.key) is game_solver(first.structure.key, None)  # one entry either way


def test_padding_obstacle_slots_does_not_change_the_equilibrium() -> None:
    inst = _instance(8, n_obstacles=1)
    masked = _solve(inst, screen_obstacles=False)  # the padded structure, its empty slots masked out
    exact = solve_game(inst["x0"], inst["targets"], inst["obstacles"], inst["alpha"], solver=OPTIONS)
    _assert_kkt(masked)
    _assert_kkt(exact)
    assert exact.structure.n_obstacles == 1 and masked.structure.n_obstacles == SLOTS
    np.testing.assert_allclose(masked.positions, exact.positions, atol=1e-6)
    np.testing.assert_allclose(masked.multipliers["obstacle"][1:], 0.0, atol=1e-12)


def test_solution_exposes_the_contract() -> None:
    inst = _instance(9, n_obstacles=2)
    sol = _solve(inst, horizon=6)
    assert sol.positions.shape == (2, 7, 2) and sol.velocities.shape == (2, 7, 2)
    assert sol.accelerations.shape == (2, 6, 2) and sol.slack.shape == (6,)
    assert isinstance(sol.converged, bool) and isinstance(sol.iterations, int)
    assert isinstance(sol.status, MCPStatus) and sol.solve_time > 0
    assert sol.z.shape == (sol.structure.n,)
    shapes = {k: v.shape for k, v in sol.multipliers.items()}
    assert shapes == {"dynamics": (2, 6, 4), "speed": (2, 6), "acceleration": (2, 6), "band": (6, 2),
                      "obstacle": (3, 6, 11)}  # fmt: skip


# ============================================================================================ validation
GOOD = {"x0": np.array([[0.0, 0, 0, 0], [3, 0, 0, 0]]), "targets": np.array([[1.0, 1], [4, 1]]),
        "obstacles": np.zeros((0, 3)), "alpha": 0.3}  # fmt: skip


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"x0": np.zeros((2, 3))}, "x0"),
        ({"x0": np.array([[0.0, 0, np.nan, 0], [3, 0, 0, 0]])}, "x0"),
        ({"targets": np.zeros(4)}, "targets"),
        ({"obstacles": np.array([[1.0, 1.0, -0.5]])}, r"radius must be in \(0, inf\)"),
        ({"obstacles": np.zeros((2, 2))}, "obstacles"),
        ({"alpha": 0.0}, r"alpha must be in \(0.0, 1.0\)"),
        ({"alpha": 1.0}, "alpha"),
        ({"alpha": float("nan")}, "alpha"),
        ({"beta": 1.5}, r"beta must be in \(0.0, 1.0\)"),
        ({"v_max": (1.5, 0.0)}, r"v_max\[robot\]"),
        ({"a_max": -1.0}, "a_max"),
        ({"dt": 0.0}, "dt"),
        ({"horizon": 0}, "horizon"),
        ({"segment_samples": 0}, "segment_samples"),
        ({"band_tolerance": 3.0}, "band_tolerance"),
        ({"lambda_s": 0.0}, "lambda_s"),
        ({"max_obstacles": 0, "obstacles": np.array([[5.0, 5.0, 0.5]])}, "max_obstacles"),
        ({"warm_start": np.zeros(7)}, "warm_start"),
        ({"weights": (np.ones(20), np.zeros(20))}, "weights"),
    ],
)
def test_invalid_arguments_raise_value_error_naming_the_argument(change: dict, match: str) -> None:
    args = {**GOOD, **change}
    with pytest.raises(ValueError, match=match):
        solve_game(args.pop("x0"), args.pop("targets"), args.pop("obstacles"), args.pop("alpha"), **args)


@pytest.mark.slow
def test_default_options_compile_the_solver_and_solve_the_paper_scenarios() -> None:
    for number in (1, 2):
        scenario = paper_scenario(number)
        sol = solve_game(scenario.initial_state(), scenario.targets(3.0), scenario.obstacles, 0.3)
        assert game_solver(sol.structure.key).compiled
        assert sol.converged and max(sol.stationarity, sol.feasibility, sol.complementarity) <= 1e-6


def test_warm_start_from_another_structure_is_rejected() -> None:
    sol = solve_game(GOOD["x0"], GOOD["targets"], GOOD["obstacles"], 0.3, horizon=2, solver=OPTIONS)
    with pytest.raises(ValueError, match="warm_start"):
        solve_game(GOOD["x0"], GOOD["targets"], GOOD["obstacles"], 0.3, horizon=3, warm_start=sol, solver=OPTIONS)


def test_the_time_limit_counts_from_the_call(monkeypatch) -> None:
    """The budget covers the setup before the MCP solve (parameters, warm start): the solver gets what is left,
    and a setup that uses it all up leaves the solve to stop at once with ``TIME_LIMIT``; bad values still
    are named."""
    from experts.game.structure import GameStructure
    from experts.mcp import MCPSolver

    inst = _instance(3, n_obstacles=1)
    limits: list[float | None] = []
    original_solve, original_parameters = MCPSolver.solve, GameStructure.parameters

    def spy(self, *args, time_limit=None, **kwargs):
        limits.append(time_limit)
        return original_solve(self, *args, time_limit=time_limit, **kwargs)

    def slow(self, *args, **kwargs):  # a setup of 50 ms
        time.sleep(0.05)
        return original_parameters(self, *args, **kwargs)

    monkeypatch.setattr(MCPSolver, "solve", spy)
    monkeypatch.setattr(GameStructure, "parameters", slow)
    free = _solve(inst, screen_obstacles=False)
    ample = _solve(inst, screen_obstacles=False, time_limit=10.0)
    spent = _solve(inst, screen_obstacles=False, time_limit=0.04)
    assert limits[0] is None and 9.0 < limits[1] <= 10.0 - 0.05 and limits[2] == pytest.approx(1e-9)
    assert free.converged and ample.converged and np.array_equal(free.z, ample.z)
    assert spent.status is MCPStatus.TIME_LIMIT and not spent.converged
    for bad in (0.0, -1.0, math.inf, math.nan, True, "1"):
        with pytest.raises(ValueError, match=r"time_limit must be in \(0, inf\)"):
            _solve(inst, time_limit=bad)
