"""The one place where the Gymnasium environment is registered (with a string entry point)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "hrc_env/PayloadCarry-v0"
"""Gymnasium id of the robot environment; ``gym.make("hrc_env:" + ENV_ID)`` works without importing first."""

ENTRY_POINT = "hrc_env.envs.robot:PayloadCarryRobotEnv"


def register_envs() -> None:
    """Register :data:`ENV_ID` once (idempotent); also the ``gymnasium.envs`` plugin hook."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT, disable_env_checker=False)
