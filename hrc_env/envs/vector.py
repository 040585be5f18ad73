"""Native vector environment of ``hrc_env/PayloadCarry-v1``: B robots learn, B human models drive the humans.

``gym.make_vec("hrc_env/PayloadCarry-v1", num_envs=B, vectorization_mode="vector_entry_point", **kwargs)``
builds it. Every sub-environment is the single ``hrc_env/PayloadCarry-v1`` env (same action, observation,
reward, episode ends and infos, :mod:`hrc_env.payload_carry_v1`), simulated as numpy arrays over the batch
(:class:`~hrc_env.envs.batch_core.BatchCore`): ``step`` has no Python loop over sub-environments.

## Action Space
``Box(-1, 1, (B, 2), float32)``: each robot's normalized acceleration, projected onto the unit disc. An array
of another shape, or with NaN or infinite entries, raises ``ValueError``.

## Observation Space
``Box(float32, (B, 16 + 4K))``: each robot's observation (:mod:`hrc_env.observation`).

## Rewards
``(B,)`` float64: each robot's v1 reward.

## Episode End
As the single env; a sub-environment that ends is reset automatically (``autoreset_mode``, below).

## Infos
Batched as Gymnasium does (:mod:`hrc_env.envs.autoreset`): ``distance_error``, ``min_clearance``,
``goal_reached``, ``collision``, ``dropped``, ``safe``, ``t``, ``stage_cost`` (the robot's) and
``human_action`` ``(B, 2)`` (absent where a sub-environment was just reset), each with its ``_key`` mask;
``metrics`` (and ``_metrics``) where an episode ended
(``NEXT_STEP``), or inside ``final_info`` (``SAME_STEP``).

## Arguments
* ``num_envs``: B.
* ``scenario``: a :class:`~hrc_env.scenarios.Scenario`, a paper scenario number, a
  :class:`~hrc_env.scenarios.ScenarioSampler`, or ``None`` (random, :func:`~hrc_env.sampling.sample_scenarios`).
* ``human``: a :class:`~hrc_env.humans.BatchHuman` (the goal-seeking and virtual-target models are), a name,
  an object with ``act_batch(obs)``, or ``None`` (the paper's noisy virtual target).
* ``config``, ``alpha``, ``beta``, ``max_cycles``, ``reward``: as the single env.
* ``autoreset_mode``: ``AutoresetMode.NEXT_STEP`` (default) or ``AutoresetMode.SAME_STEP``
  (``metadata["autoreset_modes"]`` lists both; ``metadata["autoreset_mode"]`` is this instance's).
  ``reset(options={"reset_mask": mask})`` resets only the masked sub-environments (Gymnasium's partial reset,
  which SB3's adapter uses under ``NEXT_STEP``).

## Seeding
``reset(seed=s)`` seeds one generator, :attr:`np_random`, from which every later draw of the batch comes
(scenarios, weights, human noise). The weight ranges of sub-environment ``i``'s first episode are drawn from
``default_rng(s + i)``, exactly as the single env reset with seed ``s + i`` draws them; so with a fixed
scenario and a deterministic human, sub-environment ``i`` reproduces that single env step for step. Random
scenarios and noisy humans follow the single env's distributions, from other streams.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hrc_env.config import HUMAN, ROBOT, RewardV1Config, TaskConfig
from hrc_env.envs.autoreset import BATCHED_METADATA, BatchedEnvMixin, check_actions
from hrc_env.envs.episode import WeightOrRange
from hrc_env.envs.parallel import action_space
from hrc_env.humans import BatchHuman, make_batch_human
from hrc_env.observation import observation_space


class PayloadCarryVectorEnv(BatchedEnvMixin, VectorEnv):
    """B robot sub-environments of ``hrc_env/PayloadCarry-v1`` as one numpy-batched vector env (module docs)."""

    metadata: dict[str, Any] = dict(BATCHED_METADATA)  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Any = None,
        config: TaskConfig | None = None,
        human: BatchHuman | str | Any | None = None,
        alpha: WeightOrRange = 0.05,
        beta: WeightOrRange | None = None,
        max_cycles: int | None = None,
        reward: RewardV1Config | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (the vector env does not render), got {render_mode!r}")
        self.setup_batch(num_envs, scenario, config, alpha, beta, max_cycles, reward, autoreset_mode)
        self.human = make_batch_human(human)
        self.human.bind(self.num_envs, self.config)
        self.single_observation_space = observation_space(self.config, ROBOT)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space: spaces.Box = batch_space(self.single_action_space, self.num_envs)  # type: ignore[assignment]
        self._actions = np.zeros((2, 2, self.num_envs))  # agent, axis, sub-env: the core's layout

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every sub-environment; ``options`` may hold ``scenario``, ``alpha``, ``beta``."""
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
        obs, mask = self.episodes.reset(self.np_random, seed, options)
        self.human.reset_batch(mask)
        info = self.episodes.info(ROBOT, None if mask is self.episodes.all else mask)
        return np.ascontiguousarray(obs[ROBOT].T), info

    def close_extras(self, **kwargs: Any) -> None:
        """Close the human model (e.g. the game human's worker processes)."""
        self.human.close()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply each robot's normalized acceleration; the human models act on their observations."""
        if not self.episodes.started:
            raise RuntimeError("step() called before reset(): call reset() first")
        robot = check_actions("actions", actions, self.num_envs)
        human = self.human.act_batch(self.episodes.core.obs[HUMAN].T, self.np_random)
        human = check_actions("human actions", human, self.num_envs)
        self._actions[HUMAN], self._actions[ROBOT] = human.T, robot.T
        obs, rewards, terminated, truncated, infos, restarted = self.episodes.step(
            self.np_random, self._actions, (ROBOT,)
        )
        if restarted.any():
            self.human.reset_batch(restarted)
        info = infos[ROBOT]
        # As in Gymnasium's SyncVectorEnv: a sub-env that was reset reports its reset info, without a human action.
        acted = ~restarted
        info["human_action"], info["_human_action"] = human * acted[:, None], acted
        if "final_info" in info:
            done = info["_final_info"]
            info["final_info"]["human_action"], info["final_info"]["_human_action"] = human * done[:, None], done
        return np.ascontiguousarray(obs[ROBOT].T), rewards[ROBOT], terminated, truncated, info
