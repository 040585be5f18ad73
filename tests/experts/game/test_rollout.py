"""The consistent plan of an iterate: rebuilt from its accelerations, checked against the game's own rows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from experts.game import ObstacleSlack
from experts.game.model import MODEL_OUTPUTS
from experts.game.rollout import consistent_plan, consistent_plans, soft_view
from experts.game.solve import GameSolution
from hrc_env import dynamics
from tests.experts.game.test_game import _instance, _solve
from tests.experts.game.test_slack import _straddling

TOL = 1e-4


def _rows(plan: GameSolution) -> dict[str, np.ndarray]:
    """The plan's rows by the CasADi model of the game (``experts.game.model``), not by the rollout's numpy."""
    s = plan.structure
    out = s.model(plan.z[: s.n_primal], plan.parameters)
    return {name: np.asarray(value).ravel() for name, value in zip(MODEL_OUTPUTS, out, strict=True)}


def _assert_plan_of_the_game(plan: GameSolution) -> None:
    """Every row of the game's model holds at the rebuilt plan: dynamics, limits, band and obstacles."""
    rows = _rows(plan)
    assert np.abs(rows["h1"]).max() <= 1e-9 and np.abs(rows["h2"]).max() <= 1e-9  # the exact rollout
    assert rows["g1"].min() >= -TOL and rows["g2"].min() >= -TOL  # speed and acceleration limits
    assert rows["g"].min() >= -1e-9  # band and obstacle rows, covered by the slacks the plan sets
    assert plan.feasibility <= TOL and plan.slack.min() >= 0 and plan.obstacle_slack.min() >= 0


@pytest.mark.parametrize("seed", [1, 2, 6])
def test_a_converged_plan_is_its_own_consistent_plan(seed: int) -> None:
    solution = _solve(_instance(seed, n_obstacles=1 + seed % 3))
    assert solution.converged
    plan = consistent_plan(solution, TOL)
    assert plan is not None
    _assert_plan_of_the_game(plan)
    assert np.max(np.abs(plan.positions - solution.positions)) <= 1e-8
    assert np.max(np.abs(plan.accelerations - solution.accelerations)) <= 1e-8
    assert np.max(np.abs(plan.slack - solution.slack)) <= 1e-6  # the least band slack is the equilibrium's
    n = solution.structure.n_primal
    assert np.array_equal(plan.z[n:], solution.z[n:])  # the multipliers are kept


def test_an_inconsistent_iterate_is_rebuilt_from_its_accelerations() -> None:
    """An iterate whose positions do not follow from its accelerations, and whose slacks do not cover the band,
    gets the rollout of its accelerations (clipped to the limits) and the least slacks."""
    solution = _solve(_instance(2, n_obstacles=1))
    zl, z = solution.structure.z_layout, np.array(solution.z)
    z[zl.slice("x1")] += 0.3  # the human's plan off its dynamics by 30 cm
    z[zl.slice("s")] = 0.0
    iterate = dataclasses.replace(solution, z=z, converged=False)
    plan = consistent_plan(iterate, TOL)
    assert plan is not None
    _assert_plan_of_the_game(plan)
    assert np.max(np.abs(plan.accelerations - solution.accelerations)) <= 1e-9  # within the limits already
    assert np.max(np.abs(plan.positions - solution.positions)) <= 1e-8  # from the accelerations, not from z
    assert plan.slack.max() > 0 or solution.slack.max() == 0  # the band slack is set again


def test_accelerations_past_their_limit_are_clipped_to_it() -> None:
    solution = _solve(_instance(1, n_obstacles=0))
    accelerations = np.zeros_like(solution.accelerations)
    accelerations[0, 0] = [100.0, 0.0]  # the human's first input far past its 5 m/s², then none
    plan = consistent_plan(dataclasses.replace(solution, accelerations=accelerations), TOL)
    assert plan is not None
    _assert_plan_of_the_game(plan)
    a_max = solution.structure.p_layout.get(solution.parameters, "a_max")
    assert np.allclose(plan.accelerations[0, 0], [a_max[0], 0.0])  # onto the disc, the direction kept


def test_a_plan_through_an_obstacle_is_none_in_the_hard_game_and_pays_slack_in_the_soft_one() -> None:
    inst = _straddling()  # the payload through the obstacle's middle: every plan penetrates at k = 1
    hard = _solve(inst, beta=inst["beta"])
    assert not hard.converged
    assert consistent_plan(hard, TOL) is None
    soft = _solve(inst, beta=inst["beta"], obstacle_slack=ObstacleSlack())
    iterate = dataclasses.replace(soft, z=soft.z.copy(), converged=False)
    plan = consistent_plan(iterate, TOL)
    assert plan is not None
    _assert_plan_of_the_game(plan)
    assert 0.2 < plan.obstacle_slack[0, 0] <= 0.25  # the scaled row is −r/2 = −0.25 at the centre


def test_an_input_past_a_speed_limit_is_replaced_by_the_one_that_reaches_it() -> None:
    solution = _solve(_instance(1, n_obstacles=0))
    accelerations = np.zeros_like(solution.accelerations)
    accelerations[0, :, 0] = 100.0  # the human at full acceleration along x for the whole horizon: past 1.5 m/s
    plan = consistent_plan(dataclasses.replace(solution, accelerations=accelerations), TOL)
    assert plan is not None
    _assert_plan_of_the_game(plan)
    v_max = solution.structure.p_layout.get(solution.parameters, "v_max")
    speeds = np.linalg.norm(plan.velocities[0, 1:], axis=-1)
    assert speeds.max() == pytest.approx(v_max[0], abs=1e-12) and speeds[-1] == pytest.approx(v_max[0])
    inputs = np.linalg.norm(plan.accelerations[0], axis=-1)
    assert inputs[0] == pytest.approx(5.0) and inputs.max() <= 5.0 + 1e-9  # the acceleration limit holds
    assert inputs[-1] < 1.0  # at the speed limit only the turn toward x is left of the full input


def test_an_iterate_without_finite_inputs_has_no_plan() -> None:
    solution = _solve(_instance(1, n_obstacles=0))
    accelerations = solution.accelerations.copy()
    accelerations[0, 3] = np.nan
    assert consistent_plan(dataclasses.replace(solution, accelerations=accelerations), TOL) is None
    with pytest.raises(ValueError, match=r"tol must be in \[0, inf\)"):
        consistent_plan(solution, -1.0)


def test_the_soft_view_of_a_hard_iterate_pays_for_its_penetration() -> None:
    """``soft_view``: the hard game's iterate through the obstacle, as the soft game's, has a plan with the
    least obstacle slack; the soft game's own solution is its own view."""
    from experts.game.rollout import soft_view

    inst = _straddling()
    hard = _solve(inst, beta=inst["beta"])
    assert not hard.converged and consistent_plan(hard, TOL) is None
    view = soft_view(hard, ObstacleSlack(weight=3e4, quadratic=7.0))
    assert view.soft and view.structure.key == (*hard.structure.key[:3], True)
    lay = view.structure.p_layout
    assert lay.get(view.parameters, "lambda_o")[0] == 3e4 and lay.get(view.parameters, "lambda_o2")[0] == 7.0
    plan = consistent_plan(view, TOL)
    assert plan is not None and plan.soft
    _assert_plan_of_the_game(plan)
    a_max = lay.get(view.parameters, "a_max")[:, None]
    first = dynamics.project_to_disc(hard.accelerations[:, 0], a_max[:, 0])
    np.testing.assert_allclose(plan.accelerations[:, 0], first, atol=1e-12)  # the input applied: the iterate's
    assert plan.obstacle_slack.max() > 0.2  # it pays for the penetration at the first step
    soft = _solve(inst, beta=inst["beta"], obstacle_slack=ObstacleSlack())
    assert soft_view(soft, ObstacleSlack()) is soft


def test_only_fallback_answers_a_late_hard_iterate_through_an_obstacle() -> None:
    from experts.expert import GNEExpert

    inst = _straddling()
    hard = _solve(inst, beta=inst["beta"])
    assert GNEExpert("both", obstacles="hard")._late_plan(hard, True) is None  # the paper's game: no such plan
    plan = GNEExpert("both", obstacles="fallback")._late_plan(hard, True)
    assert plan is not None and plan.soft and plan.obstacle_slack.max() > 0.2


def _stepped(x0: np.ndarray, accelerations: np.ndarray, dt: float, v_max: np.ndarray) -> tuple[np.ndarray, ...]:
    """The reference rollout: ``dynamics.step`` one step at a time, a step whose velocity ``project_to_disc`` would
    change taken again with both players' inputs that reach the projected velocities."""
    accelerations = accelerations.copy()
    horizon = accelerations.shape[1]
    positions, velocities = np.empty((2, horizon + 1, 2)), np.empty((2, horizon + 1, 2))
    positions[:, 0], velocities[:, 0] = x0[:, :2], x0[:, 2:]
    replaced = 0
    for k in range(horizon):
        position, velocity = positions[:, k], velocities[:, k]
        positions[:, k + 1], velocities[:, k + 1] = dynamics.step(position, velocity, accelerations[:, k], dt)
        limited = dynamics.project_to_disc(velocities[:, k + 1], v_max)
        if not np.array_equal(limited, velocities[:, k + 1]):
            replaced += 1
            accelerations[:, k] = (limited - velocity) / dt
            positions[:, k + 1], velocities[:, k + 1] = dynamics.step(position, velocity, accelerations[:, k], dt)
    return positions, velocities, accelerations, replaced


@pytest.mark.parametrize("scale", [0.05, 2.0, 30.0])
def test_the_rollout_is_the_step_by_step_one_to_the_last_bit(scale: float) -> None:
    """The running sums of the rollout give the same floats as ``dynamics.step``, speed-limited steps included."""
    solution = _solve(_instance(2, n_obstacles=1))
    lay, p = solution.structure.p_layout, solution.parameters
    x0, a_max, v_max = lay.get(p, "x0"), lay.get(p, "a_max"), lay.get(p, "v_max")
    rng = np.random.default_rng(int(scale * 100))
    sequences = solution.accelerations + scale * rng.normal(size=(24, *solution.accelerations.shape))
    sequences[0] = 0.0  # coasting at the measured speeds: no step passes a limit
    plans = consistent_plans(solution, sequences, 1e3)  # a loose tol: every sequence has a plan
    replaced = []
    for sequence, plan in zip(sequences, plans, strict=True):
        assert plan is not None
        clipped = dynamics.project_to_disc(sequence, a_max[:, None])
        positions, velocities, accelerations, count = _stepped(x0, clipped, float(lay.get(p, "dt")[0]), v_max)
        replaced.append(count)
        assert np.array_equal(plan.positions, positions) and np.array_equal(plan.velocities, velocities)
        assert np.array_equal(plan.accelerations, accelerations)
    # both paths ran: the running sums alone, and the steps taken one by one from a speed-limited one
    assert replaced[0] == 0 and sum(replaced) > 0


def test_a_batch_of_plans_is_each_sequences_own_plan() -> None:
    """``consistent_plans`` gives each sequence the plan ``consistent_plan`` gives it alone; ``slack=`` reads a hard
    plan through an obstacle as the soft view's, and leaves the others hard."""
    inst = _straddling()
    hard = _solve(inst, beta=inst["beta"])
    clear = _solve(_instance(2, n_obstacles=1))
    slack = ObstacleSlack()
    for solution in (hard, clear):
        rng = np.random.default_rng(3)
        sequences = solution.accelerations + rng.normal(size=(6, *solution.accelerations.shape))
        sequences[1, 0, 2] = np.inf  # no plan: an input not finite
        for weights in (None, slack):
            plans = consistent_plans(solution, sequences, TOL, weights)
            for sequence, plan in zip(sequences, plans, strict=True):
                alone = consistent_plan(dataclasses.replace(solution, accelerations=sequence), TOL, weights)
                assert (plan is None) == (alone is None)
                if plan is None:
                    continue
                assert plan.structure is alone.structure and plan.feasibility == alone.feasibility  # type: ignore[union-attr]
                for name in ("positions", "velocities", "accelerations", "slack", "obstacle_slack", "z", "parameters"):
                    assert np.array_equal(getattr(plan, name), getattr(alone, name)), name
            assert plans[1] is None
    through = consistent_plan(hard, TOL, slack)
    viewed = consistent_plan(soft_view(hard, slack), TOL)
    assert through is not None and viewed is not None and through.soft
    assert np.array_equal(through.z, viewed.z) and np.array_equal(through.parameters, viewed.parameters)
    kept = consistent_plan(clear, TOL, slack)
    assert kept is not None and not kept.soft  # a plan that keeps clear stays the hard game's
    with pytest.raises(ValueError, match=r"accelerations must have shape \(B, 2, 10, 2\)"):
        consistent_plans(clear, clear.accelerations, TOL)
