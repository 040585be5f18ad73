"""The PettingZoo parallel environment of the payload task, shared by every ``payload_carry_vN`` module.

The versioned modules (:mod:`hrc_env.payload_carry_v0`) only choose a version and re-export ``env``,
``parallel_env`` and ``raw_env``; the description of each version (spaces, rewards, episode end) is in its
module's docstring.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from hrc_env.config import AGENTS, TaskConfig
from hrc_env.envs.core import CoreEnvMixin
from hrc_env.envs.episode import ScenarioSource, WeightOrRange
from hrc_env.observation import observation_space, state_space

_ZERO = (0.0, 0.0)


def action_space() -> spaces.Box:
    """A new normalized-acceleration space (one object per agent and env, so seeding one seeds only it)."""
    return spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)


class PayloadCarryParallelEnv(CoreEnvMixin, ParallelEnv):
    """The parallel payload-carrying environment; see the module docstring for the full description."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "payload_carry_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: ScenarioSource = None,
        config: TaskConfig | None = None,
        alpha: WeightOrRange = 0.05,
        beta: WeightOrRange | None = None,
        render_mode: str | None = None,
        max_cycles: int | None = None,
    ) -> None:
        self._setup(scenario, config, alpha, beta, render_mode, max_cycles, self.metadata["render_modes"])
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.observation_spaces = {name: observation_space(self.config, i) for i, name in enumerate(AGENTS)}
        self.action_spaces = {name: action_space() for name in AGENTS}
        self.state_space = state_space(self.config)
        self.np_random = np.random.default_rng()

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of ``agent``."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """The action space of ``agent``."""
        return self.action_spaces[agent]

    @property
    def max_cycles(self) -> int:
        """The truncation step budget."""
        return self.core.horizon

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.core = self.new_core(value)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode; ``options`` may hold ``scenario``, ``alpha`` and ``beta``."""
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
            for i, agent in enumerate(AGENTS):
                self.action_spaces[agent].seed(seed + i)
        scenario, alpha, beta = self.episode.draw(self.np_random, options)
        self.core.reset(scenario, alpha, beta)
        self.agents = list(AGENTS)
        obs = self.core.observations()
        info = self.core.info()
        return {"human": obs[0], "robot": obs[1]}, {"human": info, "robot": dict(info)}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply both agents' normalized accelerations (a missing agent applies zero).

        Raises:
            RuntimeError: the episode has ended (or not started): call ``reset()``.
            TypeError, ValueError: ``actions`` is not a dict of agent names, or an action is malformed.
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        if unknown := sorted(set(actions) - set(AGENTS), key=str):
            raise ValueError(f"actions: unknown agents {unknown}; the agents are {list(AGENTS)}")
        core = self.core
        core.step(actions.get("human", _ZERO), actions.get("robot", _ZERO))
        obs = core.observations()
        info = core.info()
        done, cut = core.terminated, core.truncated
        if done or cut:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        r = core.rewards
        return (
            {"human": obs[0], "robot": obs[1]},
            {"human": float(r[0]), "robot": float(r[1])},
            {"human": done, "robot": done},
            {"human": cut, "robot": cut},
            {"human": info, "robot": dict(info)},
        )
