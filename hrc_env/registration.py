"""The one place where the Gymnasium environments are registered (with string entry points)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "hrc_env/PayloadCarry-v0"
"""Gymnasium id of the v0 robot environment; ``gym.make("hrc_env:" + ENV_ID)`` works without importing first."""

ENTRY_POINT = "hrc_env.envs.robot:PayloadCarryRobotEnv"

ENV_ID_V1 = "hrc_env/PayloadCarry-v1"
"""Gymnasium id of the v1 robot environment (the learning reward); ``gym.make_vec`` with
``vectorization_mode="vector_entry_point"`` builds its native vector env."""

ENTRY_POINT_V1 = "hrc_env.envs.v1:PayloadCarryRobotEnvV1"

OBSERVATION_LAYOUTS = {ENV_ID: "observation-v0", ENV_ID_V1: "observation-v0"}
"""The observation layout of each env id (:mod:`hrc_env.observation`): v1 keeps v0's, so a policy trained in
one acts in the other (its rewards differ, not what it sees)."""
VECTOR_ENTRY_POINT_V1 = "hrc_env.envs.vector:PayloadCarryVectorEnv"


def register_envs() -> None:
    """Register :data:`ENV_ID` and :data:`ENV_ID_V1` once (idempotent); also the ``gymnasium.envs`` plugin hook."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT, disable_env_checker=False)
    if ENV_ID_V1 not in gym.registry:
        gym.register(
            id=ENV_ID_V1,
            entry_point=ENTRY_POINT_V1,
            vector_entry_point=VECTOR_ENTRY_POINT_V1,
            disable_env_checker=False,
        )
        # v1 does not supersede v0: v0 keeps the game's reward for evaluation and imitation, v1 is the learning
        # reward. Gymnasium treats the highest registered version as the replacement of the others and warns
        # (DeprecationWarning) on every make of v0; hiding v1's version number from that lookup keeps v0
        # silent while both ids resolve exactly as registered.
        gym.registry[ENV_ID_V1].version = None
