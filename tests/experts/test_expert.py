"""The receding-horizon expert: protocol, plug-in points, fallbacks, and closed-loop acceptance."""

import dataclasses
import itertools

import numpy as np
import pytest

from experts.expert import GNEExpert
from experts.mcp import SolverConfig
from hrc_env import Scenario, TaskConfig, paper_scenario, payload_carry_v0
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import PolicyHuman, VirtualTargetHuman
from hrc_env.rollout import rollout_parallel

STRAIGHT = float(np.hypot(8.0 + 1.5, 2.0 - 6.5))  # the human's start-to-target distance in the paper scenarios


@pytest.fixture(scope="module")
def closed_loop():
    """Paper scenarios 1 and 2 at α ∈ {0.05, 0.5}, both players driven by one expert."""
    runs = {}
    for scenario in (1, 2):
        for alpha in (0.05, 0.5):
            env = payload_carry_v0.parallel_env(scenario=scenario, alpha=alpha)
            expert = GNEExpert.paper("both")
            trajectory, metrics = rollout_parallel(env, expert.policies(), seed=0)
            runs[scenario, alpha] = (trajectory, metrics, expert.stats)
            stats = expert.stats.summary()
            print(f"scenario {scenario} α={alpha}: {metrics} | solver {stats}")
    return runs


@pytest.mark.parametrize("key", [(1, 0.05), (1, 0.5), (2, 0.05), (2, 0.5)])
def test_paper_scenarios_reach_the_goal_without_unrecovered_failures(closed_loop, key):
    _, metrics, stats = closed_loop[key]
    assert metrics["reached_goal"] == 1.0 and metrics["collision_free"] == 1.0
    assert metrics["max_distance_error"] <= TaskConfig().drop_distance
    assert stats.unrecovered == 0


def test_leader_follower_human_walks_straight(closed_loop):
    _, metrics, _ = closed_loop[1, 0.05]
    assert metrics["human_path_length"] <= 1.05 * STRAIGHT


def test_obstacle_normalized_human_path_is_longer(closed_loop):
    # The paper's claim (scenario 2): with α = 0.5 the human shares the avoidance and walks further.
    assert closed_loop[2, 0.5][1]["human_path_length"] > closed_loop[2, 0.05][1]["human_path_length"]


def test_margin_keeps_the_payload_that_far_from_the_obstacle(closed_loop):
    """A teacher margin δ: the closed loop then clears the obstacle by about δ instead of riding its edge."""
    margin = 0.1
    env = payload_carry_v0.parallel_env(scenario=2, alpha=0.05)
    expert = GNEExpert.paper("both", margin=margin)
    _, metrics = rollout_parallel(env, expert.policies(), seed=0)
    plain = closed_loop[2, 0.05][1]["min_clearance"]
    assert plain < 0.02  # the paper's expert touches the obstacle: its constraint is active
    assert metrics["min_clearance"] >= margin - 0.01 and metrics["reached_goal"] == 1.0
    assert expert.stats.unrecovered == 0


@pytest.mark.parametrize("margin", [-0.1, float("nan"), 1e6])
def test_margin_out_of_range_names_the_field(margin):
    with pytest.raises(ValueError, match="margin"):
        GNEExpert("robot", margin=margin)


def test_players_select_the_returned_actions():
    env = payload_carry_v0.parallel_env(scenario=2, alpha=0.05)
    obs, _ = env.reset(seed=0)
    both = GNEExpert.paper("both").act(obs["robot"])
    robot = GNEExpert.paper("robot").act(obs["robot"])
    human = GNEExpert.paper("human").act(obs["human"])
    assert both.shape == (2, 2) and robot.shape == (2,) and human.shape == (2,)
    np.testing.assert_allclose(robot, both[1], atol=1e-6)
    np.testing.assert_allclose(human, both[0], atol=1e-6)
    assert np.all(np.linalg.norm(both, axis=1) <= 1.0 + 1e-12)
    with pytest.raises(ValueError, match="players"):
        GNEExpert("dog")
    with pytest.raises(ValueError, match="alpha"):
        GNEExpert(alpha=1.5)


def test_policies_share_one_solve_per_step():
    env = payload_carry_v0.parallel_env(scenario=1, alpha=0.05, max_cycles=5)
    expert = GNEExpert.paper("both")
    rollout_parallel(env, expert.policies(), seed=0)
    assert expert.stats.steps == 5 and len(expert.stats.solve_times) == 5


def _two_sided_scenario() -> Scenario:
    """Paper scenario 2's start and targets with one obstacle near each player: each ranks its own first."""
    base = paper_scenario(2)
    obstacles = np.array([[0.5, 8.0, 0.4], [-5.5, 3.0, 0.4]])  # near the human, near the robot
    return dataclasses.replace(base, obstacles=obstacles, name="two-sided")


def test_policies_share_one_solve_per_step_whatever_order_each_agent_sees():
    """Each agent's observation lists the obstacles nearest first, so here the two agents see them in opposite
    orders; the expert still solves once per step (both views are one situation)."""
    from hrc_env.observation import decode_observation

    env = payload_carry_v0.parallel_env(scenario=_two_sided_scenario(), alpha=0.3, max_cycles=5)
    obs, _ = env.reset(seed=0)
    seen = [decode_observation(obs[agent], i, env.unwrapped.config.max_obstacles).obstacles
            for i, agent in enumerate(("human", "robot"))]  # fmt: skip
    assert np.allclose(seen[0], seen[1][::-1], atol=1e-5) and not np.allclose(seen[0], seen[1], atol=1e-5)
    expert = GNEExpert.paper("both")
    rollout_parallel(env, expert.policies(), seed=0)
    assert expert.stats.steps == 5 and len(expert.stats.solve_times) == 5


def test_warm_steps_start_from_the_previous_solves_pivots(monkeypatch):
    """Each warm step hands the sparse LU's pivot order of the previous solve to the next (its first system then
    refactorises instead of factorising afresh)."""
    import experts.expert as expert_module

    calls = []
    original = expert_module.solve_game

    def recording(*args, **kwargs):
        solution = original(*args, **kwargs)
        calls.append((kwargs.get("warm_start") is not None, kwargs.get("pivots"), solution.pivots))
        return solution

    monkeypatch.setattr(expert_module, "solve_game", recording)
    env = payload_carry_v0.parallel_env(scenario=2, alpha=0.05, max_cycles=6)
    rollout_parallel(env, GNEExpert.paper("both").policies(), seed=0)
    assert len(calls) == 6 and not calls[0][0] and calls[0][1] is None
    for (_, _, previous), (warm, pivots, _) in itertools.pairwise(calls):
        assert warm and pivots is previous is not None


def test_label_from_state_matches_the_closed_loop_action():
    env = payload_carry_v0.parallel_env(scenario=1, alpha=0.05)
    obs, _ = env.reset(seed=0)
    expert = GNEExpert.paper("both")
    np.testing.assert_allclose(expert.label(env.state()), expert.label(env.situation()), atol=1e-4)
    np.testing.assert_allclose(expert.label(env.situation()), expert.act(obs["robot"]), atol=1e-4)


def test_drives_the_gym_robot_with_the_virtual_target_human():
    env = PayloadCarryRobotEnv(scenario=3, human=VirtualTargetHuman(), alpha=0.05, max_cycles=15)
    expert = GNEExpert.paper("robot")
    obs, _ = env.reset(seed=3)
    while True:
        obs, _, term, trunc, info = env.step(expert.act(obs))
        if term or trunc:
            break
    assert expert.stats.steps == info["t"] and expert.stats.unrecovered == 0
    assert abs(info["distance_error"]) <= 0.1


def test_expert_human_side_drives_the_gym_human():
    human_expert = GNEExpert.paper("human")
    robot_expert = GNEExpert.paper("robot")
    env = PayloadCarryRobotEnv(scenario=1, human=PolicyHuman(human_expert), alpha=0.05, max_cycles=10)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_, info = env.step(robot_expert.act(obs))
    # Both sides solve the same game from the same state, so the human did what the robot's plan expected.
    assert abs(info["distance_error"]) <= 0.051 and human_expert.stats.steps == 10


def test_failing_solver_falls_back_and_never_crashes():
    """With a one-iteration budget most solves fail: the expert must use its fallbacks and keep going."""
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=12)
    good = GNEExpert.paper("both")
    obs, _ = env.reset(seed=0)
    for _ in range(3):  # a few converged steps give the starved expert a plan to fall back on
        obs, *_ = env.step({a: good.policies()[a].act(obs[a]) for a in env.agents})
    starved = GNEExpert.paper("both", solver=SolverConfig(max_iter=1))
    starved.solution = good.solution
    while env.agents:
        actions = starved.act(obs["robot"])
        assert np.all(np.isfinite(actions)) and np.all(np.linalg.norm(actions, axis=1) <= 1 + 1e-12)
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    stats = starved.stats
    assert stats.failures > 0 and stats.cold_restarts > 0 and stats.fallbacks > 0
    assert stats.steps == 9 and stats.summary()["failures"] == stats.failures
    assert stats.failed_iterates == 0  # the paper's expert replays its plan


def test_a_soft_step_whose_solves_all_fail_is_answered_by_its_iterates_plan():
    """The soft game has a plan for every finite iterate: a step whose solves (continuation included) all fail
    applies it, unless replaying the previous plan would keep clearer of the obstacle."""
    scenario = paper_scenario(2)
    env = payload_carry_v0.parallel_env(scenario=scenario, alpha=0.5, max_cycles=12)
    good = GNEExpert("both", obstacles="soft", deadline=None)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step({a: good.policies()[a].act(obs[a]) for a in env.agents})
    starved = GNEExpert("both", obstacles="soft", solver=SolverConfig(max_iter=1), deadline=None)  # no plan at first
    while env.agents:
        before = starved.stats.failed_iterates
        actions = starved.act(obs["robot"])
        assert np.all(np.isfinite(actions)) and np.all(np.linalg.norm(actions, axis=1) <= 1 + 1e-12)
        if starved.stats.failed_iterates > before:  # answered by the iterate's plan, which becomes the plan
            plan = starved.solution
            assert plan is not None and not plan.converged and plan.soft
            assert np.allclose(actions, starved._normalize(plan.accelerations[:, 0]))
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    stats = starved.stats
    assert stats.continuations == stats.steps >= 3 and stats.deadline_hits == stats.late_iterates == 0
    assert stats.failed_iterates > 0 and stats.failed_iterates + stats.fallbacks == stats.steps
    assert stats.unrecovered == 0 and stats.summary()["failed_iterates"] == stats.failed_iterates


def test_plan_starts_with_the_action_and_shifts_on_fallback():
    """plan()[:, 0] is the returned action; after k fallbacks the plan is the old solution's remainder."""
    env = payload_carry_v0.parallel_env(scenario=paper_scenario(2), alpha=0.5, max_cycles=12)
    good = GNEExpert.paper("both")
    assert np.isnan(good.plan()).all() and good.plan().shape == (2, good.horizon, 2)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        actions = good.act(obs["robot"])
        plan = good.plan()
        assert np.isfinite(plan).all() and np.all(np.linalg.norm(plan, axis=-1) <= 1 + 1e-12)
        np.testing.assert_allclose(plan[:, 0], actions, atol=1e-12)
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    starved = GNEExpert.paper("both", solver=SolverConfig(max_iter=1))
    starved.solution = good.solution
    offsets = []
    while env.agents:
        actions = starved.act(obs["robot"])
        plan = starved.plan()
        if starved.solution is None:
            assert np.isnan(plan).all()
        else:
            offsets.append(starved._plan_offset)
            kept = starved.horizon - starved._plan_offset
            np.testing.assert_allclose(plan[:, 0], actions, atol=1e-12)
            assert np.isfinite(plan[:, :kept]).all() and np.isnan(plan[:, kept:]).all()
        obs, *_ = env.step({"human": actions[0], "robot": actions[1]})
    assert max(offsets) >= 1  # at least one fallback shifted the plan
