"""payload_carry_v1 and hrc_env/PayloadCarry-v1: APIs, the reward's formula, bounds and ordering, infos, docs."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

from hrc_env import Scenario, ScenarioSampler, TaskConfig, dynamics, payload_carry_v0, payload_carry_v1
from hrc_env.config import RewardV1Config
from hrc_env.envs.v1 import METRICS, OUTCOMES, PayloadCarryParallelEnvV1, PayloadCarryRobotEnvV1, v1_metrics
from hrc_env.metrics import episode_metrics
from hrc_env.registration import ENV_ID_V1
from tests.hrc_env import pettingzoo_probe as probe
from tests.hrc_env.test_docs import _number

NO_FAILURE = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)


@pytest.mark.parametrize("scenario", [2, None, ScenarioSampler(n_obstacles=3)], ids=["paper2", "random", "random3"])
def test_pettingzoo_apis(scenario):
    parallel_api_test(probe.parallel(PayloadCarryParallelEnvV1, scenario=scenario), num_cycles=200)
    api_test(probe.aec(PayloadCarryParallelEnvV1, scenario=scenario), num_cycles=200)


def test_pettingzoo_seeding():
    parallel_seed_test(lambda: payload_carry_v1.parallel_env(alpha=(0.05, 0.5)), num_cycles=200)
    seed_test(lambda: payload_carry_v1.env(alpha=(0.05, 0.5)), num_cycles=200)


@pytest.mark.parametrize("scenario", [3, None])
def test_gymnasium_and_sb3_checkers_with_warnings_as_errors(scenario):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID_V1, scenario=scenario).unwrapped)
        sb3_check_env(PayloadCarryRobotEnvV1(scenario=scenario), warn=True)
        gym.make("hrc_env/PayloadCarry-v0")  # registering v1 does not make Gymnasium deprecate v0


def test_observations_are_v0s():
    """Same scenario, same actions: v1 observes exactly what v0 does (shipped policies read it)."""
    v0, v1 = payload_carry_v0.parallel_env(scenario=2), payload_carry_v1.parallel_env(scenario=2)
    o0, _ = v0.reset(seed=0)
    o1, _ = v1.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        u = {a: rng.uniform(-0.1, 0.1, 2) for a in v0.agents}
        np.testing.assert_array_equal(o0["robot"], o1["robot"])
        np.testing.assert_array_equal(o0["human"], o1["human"])
        o0, r0, *_, i0 = v0.step(u)
        o1, _, *_, i1 = v1.step(u)
        for agent in ("human", "robot"):  # v0's reward is minus the stage cost minus its penalties
            penalty = 1.0 * (abs(i0[agent]["distance_error"]) > 0.05)
            assert i1[agent]["stage_cost"] == pytest.approx(-r0[agent] - penalty, rel=1e-12)


def test_reward_is_the_documented_formula():
    rc, cfg = RewardV1Config(), TaskConfig()
    env = payload_carry_v1.parallel_env(scenario=2)
    env.reset(seed=0)
    core = env.core
    x, targets = core.positions[0], core.targets
    phi0 = -min(0.5 * np.linalg.norm(x - targets, axis=1).sum(), 15.0) / 1.0
    u = {"human": np.array([0.3, -0.1]), "robot": np.array([0.8, 0.9])}  # the robot's is projected
    _, rewards, *_, infos = env.step(u)
    x = core.positions[1]
    phi1 = -min(0.5 * np.linalg.norm(x - targets, axis=1).sum(), 15.0)
    e = dynamics.distance_error(x[0], x[1], 3.0)
    shared = 0.99 * phi1 - phi0 - min(1.0, (e / 0.5) ** 2) - 0.1 * (abs(e) > 0.05)
    robot_u = u["robot"] / np.linalg.norm(u["robot"])
    assert rewards["human"] == pytest.approx(shared - 0.05 * u["human"] @ u["human"], rel=1e-12)
    assert rewards["robot"] == pytest.approx(shared - 0.05 * robot_u @ robot_u, rel=1e-12)
    assert abs(e) > 0.05 and not infos["robot"]["dropped"]  # the band terms are exercised
    assert rc.step_cost_bound(cfg) == pytest.approx(1.0 + 0.1 + 0.05 + 0.99 * 0.3)


def _rollout_rewards(reward, seed=3, steps=60):
    """Robot rewards and infos of one random three-obstacle episode under fixed random actions."""
    env = payload_carry_v1.parallel_env(scenario=ScenarioSampler(n_obstacles=3), config=NO_FAILURE, reward=reward)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        _, rewards, _, _, infos = env.step({a: rng.uniform(-0.15, 0.15, 2) for a in env.agents})
        out.append((rewards["robot"], infos["robot"]))
    return out


def test_clearance_cost_is_the_documented_formula():
    """w_c·max(0, 1 − c/c_m)² is the only difference a clearance weight makes, and 0 by default."""
    plain = _rollout_rewards(RewardV1Config())
    # the median clearance of the episode's safe steps as the margin: it exercises both branches
    margin = float(np.median([i["min_clearance"] for _, i in plain if not (i["collision"] or i["dropped"])]))
    costly = _rollout_rewards(RewardV1Config(clearance_weight=2.0, clearance_margin=margin))
    assert len(plain) == len(costly)
    inside = outside = 0
    for k, ((r0, info), (r1, info1)) in enumerate(zip(plain, costly, strict=True)):
        assert info["min_clearance"] == info1["min_clearance"]  # the reward changes no dynamics
        if info["collision"] or info["dropped"]:  # P(k) = P0 + c_max·(T − k), and c_max holds w_c
            assert r0 - r1 == pytest.approx(2.0 * (100 - k), abs=1e-9)
            continue
        c = info["min_clearance"]
        expected = 2.0 * max(0.0, 1.0 - max(c, 0.0) / margin) ** 2
        assert r0 - r1 == pytest.approx(expected, abs=1e-12)
        inside += expected > 0
        outside += expected == 0
    assert inside > 0 and outside > 0
    rc = RewardV1Config(clearance_weight=2.0)
    assert rc.step_cost_bound(TaskConfig()) == pytest.approx(RewardV1Config().step_cost_bound(TaskConfig()) + 2.0)
    assert all(r >= -rc.step_cost_bound(NO_FAILURE) - 1e-9 for r, i in costly if not (i["collision"] or i["dropped"]))


def _yank_return(k, max_steps=100):
    """Both agents still until step k, then the robot accelerates straight away from the human."""
    env = PayloadCarryRobotEnvV1(scenario=1, human="goal_seeking", max_cycles=max_steps)
    obs, _ = env.reset(seed=0)
    total, step, info = 0.0, 0, {}
    while True:
        away = -obs[4:6] / np.linalg.norm(obs[4:6])
        obs, reward, term, trunc, info = env.step((away if step >= k else np.zeros(2)).astype(np.float32))
        total += reward
        step += 1
        if term or trunc:
            return total, step, info


def test_dropping_later_scores_higher_and_failing_never_beats_carrying_on():
    returns = []
    for k in (0, 1, 2, 3):
        total, _, info = _yank_return(k)
        assert info["dropped"] and info["metrics"]["dropped"] == 1.0
        returns.append(total)
    assert returns == sorted(returns) and len(set(returns)) == 4
    # Zero actions until the end scores above any drop; the bound argument says by at least P0 = 10.
    env = payload_carry_v1.parallel_env(scenario=1, config=TaskConfig(terminate_on_drop=False))
    env.reset(seed=0)
    carried = 0.0
    while env.agents:
        _, rewards, *_ = env.step({"human": np.zeros(2), "robot": np.zeros(2)})
        carried += rewards["robot"]
    assert carried > returns[-1] + 10.0


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    scale=st.floats(0.0, 3.0),
    terminate=st.booleans(),
)
def test_every_reward_is_within_the_documented_bound(seed, scale, terminate):
    config = TaskConfig() if terminate else NO_FAILURE
    env = payload_carry_v1.parallel_env(config=config, alpha=(0.05, 0.9))
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    bound = RewardV1Config().reward_bound(config, env.max_cycles)
    cost = RewardV1Config().step_cost_bound(config)
    while env.agents:
        _, rewards, _, _, infos = env.step({a: rng.uniform(-scale, scale, 2) for a in env.agents})
        for agent, reward in rewards.items():
            assert abs(reward) <= bound + 1e-9
            failed = infos[agent]["collision"] or infos[agent]["dropped"]
            assert failed or reward >= -cost - 1e-9


def test_infos_use_the_v1_names_and_metrics_survive_the_standard_wrappers():
    from stable_baselines3.common.monitor import Monitor

    for wrapper in (Monitor, gym.wrappers.RecordEpisodeStatistics):
        env = wrapper(gym.make(ENV_ID_V1, scenario=2, human="goal_seeking"))
        _, info = env.reset(seed=0)
        assert set(OUTCOMES) <= set(info) and "success" not in info and "stage_cost" in info
        while True:
            _, _, term, trunc, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
            if term or trunc:
                break
        assert set(info["metrics"]) == set(METRICS) and "episode" in info  # the wrapper's, next to ours
        assert info["metrics"]["dropped"] == 1.0 and info["metrics"]["safe"] == 0.0 and not info["safe"]


def test_metrics_are_episode_metrics_renamed():
    env = payload_carry_v1.parallel_env(scenario=2, config=NO_FAILURE, max_cycles=30)
    env.reset(seed=0)
    rng = np.random.default_rng(5)
    while env.agents:
        *_, infos = env.step({a: rng.uniform(-0.3, 0.3, 2) for a in env.agents})
    legacy = episode_metrics(env.core.trajectory(), 0.05, 0.5)
    metrics = infos["robot"]["metrics"]
    assert metrics == v1_metrics(legacy) and tuple(metrics) == METRICS
    assert metrics["goal_reached"] == legacy["reached_goal"] and metrics["collision"] == legacy["collided"]
    assert metrics["safe"] == float(legacy["collision_free"] and not legacy["dropped"])


def test_success_bonus_on_the_goal_step():
    scenario = Scenario([0, 0, 0, 0], [3, 0, 0, 0], [0.02, 0], 0.0)
    env = payload_carry_v1.parallel_env(scenario=scenario)
    env.reset(seed=0)
    _, rewards, terms, _, infos = env.step({"human": np.zeros(2), "robot": np.zeros(2)})
    assert terms["robot"] and infos["robot"]["goal_reached"] and infos["robot"]["safe"]
    assert 10.0 < rewards["robot"] <= RewardV1Config().step_gain_bound(TaskConfig())


def test_seeded_resets_repeat_the_random_scenarios():
    def scenarios(seed):
        env = PayloadCarryRobotEnvV1(alpha=(0.1, 0.9))
        out = [env.reset(seed=seed)[0]]
        out += [env.reset()[0] for _ in range(70)]  # past one block of the scenario pool
        return np.array(out)

    a, b = scenarios(3), scenarios(3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, scenarios(4))
    assert len({row.tobytes() for row in a}) == len(a)


def test_bad_arguments():
    with pytest.raises(ValueError, match="reward must be a RewardV1Config"):
        payload_carry_v1.parallel_env(reward={"gamma": 0.9})
    with pytest.raises(ValueError, match=r"gamma must be in \(0, 1\]"):
        RewardV1Config(gamma=0.0)
    with pytest.raises(ValueError, match="failure_penalty"):
        RewardV1Config(failure_penalty=0.0)
    with pytest.raises(ValueError, match="control_weight"):
        RewardV1Config(control_weight=-1.0)
    with pytest.raises(ValueError, match=r"clearance_weight must be in \[0, inf\)"):
        RewardV1Config(clearance_weight=-0.5)
    with pytest.raises(ValueError, match=r"clearance_margin must be in \(0, inf\)"):
        RewardV1Config(clearance_margin=0.0)


def test_reward_numbers_in_the_docstring():
    doc, rc, cfg = " ".join(payload_carry_v1.__doc__.split()), RewardV1Config(), TaskConfig()
    assert _number(r"``gamma`` γ = ([\d.]+)", doc) == rc.gamma
    assert _number(r"``band_weight`` w_b = ([\d.]+)", doc) == rc.band_weight
    assert _number(r"``out_of_band_weight`` w_o = ([\d.]+)", doc) == rc.out_of_band_weight
    assert _number(r"``control_weight`` w_u = ([\d.]+)", doc) == rc.control_weight
    assert _number(r"``success_bonus`` B = ([\d.]+)", doc) == rc.success_bonus
    assert _number(r"``failure_penalty`` P0 = ([\d.]+)", doc) == rc.failure_penalty
    assert _number(r"``max_distance`` D_max = ([\d.]+) m", doc) == rc.max_distance
    assert _number(r"``progress_scale`` L = ([\d.]+) m", doc) == rc.progress_scale
    assert _number(r"step budget \((\d+)\)", doc) == cfg.max_steps
    assert _number(r"``\(1 − γ\)·D_max/L`` \(([\d.]+)\) per step", doc) == pytest.approx(
        (1 - rc.gamma) * rc.max_distance / rc.progress_scale
    )
    assert _number(r"\(([\d.]+) with the defaults\), Δ_max", doc) == pytest.approx(rc.step_cost_bound(cfg))
    assert _number(r"\(([\d.]+) m\) being the most D moves", doc) == pytest.approx(rc.max_progress_step(cfg))
    assert _number(r"gains at most ``[^`]+`` \(([\d.]+)\)", doc) == pytest.approx(rc.step_gain_bound(cfg))
    assert _number(r"on every step \(([\d.]+) with the defaults\)", doc) == pytest.approx(
        rc.reward_bound(cfg, cfg.max_steps)
    )
    assert _number(r"``goal_tolerance`` \(([\d.]+) m\)", doc) == cfg.goal_tolerance
    assert "so 28 entries" in doc


def test_render_with_random_scenarios():
    env = payload_carry_v1.parallel_env(render_mode="rgb_array")
    frames = []
    for seed in (0, 1):
        env.reset(seed=seed)
        frames.append(env.render())
    assert frames[0].shape[2] == 3 and frames[0].std() > 5 and not np.array_equal(frames[0], frames[1])
