"""The expert's obstacle formulations (hard, soft, fallback), its deadline and its bad-input errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from experts.expert import GNEExpert
from experts.game import game_solver, solve_game
from experts.game.second_order import _evaluator
from experts.reproduction.montecarlo import episode_config, run_seed
from hrc_env import paper_scenario, payload_carry_v0
from hrc_env.config import HUMAN
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import VirtualTargetHuman

CONFIG = episode_config()
HARD_CASE = (0.05, 1)
"""(α, run) of a scenario-3 run in which the hard expert's solves fail on several steps (the human pushes the payload
into the obstacle), so it replays stale plans."""


def _scenario3(expert: GNEExpert, alpha: float, run: int) -> PayloadCarryRobotEnv:
    human = VirtualTargetHuman(noise_std=CONFIG.a_max[HUMAN] / 5.0)
    env = PayloadCarryRobotEnv(scenario=3, config=CONFIG, human=human, alpha=alpha, beta=alpha)
    obs, _ = env.reset(seed=run_seed(0, alpha, run))
    done = False
    while not done:
        action = expert.act(obs)
        assert np.all(np.isfinite(action))
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    return env


@pytest.fixture(scope="module")
def hard_and_soft() -> dict[str, GNEExpert]:
    names = ("hard", "soft", "fallback")
    experts = {name: GNEExpert("robot", config=CONFIG, obstacles=name, deadline=None) for name in names}
    for expert in experts.values():
        _scenario3(expert, *HARD_CASE)
    return experts


def test_the_hard_expert_replays_stale_plans_where_the_soft_one_answers_every_step(hard_and_soft) -> None:
    hard, soft = hard_and_soft["hard"].stats, hard_and_soft["soft"].stats
    assert hard.fallbacks > 0 and hard.soft_steps == 0  # the case is a hard one
    assert soft.fallbacks == 0 and soft.unrecovered == 0
    assert soft.soft_steps == soft.steps and soft.soft_violations > 0  # some steps needed the slack
    assert max(soft.penalty_ratios) >= 1.0 - 1e-6  # those pin the multiplier sum at the slope


def test_fallback_plays_hard_until_a_step_fails(hard_and_soft) -> None:
    fallback = hard_and_soft["fallback"].stats
    assert 0 < fallback.soft_steps < fallback.steps  # soft only on the steps whose hard solves failed
    assert fallback.fallbacks < hard_and_soft["hard"].stats.fallbacks


def test_fallback_stops_infeasible_hard_solves_early_and_the_hard_expert_does_not(hard_and_soft) -> None:
    fallback, hard = hard_and_soft["fallback"].stats, hard_and_soft["hard"].stats
    assert fallback.infeasible > 0  # its hard solves met the infeasibility test ...
    assert fallback.soft_violations > 0  # ... on steps the soft game then answered with slack
    assert hard.infeasible == 0 and hard.failures > 0  # the paper's expert runs every failing solve to the end
    # a failing hard solve of the paper's expert uses its whole budget; one stopped by the test far less
    assert max(hard.iterations) == hard_and_soft["hard"].solver.max_iter
    stopped = [i for i, r in zip(fallback.iterations, fallback.residuals, strict=True) if r > 1e-3]
    assert stopped and np.median(stopped) < hard_and_soft["hard"].solver.max_iter / 2


def test_build_prepares_every_solver_a_fallback_step_can_use() -> None:
    config = dataclasses.replace(CONFIG, max_obstacles=1)
    expert = GNEExpert("robot", config=config, obstacles="fallback", deadline=None)
    assert expert.build() is expert
    solvers, kernels = game_solver.cache_info().misses, _evaluator.cache_info().misses
    human = VirtualTargetHuman(noise_std=CONFIG.a_max[HUMAN] / 5.0)
    env = PayloadCarryRobotEnv(scenario=3, config=config, human=human, alpha=0.5, beta=0.5, max_cycles=40)
    obs, _ = env.reset(seed=run_seed(0, 0.5, 1))
    for _ in range(40):  # cold first step (checked), warm steps, hard solves stopped as infeasible, soft ones
        obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert expert.stats.steps > 1
    assert game_solver.cache_info().misses == solvers and _evaluator.cache_info().misses == kernels


def test_a_deadline_with_a_plan_replays_it() -> None:
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=15)
    expert = GNEExpert.paper("both", anytime=False)  # a late step never takes its iterate
    obs, _ = env.reset(seed=0)
    first = expert.act(obs["robot"])  # solved without a deadline: the expert has a plan
    plan = expert.solution
    assert plan is not None and plan.converged
    expert.deadline = 1e-6  # from now on every solve runs out of time
    obs, *_ = env.step({"human": first[0], "robot": first[1]})
    for offset in range(1, expert.horizon):
        actions = expert.act(obs["robot"])
        assert np.allclose(actions, expert._normalize(plan.accelerations[:, offset]))  # the plan's next input
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    stats = expert.stats
    assert stats.fallbacks == stats.deadline_hits == expert.horizon - 1 and stats.braked == stats.unrecovered == 0
    assert stats.cold_restarts == 0  # with a plan to fall back on only the warm attempts run
    braking = expert.act(obs["robot"])  # the plan is used up: no plan and no time, so both players brake
    velocity = env.unwrapped.situation().x0[:, 2:]
    assert np.abs(velocity).max() > 0.05  # moving, so braking is not the zero input
    assert stats.braked == 1 and stats.deadline_hits == expert.horizon
    assert np.allclose(braking, expert._normalize(-velocity / expert.config.dt))
    assert expert.solution is None


def _late(monkeypatch: pytest.MonkeyPatch, diverged: bool) -> None:
    """Make every solve of the expert run out of time after it has converged; with ``diverged`` its inputs are
    NaN (an iterate without a plan; :mod:`tests.experts.game.test_rollout` has the others)."""
    import experts.expert as expert_module
    from experts.mcp import MCPStatus

    original = expert_module.solve_game

    def late(*args, **kwargs):
        solution = original(*args, **kwargs)
        changes: dict = {"status": MCPStatus.TIME_LIMIT, "converged": False}
        if diverged:
            changes["accelerations"] = np.full_like(solution.accelerations, np.nan)
        return dataclasses.replace(solution, **changes)

    monkeypatch.setattr(expert_module, "solve_game", late)


@pytest.mark.parametrize(("anytime", "diverged"), [(True, False), (True, True), (False, False)])
def test_a_late_step_answers_with_a_feasible_iterate(monkeypatch, anytime: bool, diverged: bool) -> None:
    """Past the deadline the consistent plan of the iterate (:func:`experts.game.rollout.consistent_plan`)
    answers the step and becomes the plan; an iterate without one, or ``anytime=False``, falls back on the
    previous plan."""
    from experts.deadline import ANYTIME_FEASIBILITY

    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=15)
    expert = GNEExpert("both", obstacles="hard", deadline=0.1, anytime=anytime)
    obs, _ = env.reset(seed=0)
    actions = expert.act(obs["robot"])  # on time: the expert has a plan
    plan = expert.solution
    assert plan is not None and plan.converged
    _late(monkeypatch, diverged)
    for step in range(1, 4):
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
        actions = expert.act(obs["robot"])
        solution = expert._played  # None: no converged solve this step
        assert solution is None and expert.stats.deadline_hits == step
        if anytime and not diverged:
            iterate = expert.solution
            assert iterate is not None and not iterate.converged and iterate.feasibility <= ANYTIME_FEASIBILITY
            assert iterate is not plan and np.allclose(actions, expert._normalize(iterate.accelerations[:, 0]))
            assert expert.stats.late_iterates == step and expert.stats.fallbacks == 0
        else:  # the first plan's remainder, step by step
            assert expert.solution is plan and np.allclose(actions, expert._normalize(plan.accelerations[:, step]))
            assert expert.stats.fallbacks == step and expert.stats.late_iterates == 0
    assert expert.stats.summary()["late_iterates"] == expert.stats.late_iterates
    assert GNEExpert("both").anytime  # the default


def test_a_deadline_without_a_plan_brakes() -> None:
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=5)
    # no step can finish a solve, and none takes its iterate: none ever has a plan
    expert = GNEExpert("both", obstacles="hard", deadline=1e-6, anytime=False)
    obs, _ = env.reset(seed=0)
    while env.agents:
        actions = expert.act(obs["robot"])
        assert np.allclose(actions, 0.0)  # both start at rest, and braking keeps them there
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    stats = expert.stats
    assert stats.steps == stats.braked == stats.deadline_hits == 5 and stats.unrecovered == stats.fallbacks == 0
    assert stats.summary()["braked"] == 5


def test_on_feasible_steps_the_soft_expert_acts_like_the_hard_one() -> None:
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.1, max_cycles=5)
    obs, _ = env.reset(seed=0)
    soft, hard = GNEExpert("both", obstacles="soft", deadline=None), GNEExpert.paper("both")
    for _ in range(5):  # the penalty is exact, so the equilibria agree
        a_soft, a_hard = soft.act(obs["robot"]), hard.act(obs["robot"])
        assert np.allclose(a_soft, a_hard, atol=1e-5)
        obs, *_ = env.step({"human": a_hard[0], "robot": a_hard[1]})
    assert soft.stats.soft_steps == 5 and soft.stats.soft_violations == 0 and soft.stats.deadline_hits == 0
    assert soft.label(env.unwrapped.state()).shape == (2, 2)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"obstacles": "elastic"}, ValueError, "obstacles must be one of"),
        ({"deadline": 0.0}, ValueError, "deadline"),
        ({"deadline": 0.5}, ValueError, "deadline"),
        ({"deadline": -1.0}, ValueError, "deadline"),
        ({"anytime": 1}, ValueError, "anytime must be a bool"),
        ({"late_filter": "on"}, ValueError, "late_filter must be a bool"),
        ({"obstacle_slack": 1e5}, TypeError, "obstacle_slack must be an ObstacleSlack"),
    ],
)
def test_bad_formulation_arguments_name_the_field(kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        GNEExpert("robot", **kwargs)


@pytest.mark.parametrize(("alpha", "lag"), [(0.05, 1), (0.5, 3)])
def test_an_unshifted_or_stale_warm_start_converges_with_the_default_options(alpha: float, lag: int) -> None:
    """Scenario 2 in closed loop: every step's game is solved with ``solve_game``'s defaults from the solution of
    ``lag`` steps before, as it is (not shifted). Some need more than the expert's 300 iterations (up to about 350
    at α = 0.5), which is why the default budget stays 1000."""
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=alpha)
    expert = GNEExpert.paper("both")
    obs, _ = env.reset(seed=0)
    history: list = []
    while env.agents:
        actions = expert.act(obs["robot"])
        assert expert.solution is not None
        x0 = np.c_[expert.solution.positions[:, 0], expert.solution.velocities[:, 0]]  # this step's measured state
        if len(history) >= lag:
            solution = solve_game(x0, scenario.targets(3.0), scenario.obstacles, alpha, warm_start=history[-lag])
            assert solution.converged, (len(history), solution.status, solution.iterations)
        history.append(expert.solution)
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    assert len(history) > 50


def _spy_solve_order(monkeypatch) -> list[tuple[bool, bool]]:
    """Record ``(warm-started, interior_first)`` of every solve of the expert from now on."""
    import experts.expert as expert_module

    calls: list[tuple[bool, bool]] = []
    original = expert_module.solve_game

    def spy(*args, **kwargs):
        calls.append((kwargs["warm_start"] is not None, kwargs["interior_first"]))
        return original(*args, **kwargs)

    monkeypatch.setattr(expert_module, "solve_game", spy)
    return calls


def test_the_step_after_a_deadline_hit_starts_interior_first(monkeypatch) -> None:
    """Only the warm solves of the step right after one that ran out of time skip the semismooth lead."""
    calls = _spy_solve_order(monkeypatch)
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=15)
    expert = GNEExpert("both", obstacles="hard", deadline=0.1)
    obs, _ = env.reset(seed=0)

    def step() -> list[tuple[bool, bool]]:
        nonlocal obs
        calls.clear()
        actions = expert.act(obs["robot"])
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
        return list(calls)

    assert step() == [(False, False)]  # the first step: a cold solve within the budget
    assert step() == [(True, False)]  # an answered step: its successor leads with semismooth Newton
    expert.deadline = 1e-6
    assert step() == [(True, False)] and expert.stats.deadline_hits == 1  # this one runs out of time
    expert.deadline = 0.1
    assert step() == [(True, True)]  # its successor starts with the interior point
    assert expert.stats.deadline_hits == 1 and expert.solution is not None and expert.solution.converged
    assert step() == [(True, False)]  # and the next one leads with semismooth Newton again
    expert.deadline = 1e-6
    step()
    expert.reset()  # a new episode forgets the deadline hit
    expert.deadline = 0.1
    obs, _ = env.reset(seed=0)
    assert step() == [(False, False)]


def _scenario2_steps(expert: GNEExpert, steps: int, on_step=None) -> None:
    """``steps`` closed-loop steps of scenario 2 (α = 0.5) with ``expert`` driving both players."""
    env = payload_carry_v0.parallel_env(scenario=paper_scenario(2), alpha=0.5, max_cycles=steps + 1)
    obs, _ = env.reset(seed=0)
    for index in range(steps):
        if on_step is not None:
            on_step(index)
        actions = expert.act(obs["robot"])
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})


@pytest.mark.parametrize("deadline", [0.1, None])
def test_after_a_failed_warm_lead_the_next_steps_start_interior_first(monkeypatch, deadline) -> None:
    """With a deadline, LEAD_SKIP steps after one whose semismooth lead ran past its cap start interior-first."""
    import experts.expert as expert_module
    from experts.deadline import LEAD_SKIP

    calls: list[tuple[int, bool]] = []
    step = {"index": 0}
    original = expert_module.solve_game

    def spy(*args, **kwargs):
        calls.append((step["index"], kwargs["interior_first"]))
        solution = original(*args, **kwargs)
        if step["index"] == 2:  # this step's lead "failed": its solve ran past the lead's cap
            cap = kwargs["solver"].warm_semismooth_iter
            solution = dataclasses.replace(solution, iterations=cap + 1 + solution.iterations)
        return solution

    monkeypatch.setattr(expert_module, "solve_game", spy)
    expert = GNEExpert("both", obstacles="hard", deadline=deadline)
    _scenario2_steps(expert, 4 + LEAD_SKIP, lambda index: step.update(index=index))
    assert {index for index, _ in calls} == set(range(4 + LEAD_SKIP))
    interior = [index for index, first in calls if first]
    assert sorted(set(interior)) == (list(range(3, 3 + LEAD_SKIP)) if deadline else [])
    assert expert.stats.interior_first == len(interior) and expert.stats.deadline_hits == 0


@pytest.mark.parametrize("deadline", [0.1, None])
def test_with_a_deadline_the_soft_games_warm_solves_start_interior_first(monkeypatch, deadline) -> None:
    calls = _spy_solve_order(monkeypatch)
    expert = GNEExpert("both", obstacles="soft", deadline=deadline)
    _scenario2_steps(expert, 4)
    assert calls == [(False, False)] + [(True, deadline is not None)] * 3
    assert expert.stats.soft_steps == 4 and expert.stats.deadline_hits == 0


def test_a_late_steps_answer_passes_the_late_filter(monkeypatch) -> None:
    """Only the answer of a step that ran out of time goes through the filter, and the filtered one is returned."""
    expert = GNEExpert("both", obstacles="hard", deadline=0.1)
    assert GNEExpert("both", late_filter=False)._late_filter is None
    assert set(expert._late_filter.filters) == {0, 1}  # type: ignore[union-attr]  # both players are controlled
    assert set(GNEExpert("robot")._late_filter.filters) == {1}  # type: ignore[union-attr]
    seen: list[np.ndarray] = []

    def shield(situation, actions):
        seen.append(actions.copy())
        return actions * 0.5, True

    monkeypatch.setattr(expert, "_late_filter", shield)
    returned: list[np.ndarray] = []
    env = payload_carry_v0.parallel_env(scenario=paper_scenario(2), alpha=0.5, max_cycles=5)
    obs, _ = env.reset(seed=0)
    for deadline in (0.1, 0.1, 1e-6, 0.1):
        expert.deadline = deadline
        actions = expert.act(obs["robot"])
        returned.append(actions)
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    assert len(seen) == 1 and expert.stats.deadline_hits == 1 and expert.stats.late_filtered == 1
    np.testing.assert_array_equal(returned[2], 0.5 * seen[0])  # the late step's answer, filtered


def test_the_default_is_the_fallback_game_with_the_realtime_budget_and_paper_the_papers() -> None:
    from experts.expert import REALTIME_DEADLINE

    default, paper = GNEExpert("robot"), GNEExpert.paper("robot", margin=0.1)
    assert (default.obstacles, default.deadline, default.anytime) == ("fallback", REALTIME_DEADLINE, True)
    assert default._late_filter is not None and default.config.dt / 5 >= REALTIME_DEADLINE  # well below dt
    assert GNEExpert("robot", deadline=None).deadline is None  # no budget: results depend only on the seeds
    assert (paper.obstacles, paper.deadline, paper.players, paper.margin) == ("hard", None, "robot", 0.1)
    assert GNEExpert.paper("robot", deadline=REALTIME_DEADLINE).deadline == REALTIME_DEADLINE
    assert GNEExpert.paper("robot", obstacles="soft").obstacles == "soft"  # its options override its own
    small = dataclasses.replace(CONFIG, max_obstacles=1)  # the builds of one obstacle slot only
    realtime = GNEExpert.realtime("robot", small)
    assert (realtime.obstacles, realtime.deadline, realtime.players) == ("fallback", REALTIME_DEADLINE, "robot")
    assert realtime._built == {0, 1} and default._built == set()  # built before its first step
    assert GNEExpert.realtime("robot", small, obstacles="soft", deadline=0.05).deadline == 0.05


def test_a_steps_budget_starts_once_its_solvers_are_built(monkeypatch) -> None:
    """The first step of an obstacle count builds its solvers before its clock starts, and only that step."""
    import time

    import experts.expert as expert_module

    built: list[tuple[int, bool]] = []
    original = expert_module.prepare

    def slow(key, *args, **kwargs):  # a build from an empty disk cache takes minutes: here 0.3 s
        built.append((key[1], key[3]))
        time.sleep(0.3)
        return original(key, *args, **kwargs)

    monkeypatch.setattr(expert_module, "prepare", slow)
    env = PayloadCarryRobotEnv(scenario=3, config=CONFIG, human=VirtualTargetHuman(), alpha=0.05, max_cycles=3)
    expert = GNEExpert("robot", config=CONFIG, deadline=0.1)
    obs, _ = env.reset(seed=0)
    count = len(env.unwrapped.situation().obstacles)
    for _ in range(3):
        obs, *_ = env.step(expert.act(obs))
    # the fallback's hard and soft games and the soft game's continuation solver, once
    assert built == [(count, False), (count, True), (count, True)]
    assert expert.stats.deadline_hits == 0 and expert.stats.step_times[0] < 0.3  # the build was not in the step


def test_the_fallback_game_answers_the_hard_case() -> None:
    expert = GNEExpert("robot", config=CONFIG, deadline=None)
    env = _scenario3(expert, *HARD_CASE)
    stats = expert.stats
    assert stats.steps == env.unwrapped.core.t and stats.unrecovered == 0 and stats.soft_steps > 0


def test_a_late_steps_measured_tail_is_kept_in_hand_by_the_next_solves(monkeypatch) -> None:
    """The reserve a step's solves leave is the longest tail of the late steps so far (decaying), at least
    ``LATE_RESERVE`` of the budget."""
    import experts.deadline as deadline_module
    import experts.expert as expert_module

    limits: list[float] = []
    original = expert_module.solve_game

    def spy(*args, **kwargs):
        limits.append(kwargs["time_limit"])
        return original(*args, **kwargs)

    monkeypatch.setattr(expert_module, "solve_game", spy)
    monkeypatch.setattr(deadline_module, "_TAILS", {})
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=15)
    expert = GNEExpert("both", obstacles="hard", deadline=0.1)
    obs, _ = env.reset(seed=0)

    def step() -> float:
        nonlocal obs
        limits.clear()
        actions = expert.act(obs["robot"])
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
        return limits[0]

    first = step()  # no late step yet: the fixed share
    assert 0.1 - deadline_module.LATE_RESERVE * 0.1 - 0.01 < first <= 0.1 - deadline_module.LATE_RESERVE * 0.1
    assert deadline_module._TAILS == {}  # an answered step measures nothing
    expert.deadline = 1e-6
    step()  # out of time: its tail (packing, the iterate's plan) is measured
    key = ("hard", len(scenario.obstacles))  # per formulation and obstacle count
    tail = deadline_module._TAILS[key]
    assert 0 < tail < 0.05 and expert.stats.deadline_hits == 1
    deadline_module._TAILS[key] = 0.05  # as if a step had taken 50 ms after its solve's limit
    expert.deadline = 0.1
    assert 0.04 < step() <= 0.05  # the next solve leaves those 50 ms in hand
    expert.deadline = 1e-6
    step()  # a short tail does not erase the long one at once: it decays
    assert deadline_module._TAILS[key] == pytest.approx(deadline_module.TAIL_DECAY * 0.05)


# A closed-loop scenario-3 step (α = 0.5) where the fast robot has carried the payload out of the band beside the
# obstacle: the hard game is infeasible and the soft game's cold solve runs out of iterations.
STUCK_STEP = {
    "x0": [[-1.0038847029209137, 5.932486534118652, 0.6780240535736084, -0.5222213789820671],
           [-0.7136537432670593, 2.886841058731079, 1.610939383506775, -0.6426759958267212]],
    "targets": [[7.999999821186066, 2.0000000596046448], [7.999999821186066, 5.0]],
    "obstacles": [[0.0, 4.0000001192092896, 0.5]],
}  # fmt: skip


def test_the_soft_games_continuation_answers_a_step_its_cold_solve_does_not() -> None:
    from experts.expert import CONTINUATION
    from hrc_env.observation import Situation

    situation = Situation(*(np.array(STUCK_STEP[k]) for k in ("x0", "targets", "obstacles")), 0.5, 0.5, 0.87)
    expert = GNEExpert("both", config=CONFIG, obstacles="fallback", deadline=None)
    cold = expert._solve(situation, None, soft=True)
    assert not cold.converged  # the case is one: the soft game's cold solve alone fails
    expert.stats.clear()
    actions = expert.act_situation(situation)
    stats = expert.stats
    assert stats.continuations == 1 and stats.soft_steps == 1 and stats.unrecovered == 0 and stats.fallbacks == 0
    assert expert.solution is not None and expert.solution.converged and expert.solution.soft
    assert expert.solution.parameters[-2] == expert.obstacle_slack.weight  # the answer is the full penalty's game
    assert np.allclose(actions, expert.solution.accelerations[:, 0] / CONFIG.a_max_array[:, None], atol=1e-9)
    assert all(0 < factor < 1 for factor in CONTINUATION)


def _into_an_obstacle(monkeypatch, late_filter: bool):
    """A soft expert with a deadline, one step on time beside an obstacle, then solves that run out of time with
    an iterate that drives both players into it at full acceleration; returns the expert, the env, its
    observation, the last actions and the on-time plan."""
    import experts.expert as expert_module
    from experts.mcp import MCPStatus

    base = paper_scenario(2)
    middle = 0.5 * (base.human_start[:2] + base.robot_start[:2])
    centre = middle + 0.9 * np.array([np.sqrt(0.5), -np.sqrt(0.5)])  # 0.4 m beside the payload
    scenario = dataclasses.replace(base, obstacles=np.array([[*centre, 0.5]]), name="beside")
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=15)
    expert = GNEExpert("both", obstacles="soft", deadline=0.1, late_filter=late_filter)
    obs, _ = env.reset(seed=0)
    actions = expert.act(obs["robot"])  # on time: a plan that keeps clear
    plan = expert.solution
    assert plan is not None and plan.converged and plan.obstacle_slack.max() <= expert.solver.tol
    original = expert_module.solve_game

    def into_the_obstacle(*args, **kwargs):
        solution = original(*args, **kwargs)
        toward = centre - solution.positions[:, :1]  # from each player's position, at full acceleration
        push = toward / np.linalg.norm(toward, axis=-1, keepdims=True) * CONFIG.a_max_array[:, None, None]
        accelerations = np.broadcast_to(push, solution.accelerations.shape).copy()
        return dataclasses.replace(solution, status=MCPStatus.TIME_LIMIT, converged=False, accelerations=accelerations)

    monkeypatch.setattr(expert_module, "solve_game", into_the_obstacle)
    return expert, env, obs, actions, plan


def test_a_late_plan_through_an_obstacle_answers_only_if_replaying_would_not_keep_clear(monkeypatch) -> None:
    """Without the late filter, an unconverged iterate that drives the payload into an obstacle does not displace
    the previous plan's remainder that keeps clear of it; without a plan to replay, its (least-violation) plan
    answers."""
    expert, env, obs, actions, plan = _into_an_obstacle(monkeypatch, late_filter=False)
    obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    actions = expert.act(obs["robot"])
    assert expert.stats.deadline_hits == 1 and expert.stats.fallbacks == 1 and expert.stats.late_iterates == 0
    assert expert.solution is plan and np.allclose(actions, expert._normalize(plan.accelerations[:, 1]))
    expert.solution = None  # nothing to replay: the iterate's plan, which pays for the penetration, answers
    obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    expert.act(obs["robot"])
    assert expert.stats.late_iterates == 1 and expert.solution is not None
    assert expert.solution.obstacle_slack.max() > 0.01


def test_with_the_late_filter_the_iterates_plan_answers_through_the_filter(monkeypatch) -> None:
    """With the filter (the default) the late step takes the fresher plan, however deep it penetrates, and the
    action applied is the filter's on the player's own observation."""
    from experts.safety import PASSED, SafetyFilter

    expert, env, obs, actions, plan = _into_an_obstacle(monkeypatch, late_filter=True)
    obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    actions = expert.act(obs["robot"])
    stats = expert.stats
    assert stats.deadline_hits == 1 and stats.fallbacks == 0 and stats.late_iterates == 1
    assert expert.solution is not plan and expert.solution is not None
    assert expert.solution.obstacle_slack.max() > 0.01  # the plan pays for a penetration
    proposed = expert._normalize(expert.solution.accelerations[:, 0])
    shield = SafetyFilter(task=CONFIG)  # the robot's filter on its own observation gives the same action
    np.testing.assert_allclose(actions[1], shield.filter(obs["robot"], proposed[1]), atol=1e-5)
    assert stats.late_filtered == (shield.last_status != PASSED)


@pytest.mark.parametrize("deadline", [None, 0.1])
def test_a_step_with_a_deadline_defers_the_garbage_collector(monkeypatch, deadline: float | None) -> None:
    """Inside a step with a deadline no collection can start (it is deferred to after the step); without one, and
    after the step, the collector is as it was."""
    import gc

    import experts.expert as expert_module

    seen: list[bool] = []
    original = expert_module.solve_game

    def spy(*args, **kwargs):
        seen.append(gc.isenabled())
        return original(*args, **kwargs)

    monkeypatch.setattr(expert_module, "solve_game", spy)
    env = payload_carry_v0.parallel_env(scenario=paper_scenario(2), alpha=0.5, max_cycles=5)
    expert = GNEExpert("both", deadline=deadline)
    obs, _ = env.reset(seed=0)
    assert gc.isenabled()
    expert.act(obs["robot"])
    assert seen and all(enabled == (deadline is None) for enabled in seen)
    assert gc.isenabled()
    gc.disable()  # a caller's own choice is kept
    try:
        expert.act(env.step(dict.fromkeys(("human", "robot"), np.zeros(2)))[0]["robot"])
        assert not gc.isenabled()
    finally:
        gc.enable()


@pytest.mark.parametrize(("left", "attempts"), [(0.0, [False]), (0.5, [False]), (3.0, [False, True])])
def test_no_attempt_starts_without_time_for_it(monkeypatch, left: float, attempts: list[bool]) -> None:
    """Once the budget less the reserve leaves less than ``MIN_ATTEMPT`` of it, the step's next attempt (here the
    fallback's soft warm solve) does not start: its setup and packing alone would take what is left. The step is
    late and answered as one. With three times that left the attempt starts. ``left`` is in ``MIN_ATTEMPT``s of
    the budget, what the hard warm solve leaves of its limit."""
    import time

    import experts.deadline as deadline_module
    import experts.expert as expert_module
    from experts.mcp import MCPStatus

    env = payload_carry_v0.parallel_env(scenario=paper_scenario(2), alpha=0.5, max_cycles=5)
    expert = GNEExpert("both", deadline=0.1)
    obs, _ = env.reset(seed=0)
    actions = expert.act(obs["robot"])  # on time: the plan to fall back on
    assert expert.stats.deadline_hits == 0
    calls: list[bool] = []
    original = expert_module.solve_game

    def infeasible_and_slow(*args, **kwargs):  # the hard warm solve: stopped by the infeasibility test, late
        calls.append(kwargs["obstacle_slack"] is not None)
        solution = original(*args, **kwargs)
        if kwargs["obstacle_slack"] is not None:
            return solution
        keep = left * deadline_module.MIN_ATTEMPT * expert.deadline
        time.sleep(max(kwargs["time_limit"] - keep - solution.solve_time, 0.0))
        return dataclasses.replace(solution, status=MCPStatus.INFEASIBLE, converged=False)

    monkeypatch.setattr(expert_module, "solve_game", infeasible_and_slow)
    obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    expert.act(obs["robot"])
    assert calls == attempts
    stats = expert.stats
    if len(attempts) == 1:
        assert stats.deadline_hits == 1 and stats.late_iterates + stats.fallbacks == 1
    assert stats.step_times[-1] < 0.1


def test_prime_solves_the_first_step_without_the_deadline_and_act_answers_from_it() -> None:
    """With a budget no solve fits (1 µs), the primed first step still converges; ``act`` on the same observation
    returns its answer without a new step, and the deadline holds again for the next one."""
    env = payload_carry_v0.parallel_env(scenario=paper_scenario(2), alpha=0.5, max_cycles=5)
    expert = GNEExpert("both", deadline=1e-6)
    obs, _ = env.reset(seed=0)
    primed = expert.prime(obs["robot"])
    stats = expert.stats
    assert expert.deadline == 1e-6 and stats.deadline_hits == 0 and stats.steps == 1
    assert expert.solution is not None and expert.solution.converged
    assert len(stats.prime_times) == 1 and stats.step_times == []  # not a step the loop waits for
    np.testing.assert_array_equal(expert.act(obs["robot"]), primed)
    assert stats.steps == 1 and stats.step_times == []  # the answer of that step, not a new one
    obs, *_ = env.step({"human": primed[0], "robot": primed[1]})
    expert.act(obs["robot"])
    assert stats.steps == 2 and stats.deadline_hits == 1 and len(stats.step_times) == 1
    assert stats.late_iterates + stats.fallbacks == 1  # late, answered by the primed plan's iterate or remainder


def test_prime_without_a_deadline_is_act() -> None:
    env = payload_carry_v0.parallel_env(scenario=paper_scenario(2), alpha=0.5, max_cycles=5)
    obs, _ = env.reset(seed=0)
    robot = GNEExpert("robot", deadline=None)
    primed = robot.prime(obs["robot"])
    assert primed.shape == (2,)
    np.testing.assert_array_equal(primed, GNEExpert("robot", deadline=None).act(obs["robot"]))
    assert robot.stats.steps == 1 and len(robot.stats.prime_times) == 1 and robot.stats.step_times == []
