"""The step budget of a real-time expert step: each solve's limit, the attempt floor, the tail it measures."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import experts.deadline as deadline_module
from experts.deadline import LATE_RESERVE, MIN_ATTEMPT, TAIL_DECAY, LateFilter, StepBudget, remainder
from experts.game import solve_game
from experts.safety import SafetyFilterConfig
from hrc_env import paper_scenario
from hrc_env.config import TaskConfig
from hrc_env.dynamics import segment_point_distance
from hrc_env.observation import Situation

KEY = ("fallback", 2)


@pytest.fixture(autouse=True)
def _no_tails(monkeypatch) -> None:
    monkeypatch.setattr(deadline_module, "_TAILS", {})


def test_without_a_deadline_nothing_is_limited() -> None:
    budget = StepBudget(None, KEY)
    assert budget.limit() == math.inf and budget.solve_limit() is None
    assert budget.allows_attempt() and not budget.passed()
    assert budget.close(late=True) >= 0 and deadline_module._TAILS == {}


def test_a_solve_gets_the_budget_less_the_reserve_and_the_time_spent() -> None:
    budget = StepBudget(0.1, KEY, start=time.perf_counter() - 0.02)  # 20 ms of the step spent
    assert 0.1 - 0.02 - LATE_RESERVE * 0.1 - 0.005 < budget.limit() <= 0.1 - 0.02 - LATE_RESERVE * 0.1
    deadline_module._TAILS[KEY] = 0.05  # a remembered tail longer than the fixed share
    assert budget.limit() <= 0.1 - 0.02 - 0.05
    assert StepBudget(0.1, ("fallback", 3)).limit() > 0.1 - LATE_RESERVE * 0.1 - 0.005  # per obstacle count


@pytest.mark.parametrize(("spent", "allowed"), [(0.5, True), (0.97, True), (1.03, False), (1.2, False)])
def test_a_further_attempt_needs_the_floor(spent: float, allowed: bool) -> None:
    """``spent`` in shares of the budget less the reserve and the floor: past 1 a solve would still have time
    (up to the floor) but no attempt starts."""
    deadline = 0.1
    usable = deadline * (1 - LATE_RESERVE) - MIN_ATTEMPT * deadline
    budget = StepBudget(deadline, KEY, start=time.perf_counter() - spent * usable)
    assert budget.allows_attempt() is allowed
    assert budget.solve_limit() >= 1e-6  # a solve is never given a non-positive limit
    assert not budget.passed()
    assert StepBudget(deadline, KEY, start=time.perf_counter() - deadline).passed()


def test_the_tail_starts_where_the_last_solve_was_to_stop() -> None:
    budget = StepBudget(0.1, KEY)
    budget.solved(1.0, 0.5, 0.02)  # ran past its limit: the tail starts at the limit
    assert budget.stop == 1.02
    budget.solved(1.0, 0.005, 0.02)  # stopped sooner
    assert budget.stop == 1.005
    budget.solved(1.0, 0.5, None)
    assert budget.stop == 1.5


def test_a_late_steps_tail_is_remembered_and_decays() -> None:
    budget = StepBudget(0.1, KEY)
    budget.stop = time.perf_counter() - 0.03  # its last solve was to stop 30 ms ago
    wall = budget.close(late=True)
    assert 0.03 <= deadline_module._TAILS[KEY] < 0.05 and wall >= 0
    first = deadline_module._TAILS[KEY]
    StepBudget(0.1, KEY).close(late=False)  # an answered step measures nothing
    assert deadline_module._TAILS[KEY] == first
    short = StepBudget(0.1, KEY)
    short.solved(time.perf_counter(), 0.0, 0.02)
    short.close(late=True)  # a short tail: the long one decays
    assert deadline_module._TAILS[KEY] == pytest.approx(TAIL_DECAY * first)


def test_the_remainder_is_the_previous_plan_from_its_offset_zero_past_its_end() -> None:
    scenario = paper_scenario(2)
    x0, targets = scenario.initial_state(), scenario.targets(TaskConfig().payload_length)
    previous = solve_game(x0, targets, scenario.obstacles, 0.5, 0.5)
    horizon = previous.structure.horizon
    rest = remainder(previous, 3, previous)
    assert rest is not None and rest.shape == previous.accelerations.shape
    np.testing.assert_array_equal(rest[:, : horizon - 3], previous.accelerations[:, 3:])
    assert not rest[:, horizon - 3 :].any()
    assert remainder(previous, horizon, previous) is None and remainder(None, 1, previous) is None
    other = solve_game(x0, targets, np.zeros((0, 3)), 0.5, 0.5)
    assert remainder(previous, 1, other) is None  # another obstacle count


def _situation(velocity: float, obstacles: list[tuple[float, float, float]]) -> Situation:
    """The human at the origin, the robot ``d`` ahead on the x axis, both moving along it at ``velocity``."""
    d = TaskConfig().payload_length
    x0 = np.array([[0.0, 0.0, velocity, 0.0], [d, 0.0, velocity, 0.0]])
    return Situation(x0=x0, targets=np.array([[5.0, 0.0], [8.0, 0.0]]), obstacles=np.array(obstacles).reshape(-1, 3),
                     alpha=0.5, beta=0.5, time_left=1.0)  # fmt: skip


def _next_robot(situation: Situation, action: np.ndarray) -> np.ndarray:
    """The robot's position after one step of ``action`` (normalized), without the speed clip."""
    config = TaskConfig()
    p, v = situation.x0[1, :2], situation.x0[1, 2:]
    return p + config.dt * v + 0.5 * config.dt**2 * config.a_max[1] * np.asarray(action)


def test_the_late_filter_returns_a_safe_answer_as_it_is() -> None:
    late = LateFilter(TaskConfig(), (0, 1))
    actions = np.array([[0.2, 0.0], [0.2, 0.0]])
    out, changed = late(_situation(0.0, [(1.5, 2.0, 0.3)]), actions)
    assert out is actions and not changed


def test_the_late_filter_brakes_the_robot_short_of_an_obstacle_and_leaves_other_players_alone() -> None:
    """The payload heads for an obstacle just beyond the robot's end: full throttle would hit it next step."""
    obstacle = (3.45, 0.06, 0.1)
    situation = _situation(3.0, [obstacle])
    actions = np.array([[1.0, 0.0], [1.0, 0.0]])
    config = TaskConfig()
    human = situation.x0[0, :2] + config.dt * situation.x0[0, 2:]  # where the robot's filter predicts the human
    centre = np.array(obstacle[:2])
    assert segment_point_distance(human, _next_robot(situation, actions[1]), centre) < obstacle[2]
    margin = SafetyFilterConfig().margin
    for players in ((1,), (0, 1)):
        out, changed = LateFilter(config, players)(situation, actions)
        assert changed and out is not actions and actions[1, 0] == 1.0  # the input is not modified
        clearance = segment_point_distance(human, _next_robot(situation, out[1]), centre)
        assert clearance >= obstacle[2] + margin - 1e-6 and np.hypot(*out[1]) <= 1.0 + 1e-9
        if players == (1,):  # a player the expert does not control keeps its row
            np.testing.assert_array_equal(out[0], actions[0])
