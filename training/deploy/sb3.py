"""Stable-Baselines3 models as deployed policies: a saved ``model.zip`` behind the project's ``act(obs)``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from training.deploy.base import DeployedPolicy


class SB3Controller(DeployedPolicy):
    """``act(obs)`` of a saved SB3 robot policy (its deterministic action), for ``hrc evaluate``.

    A parameter-sharing policy of both agents (``hrc sb3 --algo marl``: the agent's one-hot appended to its
    observation, 16 + 4K + 2 entries) acts as the robot: the robot's one-hot is appended here.

    Args:
        path: ``model.zip`` of a ``ppo``, ``sac`` or ``marl`` run.
    """

    def __init__(self, path: str | Path) -> None:
        from stable_baselines3 import PPO, SAC

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"policy: no SB3 model at {path}")
        for algorithm in (PPO, SAC):
            try:
                self.model = algorithm.load(path, device="cpu")
                break
            except (KeyError, ValueError, TypeError, AttributeError):
                continue
        else:
            raise ValueError(f"policy {path}: not an SB3 PPO or SAC model")
        shape = self.model.observation_space.shape
        assert shape is not None  # a Box observation space
        shared = (int(shape[0]) - 16) % 4 == 2  # the two agents' one-hot follows the observation
        self.indicator = np.array([0.0, 1.0], dtype=np.float32) if shared else np.zeros(0, dtype=np.float32)
        meta = {"trained_by": type(self.model).__name__, "train_seeds": [], "shared_by_both_agents": shared}
        super().__init__(int(shape[0]) - len(self.indicator), meta)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action in the unit disc (the env projects a larger one the same way)."""
        x = np.concatenate([self.check_obs(obs), self.indicator])
        action, _ = self.model.predict(x, deterministic=True)
        return np.asarray(action, dtype=np.float64)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)``."""
        x = self.check_batch(obs)
        x = np.concatenate([x, np.broadcast_to(self.indicator, (len(x), len(self.indicator)))], axis=1)
        action, _ = self.model.predict(x, deterministic=True)
        return np.asarray(action, dtype=np.float64)
