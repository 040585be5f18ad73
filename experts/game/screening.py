r"""Obstacle screening: the obstacles no plan of the horizon can reach, and the smaller game without them.

**Reach.** Player ``i`` starts at ``x_i(0)`` with the measured velocity ``v_i(0)``; its plan keeps
``‖v_i(k)‖ ≤ v_max,i`` for ``k = 1..N`` (its speed disc) and follows the exact double integrator, so
``x_i(k+1) − x_i(k) = dt·(v_i(k) + v_i(k+1))/2``. Hence every feasible plan stays in the disc

    ‖x_i(k) − x_i(0)‖ ≤ R_i = dt·(‖v_i(0)‖ + v_max,i)/2 + (N − 1)·dt·v_max,i,     k = 1..N,

whatever its accelerations, band slack and the other player do. An obstacle row of sample ``c`` is
``‖c·x_1(k) + (1−c)·x_2(k) − p‖² − r² ≥ 0``; the sample point lies in the disc of centre
``q(c) = c·x_1(0) + (1−c)·x_2(0)`` and radius ``ρ(c) = c·R_1 + (1−c)·R_2``. So an obstacle with

    ‖p − q(c)‖ − ρ(c) > r    for every sample c

satisfies all its rows strictly at every feasible point of the horizon: its multipliers are 0 at every
solution, and the solutions of the game are exactly those of the game without it (its rows are inactive, so
they change neither a player's stationarity nor its critical cone, hence nor the second-order check).
:func:`relevant_obstacles` keeps the others, with a margin.

**The smaller game.** :func:`experts.game.solve_game` solves the game of the kept obstacles (a structure with
fewer slots, :func:`restrict` and :func:`restrict_parameters`) and embeds its solution back in the caller's
layout (:func:`embed`, zero multipliers for the dropped obstacles). Before it does, :func:`certified` checks the
dropped rows at the returned plan: the exactness does not rest on the bound alone. Padded slots (mask 0) are
dropped the same way, so a caller that pads ``max_obstacles`` to share one layout solves the game of the
obstacles it has.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from hrc_env import dynamics

SCREEN_MARGIN = 0.05
"""Clearance [m] beyond the reach bound below which an obstacle is kept (:func:`relevant_obstacles`)."""

_OBSTACLE_BLOCKS = {"obstacle": 0, "t": 0}
"""The blocks of ``z`` indexed by obstacle slot along their first axis (``t`` only in a soft structure)."""


def reach_radii(x0: np.ndarray, dt: float, v_max: np.ndarray, horizon: int) -> np.ndarray:
    """``R_i`` of the module docstring: how far each player's feasible plan can get from ``x_i(0)`` [m].

    Args:
        x0: ``(2, 4)`` states ``px, py, vx, vy`` [m, m/s].
        dt: Sampling period [s].
        v_max: ``(2,)`` speed limits [m/s].
        horizon: ``N``.

    Returns:
        ``(2,)`` radii.
    """
    v_max = np.asarray(v_max, dtype=float)
    return dt * (np.hypot(x0[:, 2], x0[:, 3]) + v_max) / 2 + (horizon - 1) * dt * v_max


def relevant_obstacles(
    x0: np.ndarray,
    obstacles: np.ndarray,
    dt: float,
    v_max: np.ndarray,
    horizon: int,
    segment_samples: int,
    margin: float = SCREEN_MARGIN,
) -> np.ndarray:
    """Which obstacles some feasible plan of the horizon could bring within ``margin`` of the payload.

    Args:
        x0: ``(2, 4)`` states [m, m/s].
        obstacles: ``(M, 3)`` discs ``cx, cy, r`` [m].
        dt: Sampling period [s].
        v_max: ``(2,)`` speed limits [m/s].
        horizon: ``N``.
        segment_samples: ``n_p`` (the rows sample ``c ∈ {0, 1/n_p, …, 1}``).
        margin: Extra clearance [m] ≥ 0.

    Returns:
        ``(M,)`` booleans; ``False`` only for obstacles whose rows hold strictly at every feasible point.
    """
    radii = reach_radii(x0, dt, v_max, horizon)
    c = _coefficients(segment_samples)
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    # ‖p − q(c)‖ − ρ(c) for every obstacle (rows) and sample (columns)
    dx = obstacles[:, :1] - (c * x0[0, 0] + (1 - c) * x0[1, 0])
    dy = obstacles[:, 1:2] - (c * x0[0, 1] + (1 - c) * x0[1, 1])
    gap = np.sqrt(dx * dx + dy * dy) - (c * radii[0] + (1 - c) * radii[1])
    return gap.min(axis=1, initial=np.inf) <= obstacles[:, 2] + margin


@functools.lru_cache(maxsize=16)
def _coefficients(segment_samples: int) -> np.ndarray:
    c = dynamics.segment_parameters(segment_samples)
    c.setflags(write=False)
    return c


def certified(positions: np.ndarray, obstacles: np.ndarray, segment_samples: int) -> bool:
    """Whether every sampled row of ``obstacles`` holds strictly at ``k = 1..N`` of a plan.

    Args:
        positions: ``(2, N+1, 2)`` positions of a solution, ``k = 0`` included [m].
        obstacles: ``(D, 3)`` the dropped discs [m].
        segment_samples: ``n_p``.
    """
    if len(obstacles) == 0:
        return True
    x1, x2 = positions[0, 1:, None, :], positions[1, 1:, None, :]  # (N, 1, 2)
    rows = dynamics.sampled_clearance(x1, x2, obstacles[None, :, :2], obstacles[None, :, 2], segment_samples)
    return bool(np.all(rows > 0.0))


def restrict(z: np.ndarray, source: Any, target: Any, keep: np.ndarray) -> np.ndarray:
    """``z`` of ``source`` in the layout of ``target``, the game of the obstacle slots ``keep`` only.

    Args:
        z: An MCP vector of ``source`` (a :class:`~experts.game.structure.GameStructure`).
        source: Its structure.
        target: A structure of the same ``(N, n_p, soft)`` with ``len(keep)`` slots.
        keep: Slot indices of ``source``, in the order of ``target``'s slots.
    """
    return np.asarray(z, dtype=float)[_z_index(source, target, tuple(int(j) for j in keep))]


def embed(z: np.ndarray, source: Any, target: Any, keep: np.ndarray) -> np.ndarray:
    """The inverse of :func:`restrict`: ``z`` of the smaller ``source`` in ``target``'s layout.

    The slots of ``target`` not in ``keep`` get zero multipliers (and zero slack).
    """
    out = np.zeros(target.n)
    out[_z_index(target, source, tuple(int(j) for j in keep))] = z
    return out


def restrict_parameters(p: np.ndarray, source: Any, target: Any, keep: np.ndarray) -> np.ndarray:
    """``p`` of ``source`` for ``target``, the game of the obstacle slots ``keep``.

    The obstacles, the mask and the obstacle rows of the weights ``w_1, w_2`` are those of the kept slots;
    everything else is copied.
    """
    return np.asarray(p, dtype=float)[_p_index(source, target, tuple(int(j) for j in keep))]


@functools.lru_cache(maxsize=256)
def _z_index(source: Any, target: Any, keep: tuple[int, ...]) -> np.ndarray:
    """The indices of ``source``'s ``z`` that make up ``target``'s (``restrict(z) = z[index]``)."""
    parts = []
    for name in target.z_layout.offsets:
        index = source.z_layout.index(name)
        parts.append((index[list(keep)] if name in _OBSTACLE_BLOCKS else index).ravel())
    return np.concatenate(parts)


@functools.lru_cache(maxsize=256)
def _p_index(source: Any, target: Any, keep: tuple[int, ...]) -> np.ndarray:
    """The indices of ``source``'s ``p`` that make up ``target``'s."""
    N, samples = source.horizon, source.segment_samples + 1
    parts = []
    for name in target.p_layout.offsets:
        index = source.p_layout.index(name)
        if name in ("obstacles", "mask"):
            index = index[list(keep)]
        elif name in ("w1", "w2"):
            rows = index[2 * N :].reshape(source.n_obstacles, N * samples)
            index = np.r_[index[: 2 * N], rows[list(keep)].ravel()]
        parts.append(np.ravel(index))
    return np.concatenate(parts)
