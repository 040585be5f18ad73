"""Gymnasium robot environment: checkers, registration, shared core, human models, determinism."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hrc_env
from hrc_env import ENV_ID, TaskConfig, payload_carry_v0
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import GoalSeekingHuman, PolicyHuman, VirtualTargetHuman, make_human


@pytest.mark.parametrize("scenario", [2, 3, None])
def test_gymnasium_check_env_with_warnings_as_errors(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, scenario=scenario).unwrapped)
        check_env(gym.make(ENV_ID, scenario=scenario, render_mode="rgb_array").unwrapped)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(PayloadCarryRobotEnv(scenario=None), warn=True)


def test_make_without_importing_the_package_first():
    code = (
        "import sys, gymnasium as gym\n"
        f"env = gym.make('hrc_env:{ENV_ID}', scenario=2)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(obs.shape[0])\n"
    )
    assert "hrc_env" not in code.split("gym.make", maxsplit=1)[0]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "28"


def test_registration_is_idempotent_and_uses_a_string_entry_point():
    hrc_env.register_envs()
    spec = gym.spec(ENV_ID)
    assert isinstance(spec.entry_point, str) and spec.entry_point.startswith("hrc_env.")


def test_same_core_as_the_pettingzoo_env():
    """With the same human actions, the robot's side of both envs is identical step by step."""
    human = GoalSeekingHuman()
    gym_env = PayloadCarryRobotEnv(scenario=2, human=human)
    par_env = payload_carry_v0.parallel_env(scenario=2)
    obs, _ = gym_env.reset(seed=4)
    par_obs, _ = par_env.reset(seed=4)
    np.testing.assert_array_equal(obs, par_obs["robot"])
    rng = np.random.default_rng(0)
    for _ in range(40):
        u = rng.uniform(-0.2, 0.2, 2)
        human_u = human.act(par_obs["human"])
        obs, reward, term, trunc, info = gym_env.step(u)
        par_obs, rewards, terms, truncs, infos = par_env.step({"human": human_u, "robot": u})
        np.testing.assert_array_equal(obs, par_obs["robot"])
        np.testing.assert_array_equal(info["human_action"], human_u)
        assert reward == rewards["robot"] and term == terms["robot"] and trunc == truncs["robot"]
        assert info["distance_error"] == infos["robot"]["distance_error"]
        if term or trunc:
            break


def _rollout(env, seed, steps=60):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(np.array([0.1, -0.05], dtype=np.float32))
        out.append(obs)
        if term or trunc:
            break
    return np.array(out)


def test_same_seed_same_episode_including_human_noise():
    a = _rollout(PayloadCarryRobotEnv(scenario=None, human="virtual_target"), seed=11)
    b = _rollout(PayloadCarryRobotEnv(scenario=None, human="virtual_target"), seed=11)
    c = _rollout(PayloadCarryRobotEnv(scenario=None, human="virtual_target"), seed=12)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_virtual_target_human_reaches_its_target_without_noise():
    cfg = TaskConfig(terminate_on_drop=False, terminate_on_collision=False, episode_length=30.0)
    env = PayloadCarryRobotEnv(scenario=3, config=cfg, human=VirtualTargetHuman(noise_std=0.0))
    env.reset(seed=0)
    for _ in range(cfg.max_steps):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        if terminated or truncated:
            break
    final = env.core.positions[env.core.t, 0]
    np.testing.assert_allclose(final, [8.0, 2.0], atol=0.05)
    speeds = np.linalg.norm(env.core.velocities[: env.core.t + 1, 0], axis=1)
    assert speeds[:40].max() <= 0.6 * 1.5 + 1e-9 < speeds.max() <= 1.5 + 1e-9  # slow phase, then v_max


def test_virtual_target_noise_has_the_paper_std():
    human = VirtualTargetHuman()
    human.reset(np.random.default_rng(0), TaskConfig())
    assert human.sigma == pytest.approx(1.0)  # a_max / 5
    obs = np.zeros(28, dtype=np.float32)
    obs[-1] = 1.0
    actions = np.array([human.act(obs) for _ in range(4000)]) * 5.0
    assert actions.std(axis=0) == pytest.approx([1.0, 1.0], rel=0.06)


def test_policy_human_wraps_any_act_and_is_reset():
    class Constant:
        resets = 0

        def reset(self):
            self.resets += 1

        def act(self, obs):
            return np.array([0.5, 0.0])

    policy = Constant()
    env = PayloadCarryRobotEnv(scenario=1, human=policy)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    np.testing.assert_array_equal(info["human_action"], [0.5, 0.0])
    assert policy.resets == 1 and isinstance(env.human, PolicyHuman)


def test_bad_human_models():
    with pytest.raises(ValueError, match="human"):
        make_human("telepathic")
    with pytest.raises(ValueError, match="policy"):
        make_human(object())
    with pytest.raises(ValueError, match="noise_std"):
        VirtualTargetHuman(noise_std=-1.0)
    with pytest.raises(ValueError, match="tau"):
        GoalSeekingHuman(tau=0.0)
