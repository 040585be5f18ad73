"""Batched scenario sampling: many scenarios of :func:`~hrc_env.scenarios.random_scenario`'s distribution at once.

:func:`sample_scenarios` rejection-samples over arrays and returns a :class:`ScenarioBatch`; the vector
environments load such batches directly, and :class:`ScenarioPool` hands them out a block at a time so that
the single v1 environments sample with the same function at a fraction of a scenario's cost.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from hrc_env import dynamics
from hrc_env.config import TaskConfig
from hrc_env.scenarios import Scenario, ScenarioSampler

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
    """Human start, robot start, human target and robot target (x, y arrays) of pose draws ``(6, ...)``."""
    hx, hy, heading, direction, travel, goal_heading = draws
    rx, ry = hx + d * np.cos(heading), hy + d * np.sin(heading)
    tx, ty = hx + travel * np.cos(direction), hy + travel * np.sin(direction)
    fx, fy = tx + d * np.cos(goal_heading), ty + d * np.sin(goal_heading)
    return (hx, hy), (rx, ry), (tx, ty), (fx, fy)


def _sample_pose_batch(rng: np.random.Generator, s: ScenarioSampler, n: int, oversample: int) -> np.ndarray:
    """``(6, n)`` accepted pose draws: human x, y, start heading, travel direction, travel, goal heading."""
    x_min, x_max, y_min, y_max = s.workspace
    low = np.array([x_min, y_min, -math.pi, -math.pi, s.travel[0], -math.pi]).reshape(6, 1, 1)
    span = np.array([x_max, y_max, math.pi, math.pi, s.travel[1], math.pi]).reshape(6, 1, 1) - low
    out = np.empty((6, n))
    pending = np.arange(n)
    for _ in range(ROUNDS):
        draws = low + span * rng.random((6, pending.size, oversample))  # one contiguous block per quantity
        draws[5] = s.goal_heading(draws[2], draws[5])
        found, first = _first_valid(_inside_all(s.workspace, *_poses(draws, s.config.payload_length)))
        rows = np.flatnonzero(found)
        out[:, pending[rows]] = draws[:, rows, first[rows]]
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
    rng: np.random.Generator, n: int, sampler: ScenarioSampler | None = None, *, oversample: int = 2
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
    counts = s.draw_counts(rng, n) if fixed is None else np.full(n, fixed)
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
        final_heading=draws[5].copy(),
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
