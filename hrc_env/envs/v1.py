"""What version 1 changes in the single environments: the reward, the outcome names and the scenario sampler.

The physics, observations and episode ends are v0's (:class:`~hrc_env.envs.core.PayloadCore`). v1 adds:

* the learning reward of :mod:`hrc_env.envs.rewards` (``v1_shared_reward`` plus each agent's control cost),
  with the game's stage cost kept in ``info["stage_cost"]``;
* one set of outcome names, :data:`OUTCOMES`, in step infos and episode metrics, and the metrics under
  ``info["metrics"]``, a key no standard wrapper writes (SB3's ``Monitor`` and Gymnasium's
  ``RecordEpisodeStatistics`` own ``info["episode"]``);
* random scenarios from :func:`~hrc_env.sampling.sample_scenarios`, the vector environments' sampler.

The module docstring of :mod:`hrc_env.payload_carry_v1` describes the resulting environments.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from hrc_env.config import AGENTS, ROBOT, RewardV1Config, TaskConfig
from hrc_env.envs import rewards
from hrc_env.envs.core import PayloadCore
from hrc_env.envs.episode import EpisodeSampler, ScenarioSource, WeightOrRange
from hrc_env.envs.parallel import PayloadCarryParallelEnv
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import HumanModel
from hrc_env.metrics import episode_metrics
from hrc_env.protocol import Policy
from hrc_env.sampling import ScenarioPool
from hrc_env.scenarios import Scenario, ScenarioSampler

OUTCOMES = ("goal_reached", "collision", "dropped", "safe")
"""v1's outcome flags: both players at their targets; the payload penetrating an obstacle; the payload
dropped; and ``safe``, neither a collision nor a drop so far (in the metrics: during the whole episode)."""

_RENAMED = {"reached_goal": "goal_reached", "collided": "collision", "dropped": "dropped"}
_KEPT = (
    "mean_distance_error",
    "max_distance_error",
    "human_effort",
    "robot_effort",
    "min_clearance",
    "human_path_length",
    "robot_path_length",
    "final_time",
    "steps",
)

METRICS = (*OUTCOMES, *_KEPT)
"""Keys of ``info["metrics"]`` in v1 (meanings as in :func:`hrc_env.metrics.episode_metrics`)."""


def v1_metrics(metrics: dict[str, float]) -> dict[str, float]:
    """:func:`~hrc_env.metrics.episode_metrics` (computed with a drop distance) under v1's names."""
    out = {new: metrics[old] for old, new in _RENAMED.items()}
    out["safe"] = float(metrics["collision_free"] == 1.0 and metrics["dropped"] == 0.0)
    out.update((key, metrics[key]) for key in _KEPT)
    return {key: out[key] for key in METRICS}


def check_reward(reward: RewardV1Config | None) -> RewardV1Config:
    """The v1 reward weights (defaults for ``None``)."""
    if reward is None:
        return RewardV1Config()
    if not isinstance(reward, RewardV1Config):
        raise ValueError(f"reward must be a RewardV1Config or None, got {type(reward).__name__}")
    return reward


class PayloadCoreV1(PayloadCore):
    """:class:`PayloadCore` with the v1 reward and infos.

    Args:
        config: The task configuration.
        max_cycles: Truncate after this many steps (``None``: ``config.max_steps``).
        reward: The v1 reward weights.
    """

    def __init__(self, config: TaskConfig, max_cycles: int | None = None, reward: RewardV1Config | None = None) -> None:
        super().__init__(config, max_cycles)
        self.reward = check_reward(reward)
        self.phi = 0.0
        self.stage_cost = (0.0, 0.0)

    def load(self, *args: Any, **kwargs: Any) -> None:
        """Start an episode (see :meth:`PayloadCore.load`) and its potential."""
        super().load(*args, **kwargs)
        self.phi = self._potential()
        self.stage_cost = (0.0, 0.0)

    def _potential(self) -> float:
        s, t = self._state, self._targets
        return rewards.potential((s[0], s[1]), (s[4], s[5]), (t[0], t[1]), (t[2], t[3]), self.reward)

    def _reward(self, a: list[float]) -> None:
        self.stage_cost = self.stage_costs(a)
        phi = self._potential()
        failed = self.collision or self.dropped
        steps_left = self.horizon - self.t + 1  # T − k for the step k = t − 1 just taken
        shared = rewards.v1_shared_reward(
            self.phi, phi, self.distance_error, self.success, failed, steps_left, self.reward, self.config,
            self.min_clearance,
        )  # fmt: skip
        a_max = self.config.a_max
        u_squared = (
            (a[0] * a[0] + a[1] * a[1]) / (a_max[0] * a_max[0]),
            (a[2] * a[2] + a[3] * a[3]) / (a_max[1] * a_max[1]),
        )
        self.rewards[0], self.rewards[1] = rewards.v1_rewards(shared, u_squared, failed, self.reward)
        self.phi = phi

    @property
    def safe(self) -> bool:
        """Neither a collision nor a drop so far in this episode."""
        return not (self.collided_ever or self.dropped_ever)

    def info(self) -> dict[str, object]:
        """Per-step diagnostics under v1's names; at episode end also ``metrics``."""
        info: dict[str, object] = {
            "distance_error": self.distance_error,
            "min_clearance": self.min_clearance,
            "goal_reached": self.success,
            "collision": self.collision,
            "dropped": self.dropped,
            "safe": self.safe,
            "t": self.t,
        }
        if self.t > 0 and (self.terminated or self.truncated):
            cfg = self.config
            info["metrics"] = v1_metrics(episode_metrics(self.trajectory(), cfg.goal_tolerance, cfg.drop_distance))
        return info


class EpisodeSamplerV1(EpisodeSampler):
    """:class:`EpisodeSampler` whose random scenarios come from the batched sampler (a :class:`ScenarioPool`)."""

    def _source(self, scenario: ScenarioSource) -> Scenario | Any:
        if scenario is None:
            scenario = ScenarioSampler(config=self.config)
        if isinstance(scenario, ScenarioSampler):
            return ScenarioPool(scenario)
        return super()._source(scenario)


class V1EnvMixin:
    """The v1 parts of both single environments: the core, the episode sampler and per-agent infos."""

    config: TaskConfig
    core: PayloadCore
    episode: EpisodeSampler
    reward_config: RewardV1Config

    def new_core(self, max_cycles: int | None) -> PayloadCore:
        """A v1 core with this env's reward weights."""
        return PayloadCoreV1(self.config, max_cycles, self.reward_config)

    def agent_info(self, info: dict[str, object], agent: int) -> dict[str, object]:
        """``info`` of one agent: a copy of the core's with the agent's own stage cost."""
        core = self.core
        assert isinstance(core, PayloadCoreV1)
        return {**info, "stage_cost": float(core.stage_cost[agent])}


class PayloadCarryParallelEnvV1(V1EnvMixin, PayloadCarryParallelEnv):
    """The parallel environment of ``payload_carry_v1`` (see :mod:`hrc_env.payload_carry_v1`)."""

    metadata: ClassVar[dict[str, Any]] = {**PayloadCarryParallelEnv.metadata, "name": "payload_carry_v1"}

    def __init__(
        self,
        scenario: ScenarioSource = None,
        config: TaskConfig | None = None,
        alpha: WeightOrRange = 0.05,
        beta: WeightOrRange | None = None,
        render_mode: str | None = None,
        max_cycles: int | None = None,
        reward: RewardV1Config | None = None,
    ) -> None:
        self.reward_config = check_reward(reward)
        super().__init__(scenario, config, alpha, beta, render_mode, max_cycles)
        self.episode = EpisodeSamplerV1(self.config, scenario, alpha, beta)

    def _split(self, infos: dict[str, dict]) -> dict[str, dict]:
        return {agent: self.agent_info(infos[agent], i) for i, agent in enumerate(AGENTS)}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode; ``options`` may hold ``scenario``, ``alpha`` and ``beta``."""
        obs, infos = super().reset(seed, options)
        return obs, self._split(infos)

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply both agents' normalized accelerations (a missing agent applies zero)."""
        obs, rew, term, trunc, infos = super().step(actions)
        return obs, rew, term, trunc, self._split(infos)


class PayloadCarryRobotEnvV1(V1EnvMixin, PayloadCarryRobotEnv):
    """Gymnasium ``hrc_env/PayloadCarry-v1``: the robot's side of ``payload_carry_v1`` with a human model.

    Same action, observation and episode ends as ``hrc_env/PayloadCarry-v0``; the reward is the robot's v1
    reward (the shared terms and the robot's control cost, :mod:`hrc_env.payload_carry_v1`), ``info`` holds
    the v1 step infos with the robot's ``stage_cost``, ``human_action``, and ``metrics`` at the end of an
    episode. Arguments as v0's plus ``reward`` (a :class:`~hrc_env.config.RewardV1Config`).
    """

    def __init__(
        self,
        scenario: ScenarioSource = None,
        config: TaskConfig | None = None,
        human: HumanModel | str | Policy | None = None,
        alpha: WeightOrRange = 0.05,
        beta: WeightOrRange | None = None,
        render_mode: str | None = None,
        max_cycles: int | None = None,
        reward: RewardV1Config | None = None,
    ) -> None:
        self.reward_config = check_reward(reward)
        super().__init__(scenario, config, human, alpha, beta, render_mode, max_cycles)
        self.episode = EpisodeSamplerV1(self.config, scenario, alpha, beta)
        self._human_rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; ``options`` may hold ``scenario``, ``alpha`` and ``beta``.

        The human model's generator is spawned from :attr:`np_random` at the first and at every seeded reset
        (spawning costs more than the rest of a reset), and carries on across the episodes in between.
        """
        gym.Env.reset(self, seed=seed)
        scenario, alpha, beta = self.episode.draw(self.np_random, options)
        self.core.reset(scenario, alpha, beta)
        if seed is not None or self._human_rng is None:
            self._human_rng = self.np_random.spawn(1)[0]
        self.human.reset(self._human_rng, self.config)
        self._running = True
        obs = self.core.observations()
        self._human_obs = obs[0]
        return obs[1], self.agent_info(self.core.info(), ROBOT)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply the robot's normalized acceleration; the human model acts on its own observation."""
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, self.agent_info(info, ROBOT)
