"""Scenarios: initial states, targets and obstacles of one episode (docs/formulation.md §4).

A :class:`Scenario` is a frozen value. It knows the human target and the final payload heading; the robot
target follows from them and the payload length. :func:`paper_scenario` gives the paper's three scenarios
and :func:`random_scenario` samples feasible ones from an explicit ``np.random.Generator``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hrc_env import dynamics
from hrc_env.config import TaskConfig, check_finite

PAPER_OBSTACLE = (0.0, 4.0, 0.5)
"""The obstacle of paper scenarios 2 and 3 (centre x, centre y, radius) [m], from the authors' code."""


def _vector(name: str, value: Any, length: int) -> np.ndarray:
    array = np.array(value, dtype=float).reshape(-1)
    if array.shape != (length,):
        raise ValueError(f"{name} must have {length} entries, got shape {np.shape(value)}")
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
        check_finite("final_heading", float(self.final_heading))
        object.__setattr__(self, "final_heading", float(self.final_heading))
        obstacles = (
            np.array(self.obstacles, dtype=float).reshape(-1, 3) if np.size(self.obstacles) else np.zeros((0, 3))
        )
        if not np.all(np.isfinite(obstacles)):
            raise ValueError("obstacles must be finite")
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
        n_obstacles: Fixed obstacle count, or ``None`` for uniform in ``[0, config.max_obstacles]``.
        margin: Least clearance of the payload from every obstacle at the start and goal poses [m].
        config: The task configuration scenarios are checked against.
    """

    workspace: tuple[float, float, float, float] = (-6.0, 10.0, -6.0, 10.0)
    travel: tuple[float, float] = (4.0, 10.0)
    radius: tuple[float, float] = (0.3, 0.8)
    n_obstacles: int | None = None
    margin: float = 0.3
    config: TaskConfig = field(default_factory=TaskConfig)

    def __post_init__(self) -> None:
        x_min, x_max, y_min, y_max = self.workspace
        span = min(x_max - x_min, y_max - y_min)
        if span <= 2 * self.config.payload_length:
            raise ValueError(f"workspace must be wider than 2·payload_length in both axes, got {self.workspace}")
        if not 0 < self.travel[0] <= self.travel[1]:
            raise ValueError(f"travel must satisfy 0 < min <= max, got {self.travel}")
        if not 0 < self.radius[0] <= self.radius[1]:
            raise ValueError(f"radius must satisfy 0 < min <= max, got {self.radius}")
        if self.n_obstacles is not None and not 0 <= self.n_obstacles <= self.config.max_obstacles:
            raise ValueError(
                f"n_obstacles must be in [0, max_obstacles={self.config.max_obstacles}], got {self.n_obstacles}"
            )
        if self.margin < 0:
            raise ValueError(f"margin must be in [0, inf), got {self.margin}")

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
        heading_f = rng.uniform(-math.pi, math.pi)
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
        n_obstacles: Obstacle count; overrides ``sampler.n_obstacles``; ``None`` draws it uniformly in
            ``[0, K]``.
        sampler: The distribution; defaults to :class:`ScenarioSampler()`.
    """
    s = sampler or ScenarioSampler()
    count = n_obstacles if n_obstacles is not None else s.n_obstacles
    if count is None:
        count = int(rng.integers(0, s.config.max_obstacles + 1))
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


# --------------------------------------------------------------------------------------------- batched sampling
ROUNDS = 64
"""Rejection rounds of :func:`sample_scenarios` before it gives up (each round oversamples every pending row)."""


@dataclass(frozen=True, eq=False)
class ScenarioBatch:
    """``n`` scenarios as arrays (what the vector environments load; :meth:`scenario` gives one back).

    Attributes:
        x0: ``(n, 2, 4)`` initial states ``(px, py, vx, vy)``, rows human, robot [m, m/s].
        human_target: ``(n, 2)`` human targets [m].
        final_heading: ``(n,)`` payload headings at the goal [rad].
        targets: ``(n, 2, 2)`` both targets [m] (the robot's from the heading and d).
        obstacles: ``(n, K, 3)`` discs ``(cx, cy, r)`` [m]; the slots past ``n_obstacles`` are zero.
        n_obstacles: ``(n,)`` obstacle counts.
    """

    x0: np.ndarray
    human_target: np.ndarray
    final_heading: np.ndarray
    targets: np.ndarray
    obstacles: np.ndarray
    n_obstacles: np.ndarray

    def __len__(self) -> int:
        return int(self.x0.shape[0])

    def scenario(self, i: int) -> Scenario:
        """Scenario ``i`` as a :class:`Scenario` value."""
        return Scenario(
            human_start=self.x0[i, 0],
            robot_start=self.x0[i, 1],
            human_target=self.human_target[i],
            final_heading=float(self.final_heading[i]),
            obstacles=self.obstacles[i, : int(self.n_obstacles[i])],
            name="random",
        )

    def rows(self, start: int, stop: int) -> ScenarioBatch:
        """Scenarios ``start`` to ``stop − 1`` (views, not copies)."""
        return ScenarioBatch(
            self.x0[start:stop],
            self.human_target[start:stop],
            self.final_heading[start:stop],
            self.targets[start:stop],
            self.obstacles[start:stop],
            self.n_obstacles[start:stop],
        )

    @classmethod
    def repeat(cls, scenario: Scenario, n: int, config: TaskConfig) -> ScenarioBatch:
        """``n`` copies of one scenario, validated against ``config`` (its obstacles padded to K slots)."""
        scenario.validate(config)
        obstacles = np.zeros((n, config.max_obstacles, 3))
        obstacles[:, : scenario.n_obstacles] = scenario.obstacles
        return cls(
            x0=np.broadcast_to(scenario.initial_state(), (n, 2, 4)).copy(),
            human_target=np.broadcast_to(scenario.human_target, (n, 2)).copy(),
            final_heading=np.full(n, scenario.final_heading),
            targets=np.broadcast_to(scenario.targets(config.payload_length), (n, 2, 2)).copy(),
            obstacles=obstacles,
            n_obstacles=np.full(n, scenario.n_obstacles),
        )


def _first_valid(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of a ``(m, R)`` mask with a valid candidate, and the index of their first one."""
    return np.asarray(valid.any(axis=1)), np.asarray(valid.argmax(axis=1))


def _inside_all(workspace: tuple[float, float, float, float], *points: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    x_min, x_max, y_min, y_max = workspace
    inside = np.ones(points[0][0].shape, dtype=bool)
    for x, y in points:
        inside &= (x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)
    return inside


def _poses(draws: np.ndarray, d: float) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Human start, robot start, human target and robot target (x, y arrays) of pose draws ``(..., 6)``."""
    hx, hy = draws[..., 0], draws[..., 1]
    rx, ry = hx + d * np.cos(draws[..., 2]), hy + d * np.sin(draws[..., 2])
    tx, ty = hx + draws[..., 4] * np.cos(draws[..., 3]), hy + draws[..., 4] * np.sin(draws[..., 3])
    fx, fy = tx + d * np.cos(draws[..., 5]), ty + d * np.sin(draws[..., 5])
    return (hx, hy), (rx, ry), (tx, ty), (fx, fy)


def _sample_pose_batch(rng: np.random.Generator, s: ScenarioSampler, n: int, oversample: int) -> np.ndarray:
    """``(n, 6)`` accepted pose draws: human x, y, start heading, travel direction, travel, goal heading."""
    x_min, x_max, y_min, y_max = s.workspace
    low = np.array([x_min, y_min, -math.pi, -math.pi, s.travel[0], -math.pi])
    span = np.array([x_max, y_max, math.pi, math.pi, s.travel[1], math.pi]) - low
    out = np.empty((n, 6))
    pending = np.arange(n)
    for _ in range(ROUNDS):
        draws = low + span * rng.random((pending.size, oversample, 6))
        found, first = _first_valid(_inside_all(s.workspace, *_poses(draws, s.config.payload_length)))
        rows = np.flatnonzero(found)
        out[pending[rows]] = draws[rows, first[rows]]
        pending = pending[~found]
        if pending.size == 0:
            return out
    raise RuntimeError(f"sample_scenarios: no feasible poses for this sampler after {ROUNDS} rounds")


def _sample_obstacle_batch(
    rng: np.random.Generator,
    s: ScenarioSampler,
    poses: tuple[tuple[np.ndarray, np.ndarray], ...],
    counts: np.ndarray,
    oversample: int,
) -> np.ndarray:
    """``(n, K, 3)`` discs near each straight route, each clear of both poses by ``margin`` (zero past the count)."""
    n, K = counts.shape[0], s.config.max_obstacles
    obstacles = np.zeros((n, K, 3))
    rows, slots = np.nonzero(np.arange(K) < counts[:, None])
    (hx, hy), (rx, ry), (tx, ty), (fx, fy) = poses
    sx, sy = 0.5 * (hx + rx), 0.5 * (hy + ry)
    gx, gy = 0.5 * (tx + fx) - sx, 0.5 * (ty + fy) - sy
    r_low, r_span = s.radius[0], s.radius[1] - s.radius[0]
    for _ in range(ROUNDS):
        if rows.size == 0:
            return obstacles
        uniform = rng.random((2, rows.size, oversample))
        noise = rng.normal(0.0, 1.0, (2, rows.size, oversample))
        along = 0.2 + 0.6 * uniform[0]
        c = np.array(rows)[:, None]
        cx, cy = sx[c] + along * gx[c] + noise[0], sy[c] + along * gy[c] + noise[1]
        radius = r_low + r_span * uniform[1]
        start = dynamics.segment_clearance((hx[c], hy[c]), (rx[c], ry[c]), (cx, cy), radius)
        goal = dynamics.segment_clearance((tx[c], ty[c]), (fx[c], fy[c]), (cx, cy), radius)
        found, first = _first_valid(np.minimum(start, goal) >= s.margin)
        hit = np.flatnonzero(found)
        pick = first[hit]
        obstacles[rows[hit], slots[hit]] = np.column_stack([cx[hit, pick], cy[hit, pick], radius[hit, pick]])
        rows, slots = rows[~found], slots[~found]
    raise RuntimeError(f"sample_scenarios: no obstacle placement satisfies margin={s.margin} after {ROUNDS} rounds")


@functools.cache
def _default_sampler() -> ScenarioSampler:
    """``ScenarioSampler()``, built once: building its default TaskConfig costs more than sampling a scenario."""
    return ScenarioSampler()


def sample_scenarios(
    rng: np.random.Generator, n: int, sampler: ScenarioSampler | None = None, *, oversample: int = 4
) -> ScenarioBatch:
    """Sample ``n`` scenarios from the distribution of :func:`random_scenario`, vectorized over the batch.

    Rejection sampling over arrays: each round draws ``oversample`` candidates for every pending scenario (or
    obstacle slot) at once, keeps the first valid one per row and redraws the rest. The accepted draws follow
    the same distribution as :func:`random_scenario` (count, then poses, then each obstacle independently given
    the poses), from a different stream of ``rng``.

    Args:
        rng: The only source of randomness.
        n: Number of scenarios.
        sampler: The distribution; defaults to :class:`ScenarioSampler()`.
        oversample: Candidates per pending row and round.

    Raises:
        ValueError: ``n`` or ``oversample`` below 1, or a scenario outside ``config.workspace_bound``.
        RuntimeError: a row found no valid candidate in :data:`ROUNDS` rounds (an infeasible sampler).
    """
    if n < 1 or oversample < 1:
        raise ValueError(f"n and oversample must be integers in [1, inf), got n={n!r}, oversample={oversample!r}")
    s = sampler if sampler is not None else _default_sampler()
    cfg = s.config
    fixed = s.n_obstacles
    counts = rng.integers(0, cfg.max_obstacles + 1, n) if fixed is None else np.full(n, fixed)
    draws = _sample_pose_batch(rng, s, n, oversample)
    poses = _poses(draws, cfg.payload_length)
    obstacles = _sample_obstacle_batch(rng, s, poses, counts, oversample)
    corners = np.array(poses).reshape(8, n)
    bound = cfg.workspace_bound
    if np.abs(corners).max() > bound or np.abs(obstacles).max(initial=0.0) > bound:
        raise ValueError(
            f"scenario: positions, targets and obstacles must lie in [-{bound}, {bound}] m (config.workspace_bound)"
        )
    x0 = np.zeros((n, 2, 4))
    x0[:, :, 0:2] = corners[0:4].T.reshape(n, 2, 2)
    targets = corners[4:8].T.reshape(n, 2, 2)
    return ScenarioBatch(
        x0=x0,
        human_target=targets[:, 0].copy(),
        final_heading=draws[:, 5].copy(),
        targets=targets,
        obstacles=obstacles,
        n_obstacles=counts,
    )


class SampledScenario(Scenario):
    """Scenario ``i`` of a :class:`ScenarioBatch`, a view on its arrays that the sampler has already checked.

    It is a :class:`Scenario` in every respect, built without copying or re-validating: :meth:`validate` only
    re-checks against a configuration other than the one the batch was sampled for.
    """

    _x0: np.ndarray
    _targets: np.ndarray
    _config: TaskConfig

    def __init__(self, batch: ScenarioBatch, i: int, config: TaskConfig) -> None:
        x0 = batch.x0[i]
        self.__dict__.update(  # the frozen dataclass forbids setattr; its fields live in __dict__
            human_start=x0[0],
            robot_start=x0[1],
            human_target=batch.human_target[i],
            final_heading=float(batch.final_heading[i]),
            obstacles=batch.obstacles[i, : int(batch.n_obstacles[i])],
            name="random",
            _x0=x0,
            _targets=batch.targets[i],
            _config=config,
        )

    def initial_state(self) -> np.ndarray:
        """Both initial states as a ``(2, 4)`` array (a view on the batch)."""
        return self._x0

    def targets(self, payload_length: float) -> np.ndarray:
        """Both targets (the batch's, computed for its config's payload length)."""
        if payload_length != self._config.payload_length:
            return super().targets(payload_length)
        return self._targets

    def validate(self, config: TaskConfig) -> None:
        """Nothing to do for the sampler's own config; a full check against any other."""
        if config is not self._config and config != self._config:
            super().validate(config)


class ScenarioPool:
    """Scenarios of :func:`sample_scenarios` drawn a block at a time and handed out in order.

    Sampling many scenarios per call spreads numpy's per-call cost over the block: the single v1 environments
    take one scenario per reset (``pool(rng)``), the vector environments the ``n`` they restart
    (``pool.take(rng, n)``). Blocks are drawn from the generator the pool is called with; a call with another
    generator (a reseeded env) discards the rest of the block, so a seed fixes the sequence of scenarios. The
    first block after a new generator holds ``first_block`` scenarios and each next one four times as many, up
    to ``block``: an env reseeded at every episode samples little it throws away, a long run samples in bulk.

    Args:
        sampler: The distribution.
        block: Largest number of scenarios per call of :func:`sample_scenarios`.
        first_block: Scenarios in the first block after a new generator (at most ``block``).
    """

    def __init__(self, sampler: ScenarioSampler, block: int = 1024, first_block: int = 4) -> None:
        for name, value in (("block", block), ("first_block", first_block)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer in [1, inf), got {value!r}")
        self.sampler, self.block, self.first_block = sampler, int(block), min(int(first_block), int(block))
        self._rng: np.random.Generator | None = None
        self._batch: ScenarioBatch | None = None
        self._next = 0
        self._size = self.first_block

    def _advance(self, rng: np.random.Generator, n: int) -> tuple[ScenarioBatch, int]:
        """The block holding the next ``n`` scenarios and the first one's row (a new block when needed)."""
        if rng is not self._rng:
            self._rng, self._batch, self._size = rng, None, self.first_block  # holding rng keeps its id unique
        if self._batch is None or self._next + n > len(self._batch):
            self._batch = sample_scenarios(rng, max(self._size, n), self.sampler)
            self._next = 0
            self._size = min(4 * self._size, self.block)
        self._next += n
        return self._batch, self._next - n

    def take(self, rng: np.random.Generator, n: int) -> ScenarioBatch:
        """The next ``n`` scenarios (a new block from ``rng`` when the current one is short or ``rng`` changed)."""
        batch, start = self._advance(rng, n)
        return batch.rows(start, start + n)

    def __call__(self, rng: np.random.Generator) -> Scenario:
        """The next scenario, as a :class:`SampledScenario`."""
        batch, row = self._advance(rng, 1)
        return SampledScenario(batch, row, self.sampler.config)
