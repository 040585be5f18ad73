"""Human models that drive the human end of the payload in the single-agent (robot) environment.

Every model follows the project's ``act(obs)`` protocol (:class:`Policy`): it maps the *human's* observation
(:mod:`hrc_env.observation`) to a normalized acceleration in the unit disc. Stochastic models draw only from
the generator handed to :meth:`HumanModel.reset`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hrc_env.config import HUMAN, TaskConfig, check_finite, check_positive
from hrc_env.networks import load_mlp, mlp_actions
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


def track(
    obs: np.ndarray, goal: tuple[float, float], speed_cap: float, tau: float, a_max: float
) -> tuple[float, float]:
    """Pursuit guidance with speed matching: accelerate towards ``v_des`` with time constant ``tau``.

    ``v_des`` points at ``goal`` with speed ``min(speed_cap, distance / tau)``, so the player slows down on
    arrival. Returns the acceleration [m/s²] clipped to the disc of radius ``a_max``.
    """
    px, py = (float(v) for v in obs[OWN_POSITION])
    vx, vy = (float(v) for v in obs[OWN_VELOCITY])
    ex, ey = goal[0] - px, goal[1] - py
    distance = math.hypot(ex, ey)
    speed = min(speed_cap, distance / tau)
    scale = speed / distance if distance > 1e-12 else 0.0
    ax, ay = (ex * scale - vx) / tau, (ey * scale - vy) / tau
    norm = math.hypot(ax, ay)
    if norm > a_max:
        ax, ay = ax * a_max / norm, ay * a_max / norm
    return ax, ay


@dataclass
class GoalSeekingHuman(HumanModel):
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


@dataclass
class VirtualTargetHuman(HumanModel):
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


LEARNED_HUMAN = Path(__file__).resolve().parent / "data" / "learned_human.npz"
"""The shipped network of :class:`LearnedHuman` (written by ``hrc distill-human``)."""


class LearnedHuman(HumanModel):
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
        self.obs_dim = int(header["obs_dim"])
        self.meta = dict(header.get("meta", {}))

    def reset(self, rng: np.random.Generator | None = None, config: TaskConfig | None = None) -> None:
        """Start an episode; the network must fit the config's observation size."""
        super().reset(rng, config)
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
        u = mlp_actions(self.layers, self.activation, x)
        if self.noise_std > 0:
            if rng is None:
                raise RuntimeError("LearnedHuman with noise needs reset(rng, config) (or an rng) before act()")
            u = u + rng.normal(0.0, self.noise_std / self.config.a_max[HUMAN], u.shape)
        return u


HUMAN_MODELS = {"virtual_target": VirtualTargetHuman, "goal_seeking": GoalSeekingHuman, "learned": LearnedHuman}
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
