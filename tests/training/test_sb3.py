"""SB3 interop: BC trains the mean action of a PPO actor; PPO.load restores it; learn() fine-tunes it."""

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

from hrc_env import ENV_ID
from training.sb3 import NormalizedObservation, SB3Policy, bc_ppo, mean_actions

from .test_bc import synthetic


def test_bc_into_ppo_then_load_and_fine_tune(tmp_path):
    demos = synthetic(n_episodes=10)
    env = gym.make(ENV_ID, human="virtual_target", max_cycles=16)
    x, y = torch.as_tensor(demos.observations), torch.as_tensor(demos.actions)
    untrained = bc_ppo(env, demos, epochs=0, seed=0, progress=False, n_steps=32, batch_size=32, n_epochs=1)
    model = bc_ppo(env, demos, epochs=30, lr=3e-3, seed=0, progress=False, n_steps=32, batch_size=32, n_epochs=1)
    with torch.no_grad():
        before = float(((mean_actions(untrained, x) - y) ** 2).sum(-1).mean())
        error = float(((mean_actions(model, x) - y) ** 2).sum(-1).mean())
    assert error < 0.1 * before and error < 0.05  # the actor's mean imitates the labels
    assert np.allclose(model.policy.log_std.detach().numpy(), -2.0)  # exploration noise starts small, untouched
    assert isinstance(model.policy.features_extractor, NormalizedObservation)
    model.save(tmp_path / "ppo")
    loaded = PPO.load(tmp_path / "ppo", env=env)
    with torch.no_grad():
        torch.testing.assert_close(mean_actions(loaded, x[:16]), mean_actions(model, x[:16]))
    obs, _ = env.reset(seed=0)
    action = SB3Policy(loaded).act(obs)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
    loaded.learn(total_timesteps=64)  # fine-tunes on the env without error
    assert loaded.num_timesteps >= 64
