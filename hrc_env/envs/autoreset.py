"""Episodes of the vector environments: batched episode sampling, Gymnasium's autoreset modes, batched infos.

Both vector environments (the robot's :mod:`hrc_env.envs.vector` and the two agents'
:mod:`hrc_env.envs.vector_parallel`) hold a :class:`BatchEpisodes`; they differ only in where the human's
action comes from and in the shape of their outputs.

Autoreset follows Gymnasium 1.x (``gymnasium.vector.AutoresetMode``):

* ``NEXT_STEP`` (the default): a sub-environment that ends on a step returns its last observation and its
  ``metrics`` on that step; on the next step its action is ignored and it returns the first observation of a
  new episode, reward 0, not terminated, not truncated, and the reset infos.
* ``SAME_STEP``: it resets on the step it ends; that step returns the new episode's first observation and
  infos, and the ended episode's last observation and infos (with its ``metrics``) in ``infos["final_obs"]``
  (an object array, ``None`` where no episode ended) and ``infos["final_info"]``.

Infos are batched as Gymnasium's vector environments batch them: every key maps to a ``(B, ...)`` array with
a boolean ``"_key"`` mask of the sub-environments that carry it; nested dicts (``metrics``, ``final_info``)
are batched the same way inside.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from hrc_env.config import RewardV1Config, TaskConfig
from hrc_env.envs.batch_core import BatchCore
from hrc_env.envs.episode import WeightOrRange, check_weight_spec
from hrc_env.envs.v1 import check_reward
from hrc_env.sampling import ScenarioBatch, ScenarioPool, sample_scenarios
from hrc_env.scenarios import Scenario, ScenarioSampler, paper_scenario

AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)

VECTOR_RESET_OPTIONS = ("scenario", "alpha", "beta", "reset_mask")
"""The keys a vector env's ``reset(options=...)`` accepts."""
"""The autoreset modes the vector environments support."""

POOL_BLOCK = 4096
"""Scenarios sampled per call when the vector environments restart episodes (about 2 µs each at this size)."""


def check_count(name: str, value: Any, low: int = 1) -> int:
    """An integer argument in ``[low, inf)``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer in [{low}, inf), got {value!r}")
    return int(value)


def check_autoreset_mode(mode: Any) -> AutoresetMode:
    """An :class:`AutoresetMode` (or its string value) among :data:`AUTORESET_MODES`."""
    try:
        mode = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    except ValueError:
        mode = None
    if mode not in AUTORESET_MODES:
        allowed = [m.value for m in AUTORESET_MODES]
        raise ValueError(f"autoreset_mode must be one of {allowed} (AutoresetMode), got {mode!r}")
    return mode


class BatchEpisodeSampler:
    """Each new episode's scenario and weights, for many sub-environments at once.

    Args:
        config: The task configuration.
        scenario: A :class:`Scenario`, a paper scenario number, a :class:`ScenarioSampler`, or ``None``
            (``ScenarioSampler(config=config)``); random scenarios come from :func:`sample_scenarios`.
        alpha: Band weight α in (0, 1), or a ``(low, high)`` range drawn per episode.
        beta: Obstacle weight β likewise; ``None`` means β = α.
    """

    def __init__(self, config: TaskConfig, scenario: Any, alpha: WeightOrRange, beta: WeightOrRange | None) -> None:
        self.config = config
        self.alpha = check_weight_spec("alpha", alpha)
        self.beta = check_weight_spec("beta", beta, optional=True)
        self.set_source(scenario)

    def _source(self, scenario: Any) -> Scenario | ScenarioSampler:
        if scenario is None:
            return ScenarioSampler(config=self.config)
        if isinstance(scenario, (int, np.integer)) and not isinstance(scenario, bool):
            scenario = paper_scenario(int(scenario), payload_length=self.config.payload_length)
        if isinstance(scenario, Scenario):
            scenario.validate(self.config)
            return scenario
        if isinstance(scenario, ScenarioSampler):
            return scenario
        raise ValueError(
            f"scenario must be a Scenario, 1, 2, 3, a ScenarioSampler or None (a vector env samples in batches), "
            f"got {scenario!r}"
        )

    def set_source(self, scenario: Any) -> None:
        """Replace the constructor's scenario source (its pool too)."""
        self.scenario = self._source(scenario)
        sampler = self.scenario if isinstance(self.scenario, ScenarioSampler) else ScenarioSampler(config=self.config)
        self.pool = ScenarioPool(sampler, block=POOL_BLOCK, first_block=POOL_BLOCK)

    def scenarios(self, rng: np.random.Generator, n: int, source: Scenario | ScenarioSampler) -> ScenarioBatch:
        """``n`` scenarios from ``source`` (the constructor's sampler draws from a :class:`ScenarioPool`)."""
        if isinstance(source, Scenario):
            return ScenarioBatch.repeat(source, n, self.config)
        if source is self.scenario:
            return self.pool.take(rng, n)
        return sample_scenarios(rng, n, source)

    def draw(
        self, rng: np.random.Generator, n: int, options: dict[str, Any] | None = None, seed: int | None = None
    ) -> tuple[ScenarioBatch, np.ndarray, np.ndarray]:
        """Scenarios, α and β of ``n`` new episodes.

        With ``seed``, the weight ranges of sub-environment ``i`` are drawn from ``default_rng(seed + i)`` as the
        single environment reset with ``seed + i`` draws them (α, then β); otherwise all from ``rng``.
        ``options`` may override ``scenario``, ``alpha`` and ``beta`` for these episodes.
        """
        options = options or {}
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict with keys in {VECTOR_RESET_OPTIONS}, got {type(options).__name__}")
        if unknown := sorted(set(options) - set(VECTOR_RESET_OPTIONS)):
            raise ValueError(f"options: unknown keys {unknown}; reset accepts {VECTOR_RESET_OPTIONS}")
        source = self._source(options["scenario"]) if "scenario" in options else self.scenario
        batch = self.scenarios(rng, n, source)
        alpha_spec = check_weight_spec("alpha", options["alpha"]) if "alpha" in options else self.alpha
        beta_spec = check_weight_spec("beta", options["beta"], optional=True) if "beta" in options else self.beta
        if seed is not None and (isinstance(alpha_spec, tuple) or isinstance(beta_spec, tuple)):
            generators = [np.random.default_rng(seed + i) for i in range(n)]  # the seeded reset only
            alpha = _weights_per_env(alpha_spec, generators)
            beta = alpha if beta_spec is None else _weights_per_env(beta_spec, generators)
        else:
            alpha = _weights(alpha_spec, rng, n)
            beta = alpha if beta_spec is None else _weights(beta_spec, rng, n)
        return batch, alpha, beta


def _weights(spec: Any, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` weights: a fixed one repeated, or uniform draws from its range."""
    return rng.uniform(spec[0], spec[1], n) if isinstance(spec, tuple) else np.full(n, float(spec))


def _weights_per_env(spec: Any, generators: list[np.random.Generator]) -> np.ndarray:
    """One weight per generator, drawn as the single env draws it (nothing is drawn for a fixed weight)."""
    if isinstance(spec, tuple):
        return np.array([g.uniform(*spec) for g in generators])
    return np.full(len(generators), float(spec))


class BatchEpisodes:
    """A :class:`BatchCore` with its episode sampler and the autoreset bookkeeping of one autoreset mode.

    Args:
        config: The task configuration.
        num_envs: B.
        scenario: See :class:`BatchEpisodeSampler`.
        alpha: See :class:`BatchEpisodeSampler`.
        beta: See :class:`BatchEpisodeSampler`.
        max_cycles: Truncation step budget (``None``: ``config.max_steps``).
        reward: The v1 reward weights.
        autoreset_mode: One of :data:`AUTORESET_MODES`.
    """

    def __init__(
        self,
        config: TaskConfig,
        num_envs: int,
        scenario: Any,
        alpha: WeightOrRange,
        beta: WeightOrRange | None,
        max_cycles: int | None,
        reward: RewardV1Config,
        autoreset_mode: Any,
    ) -> None:
        self.num_envs = check_count("num_envs", num_envs)
        horizon = (
            config.max_steps if max_cycles is None else min(config.max_steps, check_count("max_cycles", max_cycles))
        )
        self.mode = check_autoreset_mode(autoreset_mode)
        self.sampler = BatchEpisodeSampler(config, scenario, alpha, beta)
        self.core = BatchCore(config, self.num_envs, horizon, reward)
        self.pending = np.zeros(self.num_envs, dtype=bool)  # NEXT_STEP: ended last step, reset on this one
        self.started = False
        self.all = np.ones(self.num_envs, dtype=bool)
        self.all.setflags(write=False)

    def reset(
        self, rng: np.random.Generator, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start new episodes in every sub-environment, or in those of ``options["reset_mask"]``.

        ``reset_mask`` is Gymnasium's partial reset (a ``(B,)`` bool array with at least one true entry, after a
        first full reset, without a seed): the masked sub-environments start over and leave the autoreset
        queue, the others keep their episodes.

        Returns:
            The ``(2, n_obs, B)`` observations (a buffer) and the mask of the sub-environments reset.
        """
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask"), seed) if "reset_mask" in options else self.all
        index = np.flatnonzero(mask)
        batch, alpha, beta = self.sampler.draw(rng, index.size, options, seed)
        self.core.load(index, batch, alpha, beta)
        self.pending[index] = False
        self.started = True
        return self.core.observations(), mask

    def _reset_mask(self, mask: Any, seed: int | None) -> np.ndarray:
        if not self.started or seed is not None:
            raise ValueError("options['reset_mask'] needs a first full reset and no seed")
        if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)):
            raise ValueError(
                f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},), got {mask!r}"
            )
        if not mask.any():
            raise ValueError("options['reset_mask'] must hold at least one True value")
        return mask

    def restart(self, rng: np.random.Generator, mask: np.ndarray) -> np.ndarray:
        """Start new episodes where ``mask`` is true; returns their indices."""
        index = np.flatnonzero(mask)
        if index.size:
            batch, alpha, beta = self.sampler.draw(rng, index.size)
            self.core.load(index, batch, alpha, beta)
        return index

    def step(
        self, rng: np.random.Generator, actions: np.ndarray, agents: tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[int, dict[str, Any]], np.ndarray]:
        """Step every sub-environment with ``(2, 2, B)`` normalized actions (agent, axis, sub-env) and autoreset.

        Returns:
            The ``(2, n_obs, B)`` observations (a buffer), ``(2, B)`` rewards, terminations, truncations, the
            batched infos of each agent in ``agents``, and the mask of sub-environments that started a new
            episode on this step (their human models need a reset).
        """
        core = self.core
        core.step(actions)
        terminated = core.terminated
        truncated = core.truncated(terminated)
        rewards = core.rewards.copy()
        infos: dict[int, dict[str, Any]]
        if self.mode is AutoresetMode.NEXT_STEP:
            restarted = self.pending
            index = self.restart(rng, restarted)
            rewards[:, index], terminated[index], truncated[index] = 0.0, False, False
            done = terminated | truncated
            obs = core.observations()
            infos = {agent: self.info(agent) for agent in agents}
            if done.any():
                metrics = self.metrics(done)
                for info in infos.values():
                    info["metrics"], info["_metrics"] = metrics, done.copy()
            self.pending = done
            return obs, rewards, terminated, truncated, infos, restarted
        done = terminated | truncated
        obs = core.observations()
        if not done.any():
            return obs, rewards, terminated, truncated, {agent: self.info(agent) for agent in agents}, done
        ended = np.flatnonzero(done)
        final_obs = obs[:, :, ended].transpose(0, 2, 1).copy()  # (agent, ended, n_obs)
        metrics = self.metrics(done)
        finals = {agent: {**self.info(agent, done), "metrics": metrics, "_metrics": done.copy()} for agent in agents}
        index = self.restart(rng, done)
        obs = core.observations(index)
        infos = {agent: self.info(agent) for agent in agents}
        for agent, info in infos.items():
            info["final_obs"], info["_final_obs"] = object_rows(final_obs[agent], ended, self.num_envs), done
            info["final_info"], info["_final_info"] = finals[agent], done.copy()
        return obs, rewards, terminated, truncated, infos, done

    def info(self, agent: int, mask: np.ndarray | None = None) -> dict[str, Any]:
        """The batched step info of ``agent`` (0 human, 1 robot), all sub-environments or those in ``mask``."""
        core = self.core
        values = {
            "distance_error": core.distance_error,
            "min_clearance": core.min_clearance,
            "goal_reached": core.goal_reached,
            "collision": core.collision,
            "dropped": core.dropped,
            "safe": core.safe,
            "t": core.t,
            "stage_cost": core.stage_cost[agent],
        }
        if mask is None:
            out: dict[str, Any] = {}
            for key, value in values.items():
                out[key], out["_" + key] = value.copy(), self.all
            return out
        return masked(values, mask)

    def metrics(self, mask: np.ndarray) -> dict[str, Any]:
        """The ``metrics`` entry (batched, masked) of the episodes that ended where ``mask`` is true."""
        index = np.flatnonzero(mask)
        shared = mask.copy()
        shared.setflags(write=False)  # one read-only mask serves every key
        out: dict[str, Any] = {}
        for key, value in self.core.metrics(index).items():
            out[key], out["_" + key] = scatter(value, index, self.num_envs), shared
        return out


def masked(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, Any]:
    """Gymnasium's batched form of ``values``: zero where ``mask`` is false, each with its ``_key`` mask."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        out[key] = np.where(mask.reshape(mask.shape + (1,) * (value.ndim - 1)), value, np.zeros_like(value))
        out["_" + key] = mask.copy()
    return out


def scatter(values: np.ndarray, index: np.ndarray, n: int) -> np.ndarray:
    """A length-``n`` array holding ``values`` at ``index`` and zeros elsewhere."""
    out = np.zeros((n, *values.shape[1:]), dtype=values.dtype)
    out[index] = values
    return out


def object_rows(rows: np.ndarray, index: np.ndarray, n: int) -> np.ndarray:
    """Gymnasium's ``final_obs``: an object array of length ``n`` with ``rows[j]`` at ``index[j]``, else None."""
    out = np.full(n, None, dtype=object)
    out[index] = np.fromiter(iter(rows), dtype=object, count=len(index))
    return out


def check_config(config: TaskConfig | None) -> TaskConfig:
    """The task configuration (defaults for ``None``)."""
    config = config if config is not None else TaskConfig()
    if not isinstance(config, TaskConfig):
        raise ValueError(f"config must be a TaskConfig, got {type(config).__name__}")
    return config


def check_actions(name: str, actions: Any, num_envs: int) -> np.ndarray:
    """A ``(B, 2)`` finite float array of normalized actions.

    Raises:
        ValueError: another shape, or NaN or infinite entries (naming the first bad sub-environment).
    """
    array = np.asarray(actions, dtype=np.float64)
    if array.shape != (num_envs, 2):
        raise ValueError(f"{name} must have shape ({num_envs}, 2) (one (u_x, u_y) per sub-env), got {array.shape}")
    finite = np.isfinite(array)
    if not finite.all():
        first = int(np.flatnonzero(~finite.all(axis=1))[0])
        raise ValueError(f"{name} must be finite, got {array[first].tolist()} in sub-env {first}")
    return array


BATCHED_METADATA: dict[str, Any] = {
    "render_modes": [],
    "autoreset_mode": AutoresetMode.NEXT_STEP,
    "autoreset_modes": AUTORESET_MODES,
}
"""Metadata of both vector environments (an instance's ``autoreset_mode`` is the one it runs)."""


class BatchedEnvMixin:
    """What both vector environments set up alike: the config, the reward weights and the :class:`BatchEpisodes`."""

    metadata: dict[str, Any]
    render_mode: str | None = None

    def setup_batch(
        self,
        num_envs: int,
        scenario: Any,
        config: TaskConfig | None,
        alpha: WeightOrRange,
        beta: WeightOrRange | None,
        max_cycles: int | None,
        reward: RewardV1Config | None,
        autoreset_mode: Any,
    ) -> None:
        """Validate the shared constructor arguments and build the batch."""
        self.config = check_config(config)
        self.reward_config = check_reward(reward)
        self.episodes = BatchEpisodes(
            self.config, num_envs, scenario, alpha, beta, max_cycles, self.reward_config, autoreset_mode
        )
        self.num_envs = self.episodes.num_envs
        self.autoreset_mode = self.episodes.mode
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None

    @property
    def core(self) -> BatchCore:
        """The :class:`~hrc_env.envs.batch_core.BatchCore` (state arrays of every sub-environment)."""
        return self.episodes.core

    def set_scenarios(self, scenario: Any) -> None:
        """The scenario source of every episode that starts from now on (a curriculum widens it as it goes).

        Args:
            scenario: As the constructor's ``scenario``: a :class:`~hrc_env.scenarios.Scenario`, a paper
                scenario number, a :class:`~hrc_env.scenarios.ScenarioSampler`, or ``None``.
        """
        self.episodes.sampler.set_source(scenario)
