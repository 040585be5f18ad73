"""Human models that drive the human end of the payload in the single-agent (robot) environment.

Every model follows the project's ``act(obs)`` protocol (:class:`Policy`): it maps the *human's* observation
(:mod:`hrc_env.observation`) to a normalized acceleration in the unit disc. Stochastic models draw only from
the generator handed to :meth:`HumanModel.reset`.

The vector environments drive ``B`` humans at once through :class:`BatchHuman`: ``act_batch(obs, rng)`` maps
a ``(B, n_obs)`` batch of human observations to ``(B, 2)`` actions drawing from one generator, and
``reset_batch(mask)`` starts the episodes of the masked sub-environments. The goal-seeking and virtual-target
models implement both protocols with one formula (:func:`pursuit`, on floats or arrays);
:class:`BatchPolicyHuman` plugs in any network with ``act_batch(obs)``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hrc_env.config import HUMAN, TaskConfig, check_finite, check_number, check_positive
from hrc_env.networks import load_mlp, network_actions
from hrc_env.observation import OWN_POSITION, OWN_TARGET, OWN_VELOCITY, TIME_LEFT, observation_size
from hrc_env.protocol import Policy


class HumanModel:
    """Base class: a :class:`Policy` on the human's observation, reset at every episode."""

    config: TaskConfig = TaskConfig()
    rng: np.random.Generator | None = None

    def reset(self, rng: np.random.Generator | None = None, config: TaskConfig | None = None) -> None:
        """Start an episode; ``rng`` is the only source of randomness the model may use.

        Called without arguments (the ``Policy.reset()`` protocol) it keeps its generator and config.
        """
        if rng is not None:
            self.rng = rng
        if config is not None:
            self.config = config

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The human's normalized acceleration for its observation ``obs``."""
        raise NotImplementedError


def _hypot(x: Any, y: Any) -> Any:
    # np.hypot guards against overflow that these magnitudes never reach, at several times the cost of sqrt.
    return math.hypot(x, y) if isinstance(x, float) else np.sqrt(x * x + y * y)


def pursuit(px: Any, py: Any, vx: Any, vy: Any, gx: Any, gy: Any, speed_cap: Any, tau: float, a_max: float) -> Any:
    """Pursuit guidance with speed matching on floats or on arrays: accelerate towards ``v_des`` in ``tau``.

    ``v_des`` points from the position ``(px, py)`` at the goal ``(gx, gy)`` with speed ``min(speed_cap,
    distance / tau)``, so the player slows down on arrival; with the velocity ``(vx, vy)`` the acceleration is
    ``(v_des − v) / tau``, clipped to the disc of radius ``a_max`` [m/s²]. Returns ``(ax, ay)``.
    """
    ex, ey = gx - px, gy - py
    distance = _hypot(ex, ey)
    if isinstance(distance, float):
        speed = min(speed_cap, distance / tau)
        scale = speed / distance if distance > 1e-12 else 0.0
    else:
        speed = np.minimum(speed_cap, distance / tau)
        scale = np.where(distance > 1e-12, speed / np.maximum(distance, 1e-12), 0.0)
    ax, ay = (ex * scale - vx) / tau, (ey * scale - vy) / tau
    norm = _hypot(ax, ay)
    if isinstance(norm, float):
        if norm > a_max:
            ax, ay = ax * a_max / norm, ay * a_max / norm
        return ax, ay
    over = norm > a_max
    safe = np.maximum(norm, 1e-300)
    return np.where(over, ax * a_max / safe, ax), np.where(over, ay * a_max / safe, ay)


def track(
    obs: np.ndarray, goal: tuple[float, float], speed_cap: float, tau: float, a_max: float
) -> tuple[float, float]:
    """:func:`pursuit` from one observation's own position and velocity towards ``goal`` [m/s²]."""
    px, py = (float(v) for v in obs[OWN_POSITION])
    vx, vy = (float(v) for v in obs[OWN_VELOCITY])
    return pursuit(px, py, vx, vy, goal[0], goal[1], speed_cap, tau, a_max)


def _column(obs: np.ndarray, index: int) -> np.ndarray:
    return obs[:, index].astype(np.float64)


def _own(obs: np.ndarray) -> tuple[np.ndarray, ...]:
    """Own position, velocity and target (position + relative target, summed in float32) of a batch, float64.

    Column by column: the vector envs hand in a transposed view, whose columns are contiguous.
    """
    p, v, t = OWN_POSITION.start, OWN_VELOCITY.start, OWN_TARGET.start
    px, py, vx, vy = _column(obs, p), _column(obs, p + 1), _column(obs, v), _column(obs, v + 1)
    tx, ty = (obs[:, p] + obs[:, t]).astype(np.float64), (obs[:, p + 1] + obs[:, t + 1]).astype(np.float64)
    return px, py, vx, vy, tx, ty


class BatchHuman:
    """Base class of batched human models for the vector environments.

    ``bind(num_envs, config)`` once, ``reset_batch(mask)`` when the masked sub-environments start an episode,
    and ``act_batch(obs, rng)`` every step with the ``(B, n_obs)`` human observations; all randomness comes
    from ``rng``. A stateless model only implements ``act_batch``.
    """

    num_envs: int = 0
    config: TaskConfig = TaskConfig()

    def bind(self, num_envs: int, config: TaskConfig) -> None:
        """Fix the batch size and the task before the first episode."""
        self.num_envs, self.config = num_envs, config

    def reset_batch(self, mask: np.ndarray) -> None:
        """The sub-environments where ``mask`` is true start an episode (stateless models: nothing to do)."""

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``(B, 2)`` normalized accelerations for the ``(B, n_obs)`` human observations ``obs``."""
        raise NotImplementedError

    def close(self) -> None:
        """Release what the model holds beyond memory (e.g. worker processes); the vector env's ``close`` calls it."""


@dataclass
class GoalSeekingHuman(BatchHuman, HumanModel):
    """Goes straight for its own target, ignoring the robot and the obstacles.

    Attributes:
        tau: Speed-matching time constant [s].
        speed_fraction: Cruise speed as a fraction of the human's ``v_max`` [-].
    """

    tau: float = 0.5
    speed_fraction: float = 1.0

    def __post_init__(self) -> None:
        check_positive("tau", self.tau)
        check_positive("speed_fraction", self.speed_fraction)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Track the own target at ``speed_fraction · v_max``."""
        cfg = self.config
        gx, gy = (float(v) for v in obs[OWN_POSITION] + obs[OWN_TARGET])
        goal = (gx, gy)
        ax, ay = track(obs, goal, self.speed_fraction * cfg.v_max[HUMAN], self.tau, cfg.a_max[HUMAN])
        return np.array([ax, ay]) / cfg.a_max[HUMAN]

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """:meth:`act` for a ``(B, n_obs)`` batch (no randomness)."""
        cfg = self.config
        a_max = cfg.a_max[HUMAN]
        px, py, vx, vy, gx, gy = _own(obs)
        ax, ay = pursuit(px, py, vx, vy, gx, gy, self.speed_fraction * cfg.v_max[HUMAN], self.tau, a_max)
        return np.stack([ax, ay], axis=1) / a_max


@dataclass
class VirtualTargetHuman(BatchHuman, HumanModel):
    """The paper's scenario-3 human (docs/formulation.md §4): follows a virtual target, with acceleration noise.

    The virtual target sits at ``x_f + offset_fraction·‖x_f − x‖·(cos θ, sin θ)`` and so converges to the
    target ``x_f`` as the human arrives; the human tracks it with :func:`track` (pursuit guidance plus speed
    matching, time constant ``tau``), at ``slow_speed_fraction·v_max`` for the first ``slow_duration``
    seconds and at ``v_max`` afterwards, with no feedback from the robot. Each axis then gets
    ``N(0, noise_std²)``; the sum is clipped to ``a_max`` by the environment.

    Attributes:
        offset_fraction: Distance of the virtual target behind the target, relative to ``‖x_f − x‖`` [-].
        heading_deg: Direction θ of that offset [deg] (180: the target is approached from the −x side).
        tau: Speed-matching time constant [s].
        slow_speed_fraction: Speed cap during the first ``slow_duration`` seconds, fraction of ``v_max`` [-].
        slow_duration: Duration of the slow phase [s].
        noise_std: Acceleration noise per axis [m/s²]; ``None`` means ``a_max / 5`` (the paper); 0 is the
            nominal, noise-free human.
    """

    offset_fraction: float = 0.5
    heading_deg: float = 180.0
    tau: float = 0.5
    slow_speed_fraction: float = 0.6
    slow_duration: float = 4.0
    noise_std: float | None = None

    def __post_init__(self) -> None:
        check_finite("offset_fraction", self.offset_fraction)
        if self.offset_fraction < 0:
            raise ValueError(f"offset_fraction must be in [0, inf), got {self.offset_fraction}")
        check_finite("heading_deg", self.heading_deg)
        check_positive("tau", self.tau)
        check_positive("slow_speed_fraction", self.slow_speed_fraction)
        check_finite("slow_duration", self.slow_duration)
        if self.noise_std is not None:
            check_finite("noise_std", self.noise_std)
            if self.noise_std < 0:
                raise ValueError(f"noise_std must be in [0, inf), got {self.noise_std}")

    @property
    def sigma(self) -> float:
        """The effective noise standard deviation [m/s²]."""
        return self.config.a_max[HUMAN] / 5.0 if self.noise_std is None else self.noise_std

    def virtual_target(self, obs: np.ndarray) -> tuple[float, float]:
        """The virtual target for the human observation ``obs`` [m]."""
        tx, ty = (float(v) for v in obs[OWN_POSITION] + obs[OWN_TARGET])  # summed in the observation's float32
        rx, ry = (float(v) for v in obs[OWN_TARGET])
        offset = self.offset_fraction * math.hypot(rx, ry)
        heading = math.radians(self.heading_deg)
        return tx + offset * math.cos(heading), ty + offset * math.sin(heading)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Track the virtual target and add the acceleration noise."""
        cfg = self.config
        elapsed = (1.0 - float(obs[TIME_LEFT])) * cfg.episode_length
        fraction = self.slow_speed_fraction if elapsed < self.slow_duration - 1e-9 else 1.0
        ax, ay = track(obs, self.virtual_target(obs), fraction * cfg.v_max[HUMAN], self.tau, cfg.a_max[HUMAN])
        sigma = self.sigma
        if sigma > 0:
            if self.rng is None:
                raise RuntimeError("VirtualTargetHuman.reset(rng, config) must be called before act()")
            nx, ny = self.rng.normal(0.0, sigma, 2)
            ax, ay = ax + nx, ay + ny
        return np.array([ax, ay]) / cfg.a_max[HUMAN]

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """:meth:`act` for a ``(B, n_obs)`` batch; the noise of all sub-environments is drawn from ``rng``."""
        cfg = self.config
        px, py, vx, vy, tx, ty = _own(obs)
        rx, ry = _column(obs, OWN_TARGET.start), _column(obs, OWN_TARGET.start + 1)
        offset = self.offset_fraction * _hypot(rx, ry)
        heading = math.radians(self.heading_deg)
        elapsed = (1.0 - _column(obs, obs.shape[1] + TIME_LEFT)) * cfg.episode_length
        fraction = np.where(elapsed < self.slow_duration - 1e-9, self.slow_speed_fraction, 1.0)
        gx, gy = tx + offset * math.cos(heading), ty + offset * math.sin(heading)
        a_max = cfg.a_max[HUMAN]
        ax, ay = pursuit(px, py, vx, vy, gx, gy, fraction * cfg.v_max[HUMAN], self.tau, a_max)
        out = np.stack([ax, ay], axis=1)
        if self.sigma > 0:
            out += rng.normal(0.0, self.sigma, out.shape)
        return out / a_max


class PolicyHuman(HumanModel):
    """Drives the human with any :class:`Policy` on the human's observation (e.g. the game expert's human side).

    Args:
        policy: An object with ``act(obs) -> action``; its ``reset()`` is called at each episode if present.
    """

    def __init__(self, policy: Policy) -> None:
        if not callable(getattr(policy, "act", None)):
            raise ValueError(f"policy must have an act(obs) method, got {type(policy).__name__}")
        self.policy = policy

    def reset(self, rng: np.random.Generator | None = None, config: TaskConfig | None = None) -> None:
        """Reset the wrapped policy too."""
        super().reset(rng, config)
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Delegate to the wrapped policy."""
        return np.asarray(self.policy.act(obs), dtype=float)


class SwitchingHuman(HumanModel):
    """One human model until a fraction of the episode has passed, then another (a human who changes its mind).

    Args:
        first: The model at the start of the episode.
        second: The model after the switch.
        switch: Fraction of the episode ``T_f`` after which ``second`` acts, in ``(0, 1)``.
    """

    def __init__(self, first: HumanModel, second: HumanModel, switch: float = 0.5) -> None:
        for name, model in (("first", first), ("second", second)):
            if not isinstance(model, HumanModel):
                raise ValueError(f"{name} must be a HumanModel, got {type(model).__name__}")
        check_number("switch", switch)
        if not 0.0 < switch < 1.0:
            raise ValueError(f"switch must be in (0, 1), got {switch!r}")
        self.first, self.second, self.switch = first, second, float(switch)

    def reset(self, rng: np.random.Generator | None = None, config: TaskConfig | None = None) -> None:
        """Reset both models (they share the episode's generator)."""
        super().reset(rng, config)
        self.first.reset(rng, config)
        self.second.reset(rng, config)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """``first`` while more than ``1 − switch`` of the episode is left, then ``second``."""
        time_left = float(obs[TIME_LEFT])
        return (self.first if time_left > 1.0 - self.switch else self.second).act(obs)


class BatchPolicyHuman(BatchHuman):
    """Drives ``B`` humans with any batched policy ``act_batch(obs) -> (B, 2)`` (e.g. a distilled network).

    Args:
        policy: An object with ``act_batch(obs)``; its ``reset_batch(mask)`` is called when sub-environments
            start an episode, if it has one.
    """

    def __init__(self, policy: Any) -> None:
        if not callable(getattr(policy, "act_batch", None)):
            raise ValueError(f"policy must have an act_batch(obs) method, got {type(policy).__name__}")
        self.policy = policy

    def reset_batch(self, mask: np.ndarray) -> None:
        """Forward to the policy's ``reset_batch`` if it has one."""
        reset = getattr(self.policy, "reset_batch", None)
        if callable(reset):
            reset(mask)

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Delegate to the wrapped policy (it draws no randomness from ``rng``)."""
        return np.asarray(self.policy.act_batch(obs), dtype=np.float64).reshape(obs.shape[0], 2)


LEARNED_HUMAN = Path(__file__).resolve().parent / "data" / "learned_human.npz"
"""The first shipped network of :class:`LearnedHuman` (model ``"learned"``, written by ``hrc distill-human``)."""
LEARNED_HUMAN_V2 = Path(__file__).resolve().parent / "data" / "learned_human_v2.npz"
"""The second shipped network (model ``"learned_v2"``): 4000 episodes of the game human, half of them beside a
fine-tuned robot, cloned by a 256×256 network that also sees the payload–obstacle geometry
(``hrc distill-human --episodes 4000 --learner results/rl/levers/noise4_bonus300.npz --hidden 256 256 --geometry
--out hrc_env/data/learned_human_v2.npz``); how well each stands in for the game human:
``results/human/fidelity.md``."""
LEARNED_HUMAN_V3 = Path(__file__).resolve().parent / "data" / "learned_human_v3.npz"
"""The third shipped network (model ``"learned_v3"``): DAgger for the human, 2000 episodes in which ``learned_v2``
drives and the game human takes over half the steps and labels all of them, trained on them together with
``learned_v2``'s data (``hrc distill-human --episodes 2000 --seed 7100000 --human hrc_env/data/learned_human_v2.npz
--aggregate <learned_v2's work folder> --learner results/rl/levers/noise4_bonus300.npz --hidden 256 256
--geometry --out hrc_env/data/learned_human_v3.npz``)."""


class LearnedHuman(BatchHuman, HumanModel):
    """The game expert's human side, distilled into a small network: a game-like human at network speed.

    The network maps the human's observation to its normalized action (:mod:`hrc_env.networks`); it was trained
    on the game human's actions in closed loop with the expert robot and with learned robots
    (:mod:`training.human`), over random scenarios with 0–K obstacles and α ∈ [0.05, 0.5]. It plays the game's
    human side only approximately: where the game human would replan around an obstacle it follows the average
    of what it saw. ``act_batch`` evaluates a whole batch of humans at once (the vectorized environments).

    Args:
        path: The network file; ``None`` is the shipped :data:`LEARNED_HUMAN`.
        noise_std: Acceleration noise per axis [m/s²], ``≥ 0``; 0 (the default) is deterministic.
    """

    def __init__(self, path: str | Path | None = None, noise_std: float = 0.0) -> None:
        check_finite("noise_std", noise_std)
        if noise_std < 0:
            raise ValueError(f"noise_std must be in [0, inf), got {noise_std!r}")
        self.noise_std = float(noise_std)
        self.path = Path(path) if path is not None else LEARNED_HUMAN
        self.layers, self.activation, header = load_mlp(self.path)
        self.obs_dim, self.geometry = int(header["obs_dim"]), int(header["geometry"])
        self.meta = dict(header.get("meta", {}))

    def bind(self, num_envs: int, config: TaskConfig) -> None:
        """Fix the batch size and the task (the vector envs); the network must fit its observation size."""
        super().bind(num_envs, config)
        self._check_size()

    def reset(self, rng: np.random.Generator | None = None, config: TaskConfig | None = None) -> None:
        """Start an episode; the network must fit the config's observation size."""
        HumanModel.reset(self, rng, config)
        self._check_size()

    def _check_size(self) -> None:
        if observation_size(self.config.max_obstacles) != self.obs_dim:
            raise ValueError(
                f"config: the learned human takes {self.obs_dim} observation entries, this config has "
                f"{observation_size(self.config.max_obstacles)} (max_obstacles={self.config.max_obstacles})"
            )

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The human's normalized action for its observation ``obs``."""
        return self.act_batch(np.asarray(obs, dtype=np.float32)[None], self.rng)[0].astype(np.float64)

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Normalized actions ``(B, 2)`` for human observations ``(B, 16 + 4K)``."""
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (B, {self.obs_dim}), got shape {x.shape}")
        u = network_actions(self.layers, self.activation, self.geometry, x)
        if self.noise_std > 0:
            if rng is None:
                raise RuntimeError("LearnedHuman with noise needs reset(rng, config) (or an rng) before act()")
            u = u + rng.normal(0.0, self.noise_std / self.config.a_max[HUMAN], u.shape)
        return u


class MixedHuman(BatchHuman):
    """Several batched human models in one vector env: each sub-environment is driven by one of them.

    Sub-environment ``i`` gets model ``j`` for ``i`` in the ``j``-th block of the batch, the blocks sized by the
    weights (largest remainders): a fixed assignment, so no randomness is drawn for it and every model meets
    the same distribution of episodes.

    Args:
        models: ``(model, weight)`` pairs; a model is anything :func:`make_batch_human` takes (e.g. a name).
    """

    def __init__(self, models: Sequence[tuple[Any, float]]) -> None:
        if not models:
            raise ValueError("models must hold at least one (model, weight) pair")
        weights = np.array([check_number(f"models[{i}] weight", w) for i, (_, w) in enumerate(models)])
        if np.any(weights < 0) or weights.sum() <= 0:
            raise ValueError(f"models: weights must be in [0, inf) and not all 0, got {weights.tolist()}")
        self.models = [make_batch_human(model) for model, _ in models]
        self.weights = weights / weights.sum()
        self.blocks: list[np.ndarray] = []

    def bind(self, num_envs: int, config: TaskConfig) -> None:
        """Split the batch into one block per model and bind each to its block's size."""
        super().bind(num_envs, config)
        exact = self.weights * num_envs
        counts = np.floor(exact).astype(int)
        counts[np.argsort(counts - exact)[: num_envs - counts.sum()]] += 1
        edges = np.concatenate([[0], np.cumsum(counts)])
        self.blocks = [np.arange(a, b) for a, b in itertools.pairwise(edges)]
        for model, block in zip(self.models, self.blocks, strict=True):
            model.bind(len(block), config)

    def reset_batch(self, mask: np.ndarray) -> None:
        """Forward each model its block of the mask."""
        for model, block in zip(self.models, self.blocks, strict=True):
            model.reset_batch(mask[block])

    def close(self) -> None:
        """Close every model."""
        for model in self.models:
            model.close()

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Each block's actions from its model."""
        out = np.empty((obs.shape[0], 2))
        for model, block in zip(self.models, self.blocks, strict=True):
            if len(block):
                out[block] = model.act_batch(obs[block], rng)
        return out


class LearnedHumanV2(LearnedHuman):
    """:class:`LearnedHuman` with the second shipped network, :data:`LEARNED_HUMAN_V2` (model ``"learned_v2"``).

    Args:
        noise_std: Acceleration noise per axis [m/s²], ``≥ 0``; 0 (the default) is deterministic.
    """

    def __init__(self, noise_std: float = 0.0) -> None:
        super().__init__(LEARNED_HUMAN_V2, noise_std)


class LearnedHumanV3(LearnedHuman):
    """:class:`LearnedHuman` with the third shipped network, :data:`LEARNED_HUMAN_V3` (model ``"learned_v3"``).

    Args:
        noise_std: Acceleration noise per axis [m/s²], ``≥ 0``; 0 (the default) is deterministic.
    """

    def __init__(self, noise_std: float = 0.0) -> None:
        super().__init__(LEARNED_HUMAN_V3, noise_std)


HUMAN_MODELS = {"virtual_target": VirtualTargetHuman, "goal_seeking": GoalSeekingHuman, "learned": LearnedHuman,
                "learned_v2": LearnedHumanV2, "learned_v3": LearnedHumanV3}  # fmt: skip
"""Human models selectable by name."""


def make_human(spec: HumanModel | str | Policy | None) -> HumanModel:
    """A human model from an instance, a name in :data:`HUMAN_MODELS`, a :class:`Policy`, or ``None``."""
    if spec is None:
        return VirtualTargetHuman()
    if isinstance(spec, HumanModel):
        return spec
    if isinstance(spec, str):
        if spec not in HUMAN_MODELS:
            raise ValueError(f"human must be one of {sorted(HUMAN_MODELS)}, got {spec!r}")
        return HUMAN_MODELS[spec]()
    return PolicyHuman(spec)


def make_batch_human(spec: BatchHuman | str | Any | None) -> BatchHuman:
    """A batched human for the vector environments.

    Args:
        spec: A :class:`BatchHuman`, a name in :data:`HUMAN_MODELS`, an object with ``act_batch(obs)``
            (wrapped in :class:`BatchPolicyHuman`), or ``None`` (the paper's noisy virtual target).
    """
    if spec is None or isinstance(spec, str):
        human = make_human(spec)
        assert isinstance(human, BatchHuman)
        return human
    if isinstance(spec, BatchHuman):
        return spec
    if callable(getattr(spec, "act_batch", None)):
        return BatchPolicyHuman(spec)
    raise ValueError(
        f"human must be a BatchHuman, one of {sorted(HUMAN_MODELS)}, an object with act_batch(obs) or None, "
        f"got {type(spec).__name__}"
    )
