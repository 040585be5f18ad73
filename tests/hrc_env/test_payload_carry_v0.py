"""PettingZoo environment: the official API/seed/render/max-cycles tests, plus the rules themselves."""

import types

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test, seed_test

from hrc_env import Scenario, ScenarioSampler, TaskConfig, dynamics, payload_carry_v0
from hrc_env.envs.parallel import PayloadCarryParallelEnv
from hrc_env.observation import decode_observation, decode_state, observation_size
from tests.hrc_env import pettingzoo_probe as probe

SCENARIOS = [1, 2, 3, None, ScenarioSampler(n_obstacles=3)]
NO_FAILURE = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=["paper1", "paper2", "paper3", "random", "random3"])
def test_parallel_api(scenario):
    parallel_api_test(probe.parallel(PayloadCarryParallelEnv, scenario=scenario), num_cycles=200)


def test_unknown_reset_options_are_refused():
    with pytest.raises(ValueError, match=r"unknown keys \['alhpa'\]"):
        payload_carry_v0.parallel_env().reset(seed=0, options={"alhpa": 0.3})


@pytest.mark.parametrize("scenario", SCENARIOS, ids=["paper1", "paper2", "paper3", "random", "random3"])
def test_aec_api(scenario):
    api_test(probe.aec(PayloadCarryParallelEnv, scenario=scenario), num_cycles=200)


@pytest.mark.parametrize("scenario", [2, None])
def test_parallel_seed(scenario):
    parallel_seed_test(lambda: payload_carry_v0.parallel_env(scenario=scenario, alpha=(0.05, 0.5)), num_cycles=200)


@pytest.mark.parametrize("scenario", [3, None])
def test_aec_seed(scenario):
    seed_test(lambda: payload_carry_v0.env(scenario=scenario, alpha=(0.05, 0.5)), num_cycles=200)


def test_render():
    render_test(lambda render_mode: payload_carry_v0.env(scenario=2, render_mode=render_mode))
    env = payload_carry_v0.parallel_env(scenario=2, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # something was drawn


def test_max_cycles():
    # Random actions drop the payload within a few steps; with failures non-terminal the budget is what ends it.
    def parallel(**kwargs):
        return payload_carry_v0.parallel_env(config=NO_FAILURE, **kwargs)

    def aec(**kwargs):
        return payload_carry_v0.env(config=NO_FAILURE, **kwargs)

    max_cycles_test(types.SimpleNamespace(parallel_env=parallel, env=aec))


def test_observations_decode_to_the_situation():
    env = payload_carry_v0.parallel_env(scenario=ScenarioSampler(n_obstacles=2))
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = env.step({a: rng.uniform(-0.2, 0.2, 2).astype(np.float32) for a in env.agents})
    truth = env.situation()
    for agent, index in (("human", 0), ("robot", 1)):
        assert obs[agent].shape == (observation_size(3),) and obs[agent].dtype == np.float32
        assert env.observation_space(agent).contains(obs[agent])
        got = decode_observation(obs[agent], index, 3)
        np.testing.assert_allclose(got.x0, truth.x0, atol=1e-5)
        np.testing.assert_allclose(got.targets, truth.targets, atol=1e-5)
        order = np.argsort(got.obstacles[:, 0])
        np.testing.assert_allclose(got.obstacles[order], truth.obstacles[np.argsort(truth.obstacles[:, 0])], atol=1e-5)
        assert (got.alpha, got.beta) == pytest.approx((0.05, 0.05))
        assert got.time_left == pytest.approx(0.95)
    state = env.state()
    assert env.state_space.contains(state)
    from_state = decode_state(state, 3)
    np.testing.assert_allclose(from_state.x0, truth.x0, atol=1e-5)
    np.testing.assert_allclose(from_state.obstacles, truth.obstacles, atol=1e-5)


def test_obstacles_are_sorted_nearest_first_and_absent_slots_are_zero():
    scenario = Scenario([0, 0, 0, 0], [3, 0, 0, 0], [0, 9], 0.0, [[6.5, 0.0, 0.5], [0.0, 3.0, 0.5]])
    env = payload_carry_v0.parallel_env(scenario=scenario)
    obs, _ = env.reset(seed=0)
    human = obs["human"]
    np.testing.assert_allclose(human[13:17], [0.0, 3.0, 0.5, 1.0])  # nearer to the human
    np.testing.assert_allclose(human[17:21], [6.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(human[21:25], 0.0)  # absent third slot
    np.testing.assert_allclose(obs["robot"][13:17], [3.5, 0.0, 0.5, 1.0])  # nearer to the robot


def test_rewards_are_negative_stage_costs_plus_penalties():
    cfg = TaskConfig()
    env = payload_carry_v0.parallel_env(scenario=2, config=cfg)
    env.reset(seed=0)
    u = {"human": np.array([0.3, -0.1]), "robot": np.array([0.8, 0.6])}
    _, rewards, *_ = env.step(u)
    x, targets = env.core.positions[1], env.core.targets
    a = np.array([u["human"] * 5.0, u["robot"] * 25.0])
    slack = dynamics.band_violation(x[0], x[1], 3.0, 0.05)
    out_of_band = abs(dynamics.distance_error(x[0], x[1], 3.0)) > 0.05
    expected = -(((x - targets) ** 2).sum(axis=1) + 0.1 * (a**2).sum(axis=1)) - 1.0 * out_of_band
    expected[1] -= 1e3 * slack**2
    assert out_of_band  # this input leaves the band, so the penalty and the slack cost are exercised
    assert rewards["human"] == pytest.approx(expected[0], rel=1e-12)
    assert rewards["robot"] == pytest.approx(expected[1], rel=1e-12)


def test_action_projection_and_speed_limit():
    env = payload_carry_v0.parallel_env(scenario=1, config=NO_FAILURE)
    env.reset(seed=0)
    env.step({"human": np.array([3.0, 4.0]), "robot": np.array([0.0, 0.0])})
    np.testing.assert_allclose(env.core.accelerations[0, 0], [3.0, 4.0])  # (0.6, 0.8) · a_max = 5
    for _ in range(30):
        env.step({"human": np.array([1.0, 0.0]), "robot": np.array([1.0, 0.0])})
    speeds = np.linalg.norm(env.core.velocities[1 : env.core.t + 1], axis=2)
    assert speeds[:, 0].max() == pytest.approx(1.5) and speeds[:, 1].max() == pytest.approx(3.0)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([0.0, np.inf])])
def test_non_finite_actions_raise(bad):
    env = payload_carry_v0.parallel_env(scenario=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions\\[robot\\]"):
        env.step({"human": np.zeros(2), "robot": bad})


def test_collision_terminates_with_the_exact_segment_test():
    # The obstacle sits between the players' sample points: only the exact segment test sees it.
    scenario = Scenario([0, 0, 0, 0], [3, 0, 0, 0], [0, -9], 0.0, [[1.5, 0.3, 0.25]])
    env = payload_carry_v0.parallel_env(scenario=scenario)
    env.reset(seed=0)
    down = {"human": np.array([0.0, 1.0]), "robot": np.array([0.0, 0.2])}
    for _ in range(20):
        _, rewards, terms, _, infos = env.step(down)
        if terms["human"]:
            break
    assert infos["human"]["collision"] and not infos["human"]["dropped"]
    assert infos["human"]["min_clearance"] < 0
    assert infos["robot"]["episode"]["collision_free"] == 0.0
    assert rewards["robot"] < -100 and env.agents == []


def test_drop_terminates():
    env = payload_carry_v0.parallel_env(scenario=1)
    env.reset(seed=0)
    for _ in range(20):
        _, _, terms, truncs, infos = env.step({"human": np.array([-1.0, 0.0]), "robot": np.array([1.0, 0.0])})
        if terms["robot"]:
            break
    assert infos["robot"]["dropped"] and abs(infos["robot"]["distance_error"]) > 0.5
    assert not truncs["robot"] and infos["robot"]["episode"]["dropped"] == 1.0


def test_success_terminates_at_the_goal():
    scenario = Scenario([0, 0, 0, 0], [3, 0, 0, 0], [0.02, 0], 0.0)
    env = payload_carry_v0.parallel_env(scenario=scenario)
    env.reset(seed=0)
    _, _, terms, _, infos = env.step({"human": np.zeros(2), "robot": np.zeros(2)})
    assert terms["human"] and infos["human"]["success"] and infos["human"]["episode"]["reached_goal"] == 1.0


def test_truncation_at_episode_length():
    env = payload_carry_v0.parallel_env(scenario=1)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        *_, truncs, infos = env.step({"human": np.zeros(2), "robot": np.zeros(2)})
        steps += 1
    assert steps == 100 and truncs["human"] and infos["human"]["episode"]["final_time"] == pytest.approx(10.0)
    assert infos["human"]["episode"]["dropped"] == 0.0


def test_reset_options_and_weight_ranges():
    env = payload_carry_v0.parallel_env(scenario=None, alpha=(0.1, 0.9), beta=0.3)
    obs, _ = env.reset(seed=1)
    assert 0.1 <= obs["robot"][-3] <= 0.9 and obs["robot"][-2] == pytest.approx(0.3)
    obs, _ = env.reset(options={"scenario": 2, "alpha": 0.25})
    assert obs["robot"][-3] == pytest.approx(0.25) and env.core.n_obstacles == 1
    with pytest.raises(ValueError, match="alpha"):
        env.reset(options={"alpha": 1.0})
    with pytest.raises(ValueError, match="beta"):
        payload_carry_v0.parallel_env(beta=(0.5, 0.1))
    with pytest.raises(ValueError, match="render_mode"):
        payload_carry_v0.parallel_env(render_mode="ansi")
    with pytest.raises(ValueError, match="max_cycles"):
        payload_carry_v0.parallel_env(max_cycles=0)
    with pytest.raises(ValueError, match="scenario"):
        payload_carry_v0.parallel_env(scenario="paper")


def test_episode_metrics_match_the_trajectory():
    env = payload_carry_v0.parallel_env(scenario=2, config=NO_FAILURE, max_cycles=30)
    env.reset(seed=0)
    rng = np.random.default_rng(5)
    while env.agents:
        _, _, _, _, infos = env.step({a: rng.uniform(-0.3, 0.3, 2) for a in env.agents})
    m, traj = infos["robot"]["episode"], env.core.trajectory()
    errors = np.abs(np.linalg.norm(traj.positions[1:, 0] - traj.positions[1:, 1], axis=1) - 3.0)
    assert m["mean_distance_error"] == pytest.approx(errors.mean())
    assert m["max_distance_error"] == pytest.approx(errors.max())
    assert m["robot_effort"] == pytest.approx(np.linalg.norm(traj.accelerations[:, 1], axis=1).mean())
    assert m["steps"] == 30
