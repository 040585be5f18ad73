"""Obstacle screening: the reach bound, the dropped obstacles, and the screened solve as a solution of the full game.

The solves use interpreted kernels and the 1e-9 tolerance of ``test_game`` (no gcc in the default run).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from experts.game import build_game, screening, solve_game
from experts.game.oracles import unilateral_deviation
from experts.game.slack import ObstacleSlack
from experts.mcp import SolverConfig
from hrc_env import dynamics
from hrc_env.scenarios import random_scenario

OPTIONS = SolverConfig(codegen=False, tol=1e-9)
TOL = 1e-9
DT, N, N_P = 0.1, 10, 10
V_MAX = np.array([1.5, 3.0])


def _plans(rng: np.random.Generator, x0: np.ndarray, count: int) -> np.ndarray:
    """``count`` random plans ``(count, 2, N+1, 2)`` of the exact double integrator with ``‖v(k)‖ ≤ v_max``, k ≥ 1.

    Velocities are drawn in the speed discs, half of them on the rim and all in one direction (the plans that
    go furthest); positions follow ``x(k+1) = x(k) + dt·(v(k) + v(k+1))/2``.
    """
    angle = rng.uniform(0, 2 * np.pi, (count, 2, N, 1))
    angle[: count // 2] = angle[: count // 2, :, :1]
    speed = V_MAX[None, :, None, None] * np.sqrt(rng.uniform(0, 1, (count, 2, N, 1)))
    speed[: count // 2] = V_MAX[None, :, None, None]
    v = np.concatenate([np.broadcast_to(x0[None, :, None, 2:], (count, 2, 1, 2)),
                        speed * np.concatenate([np.cos(angle), np.sin(angle)], -1)], axis=2)  # fmt: skip
    steps = DT * (v[:, :, :-1] + v[:, :, 1:]) / 2
    return x0[None, :, None, :2] + np.concatenate([np.zeros((count, 2, 1, 2)), np.cumsum(steps, axis=2)], axis=2)


def test_reach_radius_bounds_every_plan_and_is_attained() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        x0 = np.c_[rng.uniform(-3, 3, (2, 2)), rng.uniform(-1, 1, (2, 2))]
        radii = screening.reach_radii(x0, DT, V_MAX, N)
        plans = _plans(rng, x0, 400)
        reach = np.linalg.norm(plans - x0[None, :, None, :2], axis=-1).max(axis=(0, 2))
        assert np.all(reach <= radii + 1e-12), (reach, radii)
    # attained: start at full speed and keep it in a straight line
    x0 = np.array([[0.0, 0.0, 1.5, 0.0], [3.0, 0.0, 0.0, 3.0]])
    radii = screening.reach_radii(x0, DT, V_MAX, N)
    np.testing.assert_allclose(radii, [N * DT * 1.5, N * DT * 3.0], rtol=1e-14)
    at_rest = screening.reach_radii(np.zeros((2, 4)), DT, V_MAX, N)
    np.testing.assert_allclose(at_rest, DT * V_MAX / 2 + (N - 1) * DT * V_MAX, rtol=1e-14)


def test_dropped_obstacles_hold_at_every_reachable_plan_and_the_others_are_kept() -> None:
    rng = np.random.default_rng(1)
    x0 = np.array([[0.0, 0.0, 0.3, -0.2], [3.0, 0.0, -0.5, 0.4]])
    radii = screening.reach_radii(x0, DT, V_MAX, N)
    r = 0.4
    # beyond the robot's reach by 0.01 m past the margin (dropped), and 0.01 m short of it (kept)
    far = [3.0 + radii[1] + r + screening.SCREEN_MARGIN + 0.01, 0.0, r]
    near = [3.0 + radii[1] + r + screening.SCREEN_MARGIN - 0.01, 0.0, r]
    behind = [-radii[0] - r - screening.SCREEN_MARGIN - 0.01, 0.0, r]  # beyond the human's reach
    random = np.c_[rng.uniform(-8, 11, (200, 2)), rng.uniform(0.2, 1.0, 200)]
    obstacles = np.vstack([far, near, behind, random])
    relevant = screening.relevant_obstacles(x0, obstacles, DT, V_MAX, N, N_P)
    assert list(relevant[:3]) == [False, True, False]
    assert 20 < np.count_nonzero(~relevant[3:]) < 190  # the random ones go both ways
    plans = _plans(rng, x0, 2000)
    dropped = obstacles[~relevant]
    for plan in plans[::50]:
        assert screening.certified(plan, dropped, N_P)
    x1, x2 = plans[:, 0, 1:, None, :], plans[:, 1, 1:, None, :]
    rows = dynamics.sampled_clearance(x1, x2, dropped[None, None, :, :2], dropped[None, None, :, 2], N_P)
    assert rows.min() > 0.0
    # the kept obstacle next to the reach is hit by the plan that drives the robot straight at it
    line = np.array([[0.0, 0.0], [1.0, 0.0]])
    reach_plan = np.repeat(x0[:, None, :2], N + 1, axis=1)
    reach_plan[1, -1] = x0[1, :2] + radii[1] * line[1]
    assert not screening.certified(reach_plan, np.array([[near[0] - screening.SCREEN_MARGIN, 0.0, r]]), N_P)


def _instance(seed: int, count: int) -> dict:
    rng = np.random.default_rng(seed)
    scenario = random_scenario(rng, n_obstacles=count)
    x0 = scenario.initial_state()
    x0[:, 2:] = rng.uniform(-0.4, 0.4, (2, 2))
    return {"x0": x0, "targets": scenario.targets(3.0), "obstacles": scenario.obstacles,
            "alpha": float(rng.uniform(0.05, 0.95))}  # fmt: skip


def _far(inst: dict, first: bool = False) -> dict:
    """The instance with one more obstacle far beyond both players' reach (last, or ``first``)."""
    far = np.r_[inst["x0"][1, :2] + [40.0, 40.0], 0.5][None]
    return {**inst, "obstacles": np.vstack([far, inst["obstacles"]] if first else [inst["obstacles"], far])}


def _solve(inst: dict, **kwargs: object) -> object:
    kwargs = {"max_obstacles": 3, "solver": OPTIONS, **kwargs}
    return solve_game(inst["x0"], inst["targets"], inst["obstacles"], inst["alpha"], **kwargs)


def _assert_solves_the_full_game(sol: object) -> None:
    s, p = sol.structure, sol.parameters
    assert sol.converged and s.n_obstacles == 3
    ours = s.residuals(sol.z, p)
    for name in ("natural", "stationarity", "feasibility", "complementarity"):
        assert ours[name] <= TOL, (name, ours[name])
    assert abs(ours["natural"] - sol.residual) <= 1e-12
    # the fields are the padded structure's own unpacking of z
    for name, value in s.trajectories(sol.z, p).items():
        np.testing.assert_array_equal(getattr(sol, name), value, err_msg=name)
    for name, value in s.multipliers(sol.z).items():
        np.testing.assert_array_equal(sol.multipliers[name], value, err_msg=name)


@pytest.mark.parametrize("seed", range(4))
def test_screened_solve_solves_the_padded_game_with_zero_multipliers_for_the_dropped(seed: int) -> None:
    """The far obstacle first (odd seeds: the kept slots are not a prefix) and per-row weights (seeds ≥ 2)."""
    inst = _far(_instance(300 + seed, 1 + seed % 2), first=seed % 2 == 1)
    present, far = len(inst["obstacles"]), (0 if seed % 2 else len(inst["obstacles"]) - 1)
    structure = build_game(N, 3, N_P)
    weights = None
    if seed >= 2:  # different weights on every shared row, so that a misplaced row changes the game
        w1 = np.random.default_rng(seed).uniform(0.05, 0.95, structure.n_shared)
        weights = (w1, 1 - w1)
    sol = _solve(inst, weights=weights)
    _assert_solves_the_full_game(sol)
    # the far obstacle and the padded slots have zero multipliers; its rows hold at the plan
    np.testing.assert_array_equal(sol.multipliers["obstacle"][[far, *range(present, 3)]], 0.0)
    assert screening.certified(sol.positions, inst["obstacles"][[far]], N_P)
    # the game without the far obstacle, unpadded, is the same solve: the same plan to the last bit
    rest = np.delete(inst["obstacles"], far, axis=0)
    if weights is None and np.all(screening.relevant_obstacles(inst["x0"], rest, DT, V_MAX, N, N_P)):
        exact = solve_game(inst["x0"], inst["targets"], rest, inst["alpha"], solver=OPTIONS)
        np.testing.assert_array_equal(sol.positions, exact.positions)
    assert sol.local_equilibrium is True
    for player in (1, 2):
        dev = unilateral_deviation(sol.structure, sol.z, sol.parameters, player)
        assert dev.nlp.success and dev.moved <= 1e-5 and dev.improvement <= 1e-8, (player, dev.moved)


def test_screened_and_full_solves_reach_the_same_equilibrium() -> None:
    inst = _far(_instance(310, 2))
    screened, full = _solve(inst), _solve(inst, screen_obstacles=False)
    _assert_solves_the_full_game(screened)
    _assert_solves_the_full_game(full)
    np.testing.assert_allclose(screened.positions, full.positions, atol=1e-6)
    np.testing.assert_allclose(screened.multipliers["obstacle"], full.multipliers["obstacle"], atol=1e-3)


def test_a_failed_certificate_falls_back_to_the_full_game(monkeypatch: pytest.MonkeyPatch) -> None:
    inst = _instance(320, 2)
    full = _solve(inst, screen_obstacles=False)
    assert np.any(full.multipliers["obstacle"] > 1e-6)  # an obstacle matters
    calls = []

    def drop_all(x0: object, obstacles: np.ndarray, *args: object, **kwargs: object) -> np.ndarray:
        calls.append(len(obstacles))
        return np.zeros(len(obstacles), dtype=bool)

    monkeypatch.setattr(screening, "relevant_obstacles", drop_all)
    sol = _solve(inst)
    assert calls == [2]
    _assert_solves_the_full_game(sol)
    np.testing.assert_array_equal(sol.z, full.z)  # the full game's own solve from the same start


def test_warm_starts_and_pivots_cross_the_screened_structures() -> None:
    inst = _instance(336, 1)
    both = {**inst, "obstacles": np.vstack([inst["obstacles"], np.r_[inst["x0"][1, :2] + [9.0, 0.0], 0.5]])}
    assert list(screening.relevant_obstacles(both["x0"], both["obstacles"], DT, V_MAX, N, N_P)) == [True, False]
    start = _solve(both)  # the second obstacle out of reach: solved on one slot
    _assert_solves_the_full_game(start)
    moved = {**both, "obstacles": np.vstack([inst["obstacles"], np.r_[inst["x0"][1, :2] + [4.0, 0.0], 0.5]])}
    assert np.all(screening.relevant_obstacles(moved["x0"], moved["obstacles"], DT, V_MAX, N, N_P))
    warm = _solve(moved, warm_start=start.shifted(), pivots=start.pivots)  # now on two slots
    _assert_solves_the_full_game(warm)
    back = _solve(both, warm_start=warm, pivots=warm.pivots)
    _assert_solves_the_full_game(back)
    np.testing.assert_allclose(back.positions, start.positions, atol=1e-6)


def test_soft_game_is_screened_with_zero_slack_for_the_dropped() -> None:
    inst = _far(_instance(340, 1))
    sol = _solve(inst, obstacle_slack=ObstacleSlack())
    _assert_solves_the_full_game(sol)
    assert sol.structure.soft_obstacles
    np.testing.assert_array_equal(sol.obstacle_slack[1:], 0.0)
    np.testing.assert_array_equal(sol.multipliers["obstacle"][1:], 0.0)


def test_time_is_counted_and_structures_are_built_outside_the_clock() -> None:
    inst = _far(_instance(350, 1))
    _solve(inst)  # builds the one-slot solver
    sol = _solve(inst)
    assert sol.structure is build_game(N, 3, N_P)
    assert 0 < sol.solve_time < 0.5


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
def test_the_sparse_lus_pivots_cross_the_screened_structures() -> None:
    """With compiled kernels (the sparse LU): pivots of one screened structure are refused by another, not misused."""
    from experts.game import game_solver

    inst = _instance(336, 1)
    far = {**inst, "obstacles": np.vstack([inst["obstacles"], np.r_[inst["x0"][1, :2] + [9.0, 0.0], 0.5]])}
    near = {**inst, "obstacles": np.vstack([inst["obstacles"], np.r_[inst["x0"][1, :2] + [4.0, 0.0], 0.5]])}
    one = _solve(far, solver=None)  # solved on one slot
    assert one.pivots is not None
    two_solver = game_solver((N, 2, N_P, False))
    factors = two_solver._semismooth_newton.linear.counts["factor"]
    two = _solve(near, solver=None, warm_start=one.shifted(), pivots=one.pivots)  # two slots: the pivots do not fit
    assert two.converged and two.structure.n_obstacles == 3
    assert two_solver._semismooth_newton.linear.counts["factor"] > factors  # factorised afresh
    again = _solve(near, solver=None, warm_start=two, pivots=two.pivots)
    assert again.converged and again.iterations <= 2
