"""Stable-Baselines3 models as deployed policies: a saved ``model.zip`` behind the project's ``act(obs)``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from training.deploy.base import DeployedPolicy


class SB3Controller(DeployedPolicy):
    """``act(obs)`` of a saved SB3 robot policy (its deterministic action), for ``hrc evaluate``.

    Args:
        path: ``model.zip`` of a ``ppo`` or ``sac`` run.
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
        super().__init__(int(shape[0]), {"trained_by": type(self.model).__name__, "train_seeds": []})

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action in the unit disc (the env projects a larger one the same way)."""
        action, _ = self.model.predict(self.check_obs(obs), deterministic=True)
        return np.asarray(action, dtype=np.float64)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)``."""
        action, _ = self.model.predict(self.check_batch(obs), deterministic=True)
        return np.asarray(action, dtype=np.float64)
