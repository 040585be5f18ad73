"""RL plumbing on v1, as tiny smoke runs: SB3 PPO with Monitor, on the native vector env, with shared parameters."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from hrc_env import payload_carry_v1
from hrc_env.envs.v1 import METRICS, PayloadCarryRobotEnvV1
from hrc_env.humans import GoalSeekingHuman
from hrc_env.registration import ENV_ID_V1
from training.rl import SB3VecEnv, SharedPolicyVecEnv, unbatch_infos

SMALL = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "seed": 0}


class EndedInfos(BaseCallback):
    """Collects the infos of the steps on which an episode ended."""

    def __init__(self):
        super().__init__()
        self.ended = []

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        self.ended += [info for info, done in zip(self.locals["infos"], dones, strict=True) if done]
        return True


def test_ppo_with_monitor_keeps_the_v1_metrics():
    env = Monitor(gym.make(ENV_ID_V1))
    callback = EndedInfos()
    PPO("MlpPolicy", env, **SMALL).learn(1024, callback=callback)
    assert len(callback.ended) >= 10
    for info in callback.ended:
        assert {"r", "l", "t"} <= set(info["episode"]) and set(info["metrics"]) == set(METRICS)
        assert info["episode"]["l"] == info["metrics"]["steps"] and "terminal_observation" in info


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_adapter_equals_dummy_vec_env_of_single_envs(mode):
    """SB3's autoreset convention from either Gymnasium mode: same observations, dones and terminal observations."""
    kwargs = {"scenario": 2}
    venv = SB3VecEnv(
        gym.make_vec(ENV_ID_V1, num_envs=4, vectorization_mode="vector_entry_point", human="goal_seeking",
                     autoreset_mode=mode, **kwargs)
    )  # fmt: skip
    dummy = DummyVecEnv([lambda: PayloadCarryRobotEnvV1(human=GoalSeekingHuman(), **kwargs) for _ in range(4)])
    venv.seed(11)
    dummy.seed(11)
    np.testing.assert_allclose(venv.reset(), dummy.reset(), atol=1e-5)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(50):
        actions = rng.uniform(-0.7, 0.7, (4, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        want_obs, want_rewards, want_dones, want_infos = dummy.step(actions)
        np.testing.assert_allclose(obs, want_obs, atol=1e-5)
        np.testing.assert_allclose(rewards, want_rewards, rtol=1e-6, atol=1e-5)
        np.testing.assert_array_equal(dones, want_dones)
        for got, want in zip(infos, want_infos, strict=True):
            assert set(got) == set(want)
            assert got["dropped"] == want["dropped"] and got["t"] == want["t"]
            if "terminal_observation" in want:
                np.testing.assert_allclose(got["terminal_observation"], want["terminal_observation"], atol=1e-5)
                assert got["metrics"] == pytest.approx(want["metrics"])
        ended += int(dones.sum())
    assert ended >= 8


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_ppo_on_the_native_vector_env(mode):
    venv = SB3VecEnv(gym.make_vec(ENV_ID_V1, num_envs=8, vectorization_mode="vector_entry_point", autoreset_mode=mode))
    callback = EndedInfos()
    PPO("MlpPolicy", VecMonitor(venv), **SMALL).learn(2048, callback=callback)
    assert len(callback.ended) >= 20
    assert all("terminal_observation" in info and "metrics" in info for info in callback.ended)


def test_shared_policy_over_both_agents():
    venv = SharedPolicyVecEnv(payload_carry_v1.vector_parallel_env(num_envs=4, scenario=1))
    assert venv.num_envs == 8 and venv.observation_space.shape == (30,)
    obs = venv.reset()
    np.testing.assert_array_equal(obs[:4, -2:], [[1, 0]] * 4)  # humans first, then robots
    np.testing.assert_array_equal(obs[4:, -2:], [[0, 1]] * 4)
    pull = np.r_[np.tile([-1.0, 0.0], (4, 1)), np.tile([1.0, 0.0], (4, 1))]
    for _ in range(10):
        obs, rewards, dones, infos = venv.step(pull)
        if dones.any():
            break
    assert dones.all() and all(info["dropped"] for info in infos)  # the terminal flags survive the reset
    assert infos[0]["terminal_observation"].shape == (30,) and (np.abs(obs[:, 12]) < 1e-6).all()  # new episodes
    np.testing.assert_array_equal(rewards[:4], rewards[4:])  # the failure penalty is shared
    PPO("MlpPolicy", VecMonitor(venv), **SMALL).learn(512)


def test_unbatch_infos_keeps_masks_and_nesting():
    infos = {"a": np.array([1.0, 2.0]), "_a": np.array([True, False]), "m": {"x": np.array([0, 3]),
             "_x": np.array([False, True])}, "_m": np.array([False, True])}  # fmt: skip
    assert unbatch_infos(infos, 2) == [{"a": 1.0}, {"m": {"x": 3}}]
