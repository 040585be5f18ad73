"""The soft obstacle constraint: exactness on feasible games, least violation on infeasible ones, both oracles."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from experts.game import ObstacleSlack, build_game, solve_game
from experts.game.oracles import unilateral_deviation, weighted_nlp
from experts.game.slack import multiplier_bound
from experts.mcp import MCPStatus
from tests.experts.game.test_game import OPTIONS, SLOTS, TOL, _assert_kkt, _instance, _solve

SOFT = ObstacleSlack()
ACTIVE = (1, 2, 6, 9, 11, 16)
"""``_instance`` seeds (with ``1 + seed % 3`` obstacles) whose hard equilibrium has an active obstacle constraint."""


def _straddling() -> dict:
    """The payload segment through the middle of the obstacle at rest: no plan clears it at k = 1 (hard infeasible)."""
    x0 = np.array([[-1.5, 4.0, 0.0, 0.0], [1.5, 4.0, 0.0, 0.0]])
    targets = np.array([[-1.5, 10.0], [1.5, 10.0]])
    return {"x0": x0, "targets": targets, "obstacles": np.array([[0.0, 4.0, 0.5]]), "alpha": 0.3, "beta": 0.3}


@pytest.mark.parametrize("seed", ACTIVE)
def test_soft_equals_hard_on_feasible_instances(seed: int) -> None:
    inst = _instance(seed, n_obstacles=1 + seed % 3)
    hard = _solve(inst, beta=inst["beta"])
    _assert_kkt(hard)
    assert hard.multiplier_bound > 1e-3, "the obstacle constraint must be active for the test to mean anything"
    assert hard.multiplier_bound < SOFT.weight  # the exactness condition holds ...
    for warm in (hard, None):  # ... so the hard equilibrium is a soft one, and a cold soft solve finds it too
        soft = _solve(inst, beta=inst["beta"], obstacle_slack=SOFT, warm_start=warm)
        _assert_kkt(soft)
        assert soft.soft and soft.structure.key == (10, SLOTS, 10, True)
        assert np.max(soft.obstacle_slack) <= TOL
        assert np.max(np.abs(soft.positions - hard.positions)) <= 1e-6
        assert np.max(np.abs(soft.accelerations - hard.accelerations)) <= 1e-5
        assert soft.penalty_ratio == pytest.approx(hard.multiplier_bound / SOFT.weight, rel=1e-4)


def test_the_hard_game_is_infeasible_and_the_soft_one_gives_the_least_violation_plan() -> None:
    inst = _straddling()
    hard = _solve(inst, beta=inst["beta"])
    assert not hard.converged  # a status, not an exception
    # the solver's infeasibility test stops it early; switched off, the same solve runs on without converging
    assert hard.status is MCPStatus.INFEASIBLE and hard.iterations < 150
    assert hard.feasibility > 0.1
    endless = _solve(inst, beta=inst["beta"], solver=dataclasses.replace(OPTIONS, infeasible_multiplier=math.inf))
    assert not endless.converged and endless.status is not MCPStatus.INFEASIBLE and endless.iterations > 150
    soft = _solve(inst, beta=inst["beta"], obstacle_slack=SOFT)
    _assert_kkt(soft)
    t = soft.obstacle_slack[0]
    # the scaled row (‖Δ‖² − r²)/(2r) is −r/2 = −0.25 at the centre, and one step moves the payload millimetres
    assert 0.2 < t[0] <= 0.25
    assert np.all(np.diff(t[t > 1e-9]) < 0)  # and the plan leaves it: the violation shrinks step by step
    # by complementarity a positive slack pins the robot's multiplier sum at the penalty's slope
    assert soft.penalty_ratio >= 1.0
    sums = ((1 - inst["beta"]) * soft.multipliers["obstacle"][0]).sum(axis=-1)
    slope = SOFT.weight + 2 * SOFT.quadratic * t
    assert np.allclose(sums[t > 1e-9], slope[t > 1e-9], rtol=1e-6)


@pytest.mark.parametrize(("case", "players"), [("feasible", (1, 2)), ("infeasible", (2,))])
def test_oracle_unilateral_deviation_holds_on_soft_solutions(case: str, players: tuple[int, ...]) -> None:
    """Neither player gains by deviating alone (the robot's deviation includes its slacks ``s`` and ``t``).

    In the infeasible case only the robot is checked: with the robot's slack frozen, the human's obstacle rows are
    active at ``g + t = 0`` to within 1e-9, and IPOPT without bound relaxation reports the human's problem
    infeasible; with its default relaxation of 1e-8 the 10⁵-sized multipliers make the check meaningless.
    """
    inst = _instance(6, n_obstacles=1) if case == "feasible" else _straddling()
    sol = _solve(inst, beta=inst["beta"], obstacle_slack=SOFT)
    _assert_kkt(sol)
    if case == "infeasible":
        assert np.max(sol.obstacle_slack) > 0.1
    for player in players:
        dev = unilateral_deviation(sol.structure, sol.z, sol.parameters, player)
        assert dev.nlp.success, dev.nlp.status
        assert dev.moved <= 1e-5, (player, dev.moved)
        assert dev.improvement <= 1e-8, (player, dev.improvement)


def test_oracle_weighted_nlp_matches_the_soft_mcp() -> None:
    inst = _straddling()  # β = α, so the weighted-sum NLP applies
    sol = _solve(inst, obstacle_slack=SOFT)
    _assert_kkt(sol)
    nlp = weighted_nlp(10, SLOTS, 10, True)
    # started at the MCP's plan: the game is nonconvex (the payload may leave the disc up or down)
    ref = nlp.solve(sol.parameters, inst["alpha"], w0=sol.z[: sol.structure.n_primal])
    assert ref.success, ref.status
    n = sol.structure.n_primal
    assert np.max(np.abs(ref.w - sol.z[:n])) <= 1e-5
    z = nlp.to_mcp(ref.w, ref.lam_g, sol.parameters, inst["alpha"])
    # the multipliers reach 10⁵ (the slope), so they are compared relative to their size
    assert np.max(np.abs(z[n:] - sol.z[n:])) <= 1e-6 * max(1.0, np.max(np.abs(sol.z[n:])))
    assert sol.structure.residuals(z, sol.parameters)["stationarity"] <= 1e-6


def test_a_penalty_near_its_bound_warns_and_a_slack_free_exact_one_does_not() -> None:
    inst = _instance(6, n_obstacles=1)
    hard = _solve(inst, beta=inst["beta"])
    ratio = hard.multiplier_bound / SOFT.weight
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _solve(inst, beta=inst["beta"], obstacle_slack=SOFT, warm_start=hard)  # far from the bound: silent
    close = ObstacleSlack(weight=SOFT.weight, quadratic=SOFT.quadratic, warn_ratio=ratio / 2)
    with pytest.warns(RuntimeWarning, match="raise ObstacleSlack.weight"):
        _solve(inst, beta=inst["beta"], obstacle_slack=close, warm_start=hard)


def test_structure_layout_embedding_and_shift_of_the_slack() -> None:
    hard, soft = build_game(10, 2, 10), build_game(10, 2, 10, True)
    assert build_game(10, 2, 10) is build_game(10, 2, 10, False)  # one object per structure, however called
    assert soft.n_primal == hard.n_primal + 2 * 10 and soft.n == hard.n + 2 * 10
    kinds = soft.problem.row_kind
    assert np.all(soft.problem.lower[soft.z_layout.slice("t")] == 0) and np.all(kinds[soft.z_layout.slice("t")] == 2)
    z = np.arange(hard.n, dtype=float)
    there = soft.embed(z, hard)
    assert np.all(there[soft.z_layout.slice("t")] == 0) and np.array_equal(hard.embed(there, soft), z)
    t = np.zeros(soft.n)
    t[soft.z_layout.slice("t")] = np.arange(20.0)
    shifted = soft.z_layout.get(soft.shift(t, 0.1), "t")
    assert np.array_equal(shifted[:, :-1], np.arange(20.0).reshape(2, 10)[:, 1:])
    assert np.array_equal(shifted[:, -1], [9.0, 19.0])
    with pytest.raises(ValueError, match="same \\(N, K, n_p\\)"):
        build_game(10, 1, 10, True).embed(z, hard)


def test_multiplier_bound_is_the_robots_weighted_row_sum() -> None:
    sigma = np.zeros((2, 3, 4))
    sigma[1, 2] = [1.0, 2.0, 0.0, 1.0]
    assert multiplier_bound(sigma, np.full_like(sigma, 0.5)) == pytest.approx(2.0)
    assert multiplier_bound(np.zeros((0, 3, 4)), np.zeros((0, 3, 4))) == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"weight": 0.0}, "weight"),
        ({"quadratic": -1.0}, "quadratic"),
        ({"weight": np.inf}, "weight"),
        ({"warn_ratio": 1.5}, "warn_ratio"),
        ({"warn_ratio": 0.0}, "warn_ratio"),
    ],
)
def test_obstacle_slack_rejects_bad_weights(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ObstacleSlack(**kwargs)


def test_bad_slack_arguments_are_clear_errors() -> None:
    inst = _instance(6, n_obstacles=1)
    with pytest.raises(TypeError, match="obstacle_slack must be an ObstacleSlack"):
        solve_game(inst["x0"], inst["targets"], inst["obstacles"], 0.3, obstacle_slack=1e5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="obstacle_slack needs a soft structure"):
        build_game(10, 1, 10).parameters(inst["x0"], inst["targets"], inst["obstacles"], 0.3, obstacle_slack=SOFT)
    with pytest.raises(ValueError, match="soft_obstacles must be a bool"):
        build_game(10, 1, 10, "yes")  # type: ignore[arg-type]
    assert OPTIONS.tol == TOL
