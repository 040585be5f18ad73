"""Frozen, validated configuration of the payload-carrying task.

Every field carries its unit in its docstring. Validation lives in ``__post_init__`` and raises
``ValueError`` naming the field and the allowed range (``assert`` would vanish under ``python -O``).
Derived quantities are properties, never stored twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

HUMAN, ROBOT = 0, 1
"""Row indices of the two players in every ``(2, ...)`` array of this project."""

AGENTS = ("human", "robot")
"""Agent names in row order."""


MAX_EPISODE_STEPS = 100_000
"""The largest step budget of an episode, ``round(T_f / dt)`` [-]: the env preallocates its run buffers."""


def check_number(name: str, value: object) -> float:
    """``value`` as a float, or ``TypeError`` naming ``name`` if it is not a real number.

    A bool, a string, ``None`` or an array is not a real number here.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    return float(value)


def check_finite(name: str, value: float) -> None:
    """Raise ``TypeError`` if ``value`` is not a real number, ``ValueError`` if it is NaN or infinite."""
    if not math.isfinite(check_number(name, value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


def check_positive(name: str, value: float) -> None:
    """Raise ``ValueError`` unless ``value`` is finite and > 0."""
    check_finite(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be in (0, inf), got {value!r}")


def check_range(name: str, value: float, low: float, high: float, *, closed: bool = False) -> None:
    """Raise ``ValueError`` unless ``low < value < high`` (``<=`` on both sides if ``closed``)."""
    check_finite(name, value)
    inside = low <= value <= high if closed else low < value < high
    if not inside:
        brackets = "[]" if closed else "()"
        raise ValueError(f"{name} must be in {brackets[0]}{low}, {high}{brackets[1]}, got {value!r}")


def as_pair(name: str, value: float | tuple[float, float]) -> tuple[float, float]:
    """Turn a scalar or a (human, robot) pair into a validated pair of positive floats."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be a scalar or a (human, robot) pair of numbers, got {value!r}")
    values = [check_number(name, v) for v in np.ravel(np.asarray(value, dtype=object))]
    if len(values) == 1:
        values *= 2
    if len(values) != 2:
        raise ValueError(f"{name} must be a scalar or a (human, robot) pair, got {value!r}")
    for who, v in zip(AGENTS, values, strict=True):
        check_positive(f"{name}[{who}]", v)
    return values[0], values[1]


@dataclass(frozen=True)
class CostConfig:
    """Weights of the players' objectives (docs/formulation.md §1).

    ``J_i = Σ_k ‖x_i(k) − x_i,f‖² + λ_a Σ_k ‖a_i(k)‖²`` and the robot adds ``λ_s Σ_k s(k)²``.
    """

    lambda_a: float = 0.1
    """Acceleration weight λ_a [1/(m/s²)² relative to 1/m²]; the project default 0.1 (docs/formulation.md §1)."""
    lambda_s: float = 1e3
    """Slack weight λ_s of the robot [1/m⁴]; the project default 1e3 (docs/formulation.md §1)."""

    def __post_init__(self) -> None:
        check_positive("lambda_a", self.lambda_a)
        check_positive("lambda_s", self.lambda_s)


@dataclass(frozen=True)
class RewardConfig:
    """Penalties added to the negative stage cost of each player (see the env docstring)."""

    band_penalty: float = 1.0
    """Reward subtracted from both players for every step the payload is outside ``d ± ε`` [-]."""
    collision_penalty: float = 100.0
    """Reward subtracted from both players on the step the payload penetrates an obstacle [-]."""
    drop_penalty: float = 100.0
    """Reward subtracted from both players on the step the payload is dropped [-]."""

    def __post_init__(self) -> None:
        for name in ("band_penalty", "collision_penalty", "drop_penalty"):
            value = getattr(self, name)
            check_finite(name, value)
            if value < 0:
                raise ValueError(f"{name} must be in [0, inf), got {value!r}")


@dataclass(frozen=True)
class RewardV1Config:
    """Weights and bounds of the learning reward of ``payload_carry_v1`` (see its Rewards section).

    Every term is dimensionless: lengths are divided by ``progress_scale`` or by the drop distance, actions are
    normalized. The bounds that follow from the weights and a task (:meth:`step_cost_bound`,
    :meth:`reward_bound`) are derived, never stored.
    """

    gamma: float = 0.99
    """Discount γ of the potential-based progress term ``γΦ(s′) − Φ(s)`` [-]; match the learner's discount."""
    progress_scale: float = 1.0
    """Length L that turns the mean distance to the targets into the potential ``Φ = −min(D, D_max)/L`` [m]."""
    max_distance: float = 15.0
    """Clip D_max of the mean distance D in the potential [m] (bounds Φ, so the per-step reward is bounded)."""
    success_bonus: float = 10.0
    """Bonus B on the step both players reach their targets [-]."""
    band_weight: float = 1.0
    """Weight w_b of the band cost ``w_b·min(1, (e/e_drop)²)``, e the distance error [-]."""
    out_of_band_weight: float = 0.1
    """Weight w_o of the indicator ``|e| > ε`` [-]."""
    control_weight: float = 0.05
    """Weight w_u of the control cost ``w_u·‖u‖²`` on the agent's own normalized action [-]."""
    failure_penalty: float = 10.0
    """Constant P0 of the failure penalty ``P(k) = P0 + c_max·(T − k)`` [-]; > 0 makes failing strictly worse."""
    clearance_weight: float = 0.0
    """Weight w_c of the obstacle-clearance cost ``w_c·max(0, 1 − c/c_m)²``, c the least clearance of the payload
    segment from the obstacles after the step [-]; 0 (the default) leaves the term out."""
    clearance_margin: float = 0.1
    """Clearance c_m below which the clearance cost is paid [m]."""

    def __post_init__(self) -> None:
        check_range("gamma", self.gamma, 0.0, 1.0, closed=True)
        if self.gamma == 0.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        check_positive("progress_scale", self.progress_scale)
        check_positive("max_distance", self.max_distance)
        check_positive("failure_penalty", self.failure_penalty)
        check_positive("clearance_margin", self.clearance_margin)
        for name in ("success_bonus", "band_weight", "out_of_band_weight", "control_weight", "clearance_weight"):
            value = getattr(self, name)
            check_finite(name, value)
            if value < 0:
                raise ValueError(f"{name} must be in [0, inf), got {value!r}")

    def max_progress_step(self, task: TaskConfig) -> float:
        """Δ_max: the largest change of the mean distance D in one step [m].

        A player moves at most ``v_max·dt + ½·a_max·dt²`` per step (its speed is at most ``v_max`` at the step's
        start), so D, the mean of two distances, changes by at most the mean of the two.
        """
        dt = task.dt
        return 0.5 * sum(v * dt + 0.5 * a * dt * dt for v, a in zip(task.v_max, task.a_max, strict=True))

    def step_cost_bound(self, task: TaskConfig) -> float:
        """c_max: the most any step that does not fail can lose, ``w_b + w_o + w_u + w_c + γ·Δ_max/L``."""
        progress = self.gamma * self.max_progress_step(task) / self.progress_scale
        return self.band_weight + self.out_of_band_weight + self.control_weight + self.clearance_weight + progress

    def step_gain_bound(self, task: TaskConfig) -> float:
        """The most any step can gain, ``B + γ·Δ_max/L + (1 − γ)·D_max/L``."""
        scale = self.progress_scale
        progress = self.gamma * self.max_progress_step(task) / scale + (1.0 - self.gamma) * self.max_distance / scale
        return self.success_bonus + progress

    def reward_bound(self, task: TaskConfig, horizon: int) -> float:
        """The bound on ``|r|`` of every step of an episode of ``horizon`` steps: ``max(P(0), gain bound)``."""
        return max(self.failure_penalty + self.step_cost_bound(task) * horizon, self.step_gain_bound(task))


@dataclass(frozen=True)
class TaskConfig:
    """Physical and episode parameters of the payload task (docs/formulation.md §1 and §4, paper Table I)."""

    dt: float = 0.1
    """Sampling period [s]."""
    payload_length: float = 3.0
    """Payload length d [m]: the nominal human-robot distance."""
    band_tolerance: float = 0.05
    """Band half-width ε [m]: the distance must stay in [d − ε, d + ε]."""
    v_max: tuple[float, float] = (1.5, 3.0)
    """Speed limits (human, robot) [m/s]; a scalar is used for both."""
    a_max: tuple[float, float] = (5.0, 25.0)
    """Acceleration limits (human, robot) [m/s²]; a scalar is used for both."""
    episode_length: float = 10.0
    """Episode length T_f [s], at most :data:`MAX_EPISODE_STEPS` steps of ``dt``."""
    goal_tolerance: float = 0.05
    """Distance to its target under which a player has arrived [m]."""
    drop_threshold: float | None = None
    """|‖x_1 − x_2‖ − d| above which the payload is dropped [m]; ``None`` means 10·ε."""
    max_obstacles: int = 3
    """Maximum number of obstacles K carried in observations and state [-]."""
    workspace_bound: float = 100.0
    """Scenario starts, targets, obstacle centres and radii must lie in [−bound, bound] [m]; finite
    observation bounds follow from it."""
    cost: CostConfig = field(default_factory=CostConfig)
    """Objective weights shared by the rewards and the game."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Penalties of the reward."""
    terminate_on_collision: bool = True
    """End the episode when the payload penetrates an obstacle (``False`` keeps running and counts it)."""
    terminate_on_drop: bool = True
    """End the episode when the payload is dropped (``False`` keeps running and counts it)."""

    def __post_init__(self) -> None:
        check_positive("dt", self.dt)
        check_positive("payload_length", self.payload_length)
        check_positive("band_tolerance", self.band_tolerance)
        if self.band_tolerance >= self.payload_length:
            raise ValueError(
                f"band_tolerance must be in (0, payload_length={self.payload_length}), got {self.band_tolerance!r}"
            )
        object.__setattr__(self, "v_max", as_pair("v_max", self.v_max))
        object.__setattr__(self, "a_max", as_pair("a_max", self.a_max))
        check_positive("episode_length", self.episode_length)
        if self.episode_length < self.dt:
            raise ValueError(f"episode_length must be in [dt={self.dt}, inf), got {self.episode_length!r}")
        if self.episode_length / self.dt > MAX_EPISODE_STEPS + 0.5:
            raise ValueError(
                f"episode_length must be at most MAX_EPISODE_STEPS·dt = {MAX_EPISODE_STEPS * self.dt:g} s "
                f"({MAX_EPISODE_STEPS} steps of dt={self.dt}), got {self.episode_length!r}"
            )
        check_positive("goal_tolerance", self.goal_tolerance)
        if self.drop_threshold is not None:
            check_positive("drop_threshold", self.drop_threshold)
            if self.drop_threshold <= self.band_tolerance:
                raise ValueError(
                    f"drop_threshold must be in (band_tolerance={self.band_tolerance}, inf), "
                    f"got {self.drop_threshold!r}"
                )
        if isinstance(self.max_obstacles, bool) or not isinstance(self.max_obstacles, (int, np.integer)):
            raise ValueError(f"max_obstacles must be an integer in [0, 64], got {self.max_obstacles!r}")
        if not 0 <= self.max_obstacles <= 64:
            raise ValueError(f"max_obstacles must be in [0, 64], got {self.max_obstacles!r}")
        check_positive("workspace_bound", self.workspace_bound)
        if not isinstance(self.cost, CostConfig):
            raise ValueError(f"cost must be a CostConfig, got {type(self.cost).__name__}")
        if not isinstance(self.reward, RewardConfig):
            raise ValueError(f"reward must be a RewardConfig, got {type(self.reward).__name__}")

    @property
    def drop_distance(self) -> float:
        """The effective drop threshold [m] (``drop_threshold`` or 10·ε)."""
        return 10.0 * self.band_tolerance if self.drop_threshold is None else self.drop_threshold

    @property
    def max_steps(self) -> int:
        """Number of steps in a full episode, ``round(T_f / dt)``."""
        return max(1, round(self.episode_length / self.dt))

    @property
    def reach(self) -> float:
        """Largest coordinate magnitude a player can reach in an episode, ``bound + T_f·max(v_max)`` [m]."""
        return self.workspace_bound + self.episode_length * max(self.v_max)

    @property
    def band(self) -> tuple[float, float]:
        """The admissible distance interval ``(d − ε, d + ε)`` [m]."""
        return self.payload_length - self.band_tolerance, self.payload_length + self.band_tolerance

    @property
    def v_max_array(self) -> np.ndarray:
        """Speed limits as a ``(2,)`` array [m/s]."""
        return np.asarray(self.v_max, dtype=float)

    @property
    def a_max_array(self) -> np.ndarray:
        """Acceleration limits as a ``(2,)`` array [m/s²]."""
        return np.asarray(self.a_max, dtype=float)
