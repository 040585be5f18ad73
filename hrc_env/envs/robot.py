"""Gymnasium environment ``hrc_env/PayloadCarry-v0``: the robot is the agent, a human model drives the human.

It is the robot's side of :mod:`hrc_env.payload_carry_v0` over the same :class:`~hrc_env.envs.core.PayloadCore`:
same action (normalized acceleration in ``Box(-1, 1, (2,))``, projected onto the unit disc), same
observation (the robot's row of the table in :mod:`hrc_env.observation`), same reward (the robot's) and the
same episode ends. See that module for the full description.

## Arguments
* ``human``: a :class:`~hrc_env.humans.HumanModel`, a name (``"virtual_target"``, ``"goal_seeking"``), any
  object with ``act(obs)`` (wrapped in :class:`~hrc_env.humans.PolicyHuman`, it sees the human's
  observation), or ``None`` for :class:`~hrc_env.humans.VirtualTargetHuman` with the paper's noise.
* ``scenario``, ``config``, ``alpha``, ``beta``, ``render_mode``, ``max_cycles``: as in the PettingZoo env.

``info`` also holds ``human_action``, the normalized action the human model took on that step.

## Version History
* v0: initial release.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from hrc_env.config import TaskConfig
from hrc_env.envs.core import CoreEnvMixin
from hrc_env.envs.episode import ScenarioSource, WeightOrRange
from hrc_env.envs.parallel import action_space
from hrc_env.humans import HumanModel, make_human
from hrc_env.observation import observation_space, state_space
from hrc_env.protocol import Policy


class PayloadCarryRobotEnv(CoreEnvMixin, gym.Env):
    """Single-agent payload carrying: the robot learns, the human is a model (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 10}  # noqa: RUF012

    def __init__(
        self,
        scenario: ScenarioSource = None,
        config: TaskConfig | None = None,
        human: HumanModel | str | Policy | None = None,
        alpha: WeightOrRange = 0.05,
        beta: WeightOrRange | None = None,
        render_mode: str | None = None,
        max_cycles: int | None = None,
    ) -> None:
        self._setup(scenario, config, alpha, beta, render_mode, max_cycles, self.metadata["render_modes"])
        self.human = make_human(human)
        self.observation_space = observation_space(self.config, 1)
        self.action_space = action_space()
        self.state_space = state_space(self.config)
        self._human_obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._running = False  # True from reset until the episode ends

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; ``options`` may hold ``scenario``, ``alpha`` and ``beta``."""
        super().reset(seed=seed)
        scenario, alpha, beta = self.episode.draw(self.np_random, options)
        self.core.reset(scenario, alpha, beta)
        self.human.reset(self.np_random.spawn(1)[0], self.config)
        self._running = True
        obs = self.core.observations()
        self._human_obs = obs[0]
        return obs[1], self.core.info()

    @property
    def human_observation(self) -> np.ndarray:
        """The human's observation at the current step (what the human model acts on next)."""
        return self._human_obs.copy()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply the robot's normalized acceleration; the human model acts on its own observation.

        Raises:
            RuntimeError: the episode has ended (or not started): call ``reset()``.
            TypeError, ValueError: the action is not two finite numbers.
        """
        if not self._running:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        human_action = self.human.act(self._human_obs)
        core = self.core
        core.step(human_action, action)
        obs = core.observations()
        self._human_obs = obs[0]
        self._running = not (core.terminated or core.truncated)
        info = core.info()
        info["human_action"] = human_action
        if self.render_mode == "human":
            self.render()
        return obs[1], float(core.rewards[1]), core.terminated, core.truncated, info
