"""Batched two-agent API of ``payload_carry_v1`` for multi-agent RL: B parallel envs, PettingZoo's dicts of batches.

``payload_carry_v1.vector_parallel_env(num_envs=B, **kwargs)`` builds it. Each sub-environment is the
``payload_carry_v1`` parallel env (same spaces per agent, rewards, episode ends and infos); the batch is
simulated as numpy arrays (:class:`~hrc_env.envs.batch_core.BatchCore`), with no Python loop over
sub-environments.

PettingZoo's conventions, batched: ``possible_agents`` and ``agents`` are ``["human", "robot"]`` (the batch
never runs out of agents: sub-environments reset automatically, as in Gymnasium's vector envs);
``observation_space(agent)`` / ``action_space(agent)`` are the batched spaces ``(B, obs_dim)`` and ``(B, 2)``,
``single_observation_space(agent)`` / ``single_action_space(agent)`` those of one sub-environment (the two
agents' observation bounds differ, their shapes do not). ``reset`` and ``step`` take and return dicts keyed
by agent: observations ``{agent: (B, obs_dim)}``, actions ``{agent: (B, 2)}`` (a missing agent applies zero,
as in the single env), rewards, terminations and truncations ``{agent: (B,)}``, and infos ``{agent:
batched infos}`` as in :mod:`hrc_env.envs.autoreset` (``stage_cost`` is each agent's own). Autoreset:
``NEXT_STEP`` (default) or ``SAME_STEP``, exactly as the robot vector env (:mod:`hrc_env.envs.vector`), and so
is seeding.

It replaces SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` for parameter sharing: the
agents' rows are already batched, both agents' observations have the same shape (no padding), and autoreset
and per-sub-env infos follow Gymnasium's vector conventions (``training.rl.vec_env`` adapts it to SB3).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from hrc_env.config import AGENTS, RewardV1Config, TaskConfig
from hrc_env.envs.autoreset import BATCHED_METADATA, BatchedEnvMixin, check_actions
from hrc_env.envs.episode import WeightOrRange
from hrc_env.envs.parallel import action_space
from hrc_env.observation import observation_space


class PayloadCarryVectorParallelEnv(BatchedEnvMixin):
    """B two-agent sub-environments of ``payload_carry_v1`` with batched per-agent dicts (module docs)."""

    metadata: dict[str, Any] = {**BATCHED_METADATA, "name": "payload_carry_v1_vector"}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Any = None,
        config: TaskConfig | None = None,
        alpha: WeightOrRange = 0.05,
        beta: WeightOrRange | None = None,
        max_cycles: int | None = None,
        reward: RewardV1Config | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ) -> None:
        self.setup_batch(num_envs, scenario, config, alpha, beta, max_cycles, reward, autoreset_mode)
        self.possible_agents = list(AGENTS)
        self.agents = list(AGENTS)
        self.single_observation_spaces = {name: observation_space(self.config, i) for i, name in enumerate(AGENTS)}
        self.single_action_spaces = {name: action_space() for name in AGENTS}
        self.observation_spaces = {a: batch_space(s, self.num_envs) for a, s in self.single_observation_spaces.items()}
        self.action_spaces = {a: batch_space(s, self.num_envs) for a, s in self.single_action_spaces.items()}
        self.np_random, _ = seeding.np_random()
        self._actions = np.zeros((2, 2, self.num_envs))

    def observation_space(self, agent: str) -> spaces.Space:
        """The batched observation space of ``agent``, ``(B, obs_dim)``."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The batched action space of ``agent``, ``(B, 2)``."""
        return self.action_spaces[agent]

    def single_observation_space(self, agent: str) -> spaces.Box:
        """The observation space of ``agent`` in one sub-environment."""
        return self.single_observation_spaces[agent]

    def single_action_space(self, agent: str) -> spaces.Box:
        """The action space of ``agent`` in one sub-environment."""
        return self.single_action_spaces[agent]

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {agent: np.ascontiguousarray(obs[i].T) for i, agent in enumerate(AGENTS)}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode in every sub-environment.

        ``options`` may hold ``scenario``, ``alpha``, ``beta`` and ``reset_mask`` (reset only those sub-envs).
        """
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
            for i, space in enumerate(self.action_spaces.values()):
                space.seed(seed + i)
        obs, mask = self.episodes.reset(self.np_random, seed, options)
        partial = None if mask is self.episodes.all else mask
        return self._split(obs), {agent: self.episodes.info(i, partial) for i, agent in enumerate(AGENTS)}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply each agent's ``(B, 2)`` normalized accelerations (a missing agent applies zero)."""
        if not self.episodes.started:
            raise RuntimeError("step() called before reset(): call reset() first")
        unknown = set(actions) - set(AGENTS)
        if unknown:
            raise ValueError(f"actions must be keyed by agents {list(AGENTS)}, got unknown {sorted(unknown)}")
        for i, agent in enumerate(AGENTS):
            if agent in actions:
                self._actions[i] = check_actions(f"actions[{agent}]", actions[agent], self.num_envs).T
            else:
                self._actions[i] = 0.0
        obs, rewards, terminated, truncated, infos, _ = self.episodes.step(self.np_random, self._actions, (0, 1))
        return (
            self._split(obs),
            {agent: rewards[i].copy() for i, agent in enumerate(AGENTS)},
            {agent: terminated.copy() for agent in AGENTS},
            {agent: truncated.copy() for agent in AGENTS},
            {agent: infos[i] for i, agent in enumerate(AGENTS)},
        )

    def close(self) -> None:
        """Nothing to release."""
