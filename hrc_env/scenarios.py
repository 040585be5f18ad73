"""Scenarios: initial states, targets and obstacles of one episode (docs/formulation.md §4).

A :class:`Scenario` is a frozen value. It knows the human target and the final payload heading; the robot
target follows from them and the payload length. :func:`paper_scenario` gives the paper's three scenarios
and :func:`random_scenario` samples feasible ones from an explicit ``np.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hrc_env import dynamics
from hrc_env.config import TaskConfig, check_finite

PAPER_OBSTACLE = (0.0, 4.0, 0.5)
"""The obstacle of paper scenarios 2 and 3 (centre x, centre y, radius) [m], from the authors' code."""


def _numbers(name: str, value: Any) -> np.ndarray:
    """``value`` as a float array, or ``TypeError`` naming ``name`` (strings and non-numbers are refused)."""
    raw = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
    if raw.dtype.kind in "OUS" and any(isinstance(v, (str, bytes)) for v in raw.flat):
        raise TypeError(f"{name} must hold numbers, got {value!r}")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must hold numbers, got {value!r}") from None


def _vector(name: str, value: Any, length: int) -> np.ndarray:
    array = _numbers(name, value)
    if array.shape != (length,):
        raise ValueError(f"{name} must have shape ({length},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Scenario:
    """One episode's physical set-up.

    Attributes:
        human_start: Human initial state ``(px, py, vx, vy)`` [m, m/s].
        robot_start: Robot initial state ``(px, py, vx, vy)`` [m, m/s].
        human_target: Human target position [m].
        final_heading: Heading of the payload at the goal, from the human to the robot [rad].
        obstacles: ``(M, 3)`` discs ``(cx, cy, radius)`` [m]; ``M`` may be 0.
        name: A label for plots and logs.
    """

    human_start: np.ndarray
    robot_start: np.ndarray
    human_target: np.ndarray
    final_heading: float
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    name: str = "custom"

    def __post_init__(self) -> None:
        object.__setattr__(self, "human_start", _vector("human_start", self.human_start, 4))
        object.__setattr__(self, "robot_start", _vector("robot_start", self.robot_start, 4))
        object.__setattr__(self, "human_target", _vector("human_target", self.human_target, 2))
        check_finite("final_heading", self.final_heading)
        object.__setattr__(self, "final_heading", float(self.final_heading))
        obstacles = _numbers("obstacles", self.obstacles)
        if obstacles.size == 0:
            obstacles = np.zeros((0, 3))
        if obstacles.ndim != 2 or obstacles.shape[1] != 3:
            raise ValueError(f"obstacles must have shape (M, 3), rows (cx, cy, radius), got shape {obstacles.shape}")
        if not np.all(np.isfinite(obstacles)):
            raise ValueError(f"obstacles must be finite, got {obstacles.tolist()}")
        if np.any(obstacles[:, 2] <= 0):
            raise ValueError(f"obstacles radius must be in (0, inf), got {obstacles[:, 2].tolist()}")
        obstacles.setflags(write=False)
        object.__setattr__(self, "obstacles", obstacles)

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles ``M``."""
        return int(self.obstacles.shape[0])

    def initial_state(self) -> np.ndarray:
        """Both initial states as a ``(2, 4)`` array, rows human, robot [m, m/s]."""
        return np.stack([self.human_start, self.robot_start])

    def targets(self, payload_length: float) -> np.ndarray:
        """Both targets as a ``(2, 2)`` array: the robot's is ``x_1,f + d·(cos θ_f, sin θ_f)`` [m]."""
        heading = np.array([math.cos(self.final_heading), math.sin(self.final_heading)])
        return np.stack([self.human_target, self.human_target + payload_length * heading])

    def validate(self, config: TaskConfig) -> None:
        """Check the scenario against a task configuration.

        Raises:
            ValueError: a start off the band, a start or goal pose inside an obstacle, a start speed above
                ``v_max``, or more obstacles than ``config.max_obstacles``.
        """
        if self.n_obstacles > config.max_obstacles:
            raise ValueError(
                f"obstacles: a scenario may hold at most max_obstacles={config.max_obstacles} obstacles, "
                f"got {self.n_obstacles}"
            )
        bound = config.workspace_bound
        coords = np.concatenate(
            [
                self.human_start[:2],
                self.robot_start[:2],
                self.targets(config.payload_length).ravel(),
                self.obstacles.ravel(),
            ]
        )
        if np.any(np.abs(coords) > bound):
            raise ValueError(
                f"scenario: positions, targets and obstacles must lie in [-{bound}, {bound}] m "
                f"(config.workspace_bound), got max |value| {np.abs(coords).max():.3f}"
            )
        x0 = self.initial_state()
        error = float(dynamics.distance_error(x0[0, :2], x0[1, :2], config.payload_length))
        if abs(error) > config.band_tolerance + 1e-9:
            raise ValueError(
                f"robot_start: the start distance error must be in [-{config.band_tolerance}, "
                f"{config.band_tolerance}] m (on the band), got {error:.4f} m"
            )
        for who, start, v_max in zip(("human_start", "robot_start"), x0, config.v_max, strict=True):
            speed = float(np.hypot(start[2], start[3]))
            if speed > v_max + 1e-9:
                raise ValueError(f"{who}: the start speed must be in [0, {v_max}] m/s, got {speed:.4f}")
        goal = self.targets(config.payload_length)
        for pose, (x1, x2) in (("start", (x0[0, :2], x0[1, :2])), ("goal", (goal[0], goal[1]))):
            if self.n_obstacles == 0:
                continue
            clearance = dynamics.segment_clearance(x1, x2, self.obstacles[:, :2], self.obstacles[:, 2])
            worst = int(np.argmin(clearance))
            if clearance[worst] <= 0:
                raise ValueError(
                    f"obstacles[{worst}]: the payload at the {pose} pose must be clear of it "
                    f"(clearance in (0, inf) m), got {clearance[worst]:.4f} m"
                )


def paper_scenario(number: int, *, payload_length: float = 3.0) -> Scenario:
    """The paper's scenarios (docs/formulation.md §4, Table II): 1 without, 2 and 3 with the obstacle.

    The robot starts at the human's start ``+ d·(cos 225°, sin 225°)``, the payload ends heading 90°, and both
    players start at rest. Scenarios 2 and 3 share the same geometry; they differ in the human's strategy,
    which is not part of the scenario.
    """
    if number not in (1, 2, 3):
        raise ValueError(f"number must be in {{1, 2, 3}}, got {number!r}")
    human = np.array([-1.5, 6.5])
    robot = human + payload_length * np.array([math.cos(math.radians(225.0)), math.sin(math.radians(225.0))])
    obstacles = np.zeros((0, 3)) if number == 1 else np.array([PAPER_OBSTACLE])
    return Scenario(
        human_start=np.r_[human, 0.0, 0.0],
        robot_start=np.r_[robot, 0.0, 0.0],
        human_target=np.array([8.0, 2.0]),
        final_heading=math.radians(90.0),
        obstacles=obstacles,
        name=f"paper-{number}",
    )


@dataclass(frozen=True)
class ScenarioSampler:
    """Distribution of :func:`random_scenario`; callable with a generator, so envs can take it as ``scenario=``.

    Attributes:
        workspace: ``(x_min, x_max, y_min, y_max)`` holding both players at start and goal [m].
        travel: ``(min, max)`` distance from the human start to the human target [m].
        radius: ``(min, max)`` obstacle radius [m].
        n_obstacles: Fixed obstacle count, or ``None`` for a random one (:attr:`count_weights`).
        margin: Least clearance of the payload from every obstacle at the start and goal poses [m].
        config: The task configuration scenarios are checked against.
        max_count: Largest random obstacle count, in ``[0, config.max_obstacles]``; ``None`` is
            ``config.max_obstacles`` (a curriculum lowers it to start with fewer obstacles than slots).
        heading_change: ``(min, max)`` size of the payload heading's change from the start to the goal pose
            [rad], within ``[0, π]``, its sign drawn evenly; ``None``: the goal heading is uniform, independent
            of the start's. With a short ``travel`` it gives final approaches: both players start a few
            centimetres to decimetres from their targets (the robot about ``d·|Δheading|`` from its own).
        count_weights: Relative weights of the random obstacle counts ``0, 1, …`` (entry ``c`` weighs count
            ``c``; counts past the tuple or past :attr:`count_limit` have weight 0), normalised over
            ``[0, count_limit]``; ``None`` is uniform in ``[0, count_limit]``. It over-samples the hard counts
            without changing what each count's scenarios look like.
    """

    workspace: tuple[float, float, float, float] = (-6.0, 10.0, -6.0, 10.0)
    travel: tuple[float, float] = (4.0, 10.0)
    radius: tuple[float, float] = (0.3, 0.8)
    n_obstacles: int | None = None
    max_count: int | None = None
    margin: float = 0.3
    config: TaskConfig = field(default_factory=TaskConfig)
    heading_change: tuple[float, float] | None = None
    count_weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        x_min, x_max, y_min, y_max = self.workspace
        span = min(x_max - x_min, y_max - y_min)
        if span <= 2 * self.config.payload_length:
            raise ValueError(f"workspace must be wider than 2·payload_length in both axes, got {self.workspace}")
        if not 0 < self.travel[0] <= self.travel[1]:
            raise ValueError(f"travel must satisfy 0 < min <= max, got {self.travel}")
        if not 0 < self.radius[0] <= self.radius[1]:
            raise ValueError(f"radius must satisfy 0 < min <= max, got {self.radius}")
        if self.max_count is not None and not 0 <= self.max_count <= self.config.max_obstacles:
            raise ValueError(
                f"max_count must be in [0, max_obstacles={self.config.max_obstacles}] or None, got {self.max_count}"
            )
        if self.n_obstacles is not None and not 0 <= self.n_obstacles <= self.config.max_obstacles:
            raise ValueError(
                f"n_obstacles must be in [0, max_obstacles={self.config.max_obstacles}], got {self.n_obstacles}"
            )
        if self.margin < 0:
            raise ValueError(f"margin must be in [0, inf), got {self.margin}")
        if self.heading_change is not None and not (
            len(self.heading_change) == 2 and 0 <= self.heading_change[0] <= self.heading_change[1] <= math.pi
        ):
            raise ValueError(f"heading_change must satisfy 0 <= min <= max <= pi (radians) or be None, got "
                             f"{self.heading_change!r}")  # fmt: skip
        if self.count_weights is not None:
            self._check_count_weights(self.count_weights)

    def _check_count_weights(self, weights: tuple[float, ...]) -> None:
        K = self.config.max_obstacles
        if not 1 <= len(weights) <= K + 1:
            raise ValueError(f"count_weights must have 1 to max_obstacles + 1 = {K + 1} entries, got {weights!r}")
        if not all(isinstance(w, int | float) and math.isfinite(w) and w >= 0 for w in weights):
            raise ValueError(f"count_weights: every weight must be in [0, inf), got {weights!r}")
        if sum(weights[: self.count_limit + 1]) <= 0:
            raise ValueError(
                f"count_weights: the weights of the counts 0 to count_limit={self.count_limit} must not all be 0, "
                f"got {weights!r}"
            )

    def goal_heading(self, start: Any, uniform: Any) -> Any:
        """The goal heading [rad] from the start heading and a draw of ``U(−π, π)`` (arrays or floats).

        Without :attr:`heading_change` it is the draw itself. With it, the draw's position in its interval picks
        the sign (lower or upper half) and, stretched over that half, the size of the change, so that one
        uniform draw serves both and the sampler's random stream is the same either way.
        """
        if self.heading_change is None:
            return uniform
        low, high = self.heading_change
        u = (np.asarray(uniform) + math.pi) / (2 * math.pi)
        size = low + (high - low) * ((2 * u) % 1.0)
        return start + np.where(u < 0.5, -size, size)

    @property
    def count_limit(self) -> int:
        """The largest random obstacle count: ``max_count``, or ``config.max_obstacles``."""
        return self.config.max_obstacles if self.max_count is None else self.max_count

    def count_probabilities(self) -> np.ndarray:
        """``(count_limit + 1,)`` probabilities of the random obstacle counts ``0 … count_limit``."""
        n = self.count_limit + 1
        if self.count_weights is None:
            return np.full(n, 1.0 / n)
        weights = np.zeros(n)
        head = self.count_weights[:n]
        weights[: len(head)] = head
        return weights / weights.sum()

    def draw_counts(self, rng: np.random.Generator, n: int | None = None) -> Any:
        """Random obstacle counts: one ``int`` (``n=None``) or an ``(n,)`` array, from ``rng``.

        Uniform counts draw with ``rng.integers``, so a sampler without :attr:`count_weights` gives the same
        stream as before weights existed.
        """
        if self.count_weights is None:
            counts = rng.integers(0, self.count_limit + 1, n)
        else:
            counts = rng.choice(self.count_limit + 1, size=n, p=self.count_probabilities())
        return int(counts) if n is None else counts

    def __call__(self, rng: np.random.Generator) -> Scenario:
        """Sample one scenario (see :func:`random_scenario`)."""
        return random_scenario(rng, sampler=self)


def _inside(points: np.ndarray, workspace: tuple[float, float, float, float]) -> bool:
    x_min, x_max, y_min, y_max = workspace
    return bool(
        np.all((points[:, 0] >= x_min) & (points[:, 0] <= x_max) & (points[:, 1] >= y_min) & (points[:, 1] <= y_max))
    )


def _sample_poses(rng: np.random.Generator, s: ScenarioSampler) -> tuple[np.ndarray, float, np.ndarray, float]:
    d = s.config.payload_length
    x_min, x_max, y_min, y_max = s.workspace
    while True:
        human = rng.uniform([x_min, y_min], [x_max, y_max])
        heading0 = rng.uniform(-math.pi, math.pi)
        robot = human + d * np.array([math.cos(heading0), math.sin(heading0)])
        direction = rng.uniform(-math.pi, math.pi)
        target = human + rng.uniform(*s.travel) * np.array([math.cos(direction), math.sin(direction)])
        heading_f = float(s.goal_heading(heading0, rng.uniform(-math.pi, math.pi)))
        robot_f = target + d * np.array([math.cos(heading_f), math.sin(heading_f)])
        if _inside(np.stack([human, robot, target, robot_f]), s.workspace):
            return human, heading0, target, heading_f


def _sample_obstacles(rng: np.random.Generator, s: ScenarioSampler, poses: np.ndarray, count: int) -> np.ndarray:
    """Place discs near the payload's straight-line route, each clear of both poses by ``margin``."""
    obstacles = np.zeros((count, 3))
    start_mid = 0.5 * (poses[0] + poses[1])
    goal_mid = 0.5 * (poses[2] + poses[3])
    for j in range(count):
        while True:
            along = rng.uniform(0.2, 0.8)
            centre = start_mid + along * (goal_mid - start_mid) + rng.normal(0.0, 1.0, 2)
            radius = rng.uniform(*s.radius)
            clear = [float(dynamics.segment_clearance(poses[i], poses[i + 1], centre, radius)) for i in (0, 2)]
            if min(clear) >= s.margin:
                obstacles[j] = (centre[0], centre[1], radius)
                break
    return obstacles


def random_scenario(
    rng: np.random.Generator,
    n_obstacles: int | None = None,
    *,
    sampler: ScenarioSampler | None = None,
) -> Scenario:
    """Sample a scenario that is feasible at the start and at the goal.

    Both players start at rest on the band (distance exactly ``d``); both targets and both starts lie in the
    workspace; the human travels a distance in ``sampler.travel``; and the payload at the start and the goal
    pose clears every obstacle by at least ``sampler.margin``. Obstacles are placed near the straight route so
    that they matter. Everything is drawn from ``rng``, so the same generator state gives the same scenario.

    Args:
        rng: The only source of randomness.
        n_obstacles: Obstacle count; overrides ``sampler.n_obstacles``; ``None`` draws it from
            ``sampler.count_weights`` (uniform in ``[0, count_limit]`` by default).
        sampler: The distribution; defaults to :class:`ScenarioSampler()`.
    """
    s = sampler or ScenarioSampler()
    count = n_obstacles if n_obstacles is not None else s.n_obstacles
    if count is None:
        count = s.draw_counts(rng)
    if not 0 <= count <= s.config.max_obstacles:
        raise ValueError(f"n_obstacles must be in [0, {s.config.max_obstacles}], got {count}")
    human, heading0, target, heading_f = _sample_poses(rng, s)
    d = s.config.payload_length
    robot = human + d * np.array([math.cos(heading0), math.sin(heading0)])
    robot_f = target + d * np.array([math.cos(heading_f), math.sin(heading_f)])
    obstacles = _sample_obstacles(rng, s, np.stack([human, robot, target, robot_f]), count)
    scenario = Scenario(
        human_start=np.r_[human, 0.0, 0.0],
        robot_start=np.r_[robot, 0.0, 0.0],
        human_target=target,
        final_heading=heading_f,
        obstacles=obstacles,
        name="random",
    )
    scenario.validate(s.config)
    return scenario
