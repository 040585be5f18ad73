"""Observation and global-state layouts: encoding, decoding and their Gymnasium spaces.

Per-agent observation (float32, ``16 + 4K`` entries, K = ``config.max_obstacles``). "Own" is the observing
agent, "partner" the other one; every relative entry is measured from the *own* position.

=========== =============================================== ======== ===================================
index       meaning                                         unit     bounds
=========== =============================================== ======== ===================================
0, 1        own position x, y                               m        ±R
2, 3        own velocity x, y                               m/s      ±v_max(own)
4, 5        partner position − own position                 m        ±2R
6, 7        partner velocity − own velocity                 m/s      ±(v_max,1 + v_max,2)
8, 9        own target − own position                       m        ±(B + R)
10, 11      partner target − own position                   m        ±(B + R)
12          payload distance error ‖x_1 − x_2‖ − d          m        [−d, 2R]
13 + 4j     obstacle j centre x − own x (nearest first)     m        ±(B + R)
14 + 4j     obstacle j centre y − own y                     m        ±(B + R)
15 + 4j     obstacle j radius (0 if absent)                 m        [0, B]
16 + 4j     obstacle j present (1) or absent (0)            –        [0, 1]
13 + 4K     α, band responsibility weight                   –        [0, 1]
14 + 4K     β, obstacle responsibility weight               –        [0, 1]
15 + 4K     fraction of the episode T_f left                –        [0, 1]
=========== =============================================== ======== ===================================

B is ``config.workspace_bound`` and R = ``config.reach`` (B plus the farthest a player can travel in T_f).
Obstacles are sorted by the distance of their edge from the own position, absent slots last.

Global state (float32, ``15 + 4K``): human position, velocity; robot position, velocity; human target; robot
target (all absolute, m and m/s); then K obstacle slots ``(cx, cy, r, present)`` in scenario order; α; β; the
fraction of the episode left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from hrc_env.config import TaskConfig

# Named slices of the per-agent observation (the table above); every module that reads an observation uses them.
OWN_POSITION = slice(0, 2)
"""Own position x, y [m]."""
OWN_VELOCITY = slice(2, 4)
"""Own velocity x, y [m/s]."""
PARTNER_POSITION = slice(4, 6)
"""Partner position − own position [m]."""
PARTNER_VELOCITY = slice(6, 8)
"""Partner velocity − own velocity [m/s]."""
OWN_TARGET = slice(8, 10)
"""Own target − own position [m]."""
PARTNER_TARGET = slice(10, 12)
"""Partner target − own position [m]."""
DISTANCE_ERROR = 12
"""Payload distance error ``‖x_1 − x_2‖ − d`` [m]."""
N_FIXED = 13
"""Entries before the obstacle block; the block starts here."""
OBSTACLE_FIELDS = 4
"""Entries per obstacle slot: relative centre x, y [m], radius [m], presence flag."""
ALPHA, BETA, TIME_LEFT = -3, -2, -1
"""Indices (from the end) of α, β and the fraction of the episode left."""


def obstacle_block(max_obstacles: int) -> slice:
    """The slice of all ``K`` obstacle slots (``4K`` entries, nearest first)."""
    return slice(N_FIXED, N_FIXED + OBSTACLE_FIELDS * max_obstacles)


def obstacle_count(obs_dim: int) -> int:
    """The number of obstacle slots K of an observation of length ``obs_dim = 16 + 4K``.

    Raises:
        ValueError: ``obs_dim`` is not of that form.
    """
    K, rest = divmod(int(obs_dim) - N_FIXED - 3, OBSTACLE_FIELDS)
    if rest or K < 0:
        raise ValueError(f"obs_dim must be 16 + 4K for an integer K >= 0, got {obs_dim!r}")
    return K


def observation_size(max_obstacles: int) -> int:
    """Length of a per-agent observation, ``16 + 4K``."""
    return N_FIXED + 4 * max_obstacles + 3


def state_size(max_obstacles: int) -> int:
    """Length of the global state, ``15 + 4K``."""
    return 12 + 4 * max_obstacles + 3


@dataclass(frozen=True)
class Situation:
    """The full physical situation an expert needs, rebuilt from an observation or the state.

    Attributes:
        x0: ``(2, 4)`` states ``(px, py, vx, vy)``, rows human, robot [m, m/s].
        targets: ``(2, 2)`` targets [m].
        obstacles: ``(M, 3)`` present obstacles ``(cx, cy, r)`` [m].
        alpha: Band responsibility weight.
        beta: Obstacle responsibility weight.
        time_left: Fraction of the episode left.
    """

    x0: np.ndarray
    targets: np.ndarray
    obstacles: np.ndarray
    alpha: float
    beta: float
    time_left: float


def observation_space(config: TaskConfig, agent: int) -> spaces.Box:
    """The Box of one agent's observation, with the finite bounds of the module table."""
    K, B, R = config.max_obstacles, config.workspace_bound, config.reach
    v_own, v_sum = config.v_max[agent], sum(config.v_max)
    high = np.empty(observation_size(K))
    high[0:2], high[2:4], high[4:6], high[6:8] = R, v_own, 2 * R, v_sum
    high[8:12] = B + R
    low = -high.copy()
    low[12], high[12] = -config.payload_length, 2 * R
    obstacles = N_FIXED + 4 * np.arange(K)
    for offset in (0, 1):
        low[obstacles + offset], high[obstacles + offset] = -(B + R), B + R
    low[obstacles + 2], high[obstacles + 2] = 0.0, B
    low[obstacles + 3], high[obstacles + 3] = 0.0, 1.0
    low[-3:], high[-3:] = 0.0, 1.0
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def state_space(config: TaskConfig) -> spaces.Box:
    """The Box of the global state."""
    K, B, R = config.max_obstacles, config.workspace_bound, config.reach
    high = np.empty(state_size(K))
    high[0:2], high[2:4], high[4:6], high[6:8] = R, config.v_max[0], R, config.v_max[1]
    high[8:12] = B
    low = -high.copy()
    obstacles = 12 + 4 * np.arange(K)
    low[obstacles], low[obstacles + 1] = -B, -B
    high[obstacles], high[obstacles + 1] = B, B
    low[obstacles + 2], high[obstacles + 2] = 0.0, B
    low[obstacles + 3], high[obstacles + 3] = 0.0, 1.0
    low[-3:], high[-3:] = 0.0, 1.0
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def encode_observations(
    state: tuple[float, ...],
    targets: tuple[float, ...],
    obstacles: list[tuple[float, float, float]],
    max_obstacles: int,
    distance_error: float,
    weights: tuple[float, float, float],
) -> np.ndarray:
    """Both agents' observations as a ``(2, 16 + 4K)`` float32 array (row 0 human, row 1 robot).

    Works on plain floats: one array is allocated per call.

    Args:
        state: ``(px1, py1, vx1, vy1, px2, py2, vx2, vy2)`` [m, m/s].
        targets: ``(x1f, y1f, x2f, y2f)`` [m].
        obstacles: The present obstacles ``(cx, cy, r)`` [m], at most ``max_obstacles``.
        max_obstacles: K, the number of obstacle slots.
        distance_error: ``‖x_1 − x_2‖ − d`` [m].
        weights: ``(α, β, fraction of the episode left)``.
    """
    rows = []
    for own in (0, 4):
        other = 4 - own
        px, py, vx, vy = state[own : own + 4]
        qx, qy, wx, wy = state[other : other + 4]
        tx, ty = targets[own // 2 : own // 2 + 2]
        sx, sy = targets[other // 2 : other // 2 + 2]
        row = [
            px,
            py,
            vx,
            vy,
            qx - px,
            qy - py,
            wx - vx,
            wy - vy,
            tx - px,
            ty - py,
            sx - px,
            sy - py,
            distance_error,
        ]
        if len(obstacles) > 1:
            ranked = sorted(obstacles, key=lambda o: math.hypot(o[0] - px, o[1] - py) - o[2])
        else:
            ranked = obstacles
        for cx, cy, r in ranked:
            row += (cx - px, cy - py, r, 1.0)
        row += (0.0, 0.0, 0.0, 0.0) * (max_obstacles - len(obstacles))
        row += weights
        rows.append(row)
    return np.array(rows, dtype=np.float32)


def encode_state(
    positions: np.ndarray,
    velocities: np.ndarray,
    targets: np.ndarray,
    obstacles: np.ndarray,
    weights: tuple[float, float, float],
) -> np.ndarray:
    """The global state vector (see the module docstring)."""
    K = obstacles.shape[0]
    out = np.empty(state_size(K), dtype=np.float32)
    out[0:2], out[2:4], out[4:6], out[6:8] = positions[0], velocities[0], positions[1], velocities[1]
    out[8:12] = targets.ravel()
    out[12 : 12 + 4 * K] = obstacles.ravel()
    out[-3:] = weights
    return out


def _check(name: str, vector: np.ndarray, size: int) -> np.ndarray:
    vector = np.asarray(vector, dtype=float)
    if vector.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},) for this config, got {vector.shape}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be finite")
    return vector


def decode_observation(obs: np.ndarray, agent: int, max_obstacles: int) -> Situation:
    """Rebuild the physical situation from one agent's observation (``agent`` 0 human, 1 robot)."""
    o = _check("obs", obs, observation_size(max_obstacles))
    own_p, own_v = o[OWN_POSITION], o[OWN_VELOCITY]
    partner_p, partner_v = own_p + o[PARTNER_POSITION], own_v + o[PARTNER_VELOCITY]
    own_t, partner_t = own_p + o[OWN_TARGET], own_p + o[PARTNER_TARGET]
    block = o[obstacle_block(max_obstacles)].reshape(max_obstacles, OBSTACLE_FIELDS)
    present = block[:, 3] > 0.5
    obstacles = np.column_stack([block[present, 0:2] + own_p, block[present, 2]])
    states = [np.r_[own_p, own_v], np.r_[partner_p, partner_v]]
    targets = [own_t, partner_t]
    if agent == 1:
        states.reverse()
        targets.reverse()
    return Situation(
        np.stack(states), np.stack(targets), obstacles, float(o[ALPHA]), float(o[BETA]), float(o[TIME_LEFT])
    )


def decode_state(state: np.ndarray, max_obstacles: int) -> Situation:
    """Rebuild the physical situation from the global state vector."""
    s = _check("state", state, state_size(max_obstacles))
    block = s[12 : 12 + 4 * max_obstacles].reshape(max_obstacles, 4)
    present = block[:, 3] > 0.5
    return Situation(
        s[0:8].reshape(2, 4),
        s[8:12].reshape(2, 2),
        block[present, :3],
        float(s[-3]),
        float(s[-2]),
        float(s[-1]),
    )


def slot_ranks(key: np.ndarray) -> np.ndarray:
    """The position of every slot in the stable ascending order of ``key`` ``(K, n)``, as ``(K, n)`` integers."""
    K = key.shape[0]
    if K > 4:  # pairwise comparisons cost K² array operations; argsort wins beyond a few slots
        rank = np.empty(key.shape, dtype=np.intp)
        np.put_along_axis(rank, np.argsort(key, axis=0, kind="stable"), np.arange(K)[:, None], axis=0)
        return rank
    rank = np.zeros(key.shape, dtype=np.intp)
    for j in range(K):
        for i in range(K):
            if i != j:  # ties go to the lower slot, as a stable sort does
                rank[j] += key[i] <= key[j] if i < j else key[i] < key[j]
    return rank


def encode_observations_batch(
    positions: np.ndarray,
    velocities: np.ndarray,
    targets: np.ndarray,
    obstacles: np.ndarray,
    present: np.ndarray,
    distance_error: np.ndarray,
    weights: np.ndarray,
    out: np.ndarray,
) -> np.ndarray:
    """Both agents' observations of ``n`` sub-environments, written into ``out`` ``(2, 16 + 4K, n)`` float32.

    The batched twin of :func:`encode_observations` in the vector environments' layout, the batch on the last
    axis (so every operation runs over ``n`` contiguous values): the same entries computed in float64 and
    rounded once to float32, obstacles ordered by the distance of their edge from the own position (stable,
    absent slots last).

    Args:
        positions: ``(2, 2, n)`` positions (agent, x/y, batch) [m].
        velocities: ``(2, 2, n)`` velocities [m/s].
        targets: ``(2, 2, n)`` targets [m].
        obstacles: ``(3, K, n)`` obstacle centres x, y and radii [m].
        present: ``(K, n)`` which slots hold an obstacle.
        distance_error: ``(n,)`` ``‖x_1 − x_2‖ − d`` [m].
        weights: ``(3, n)`` α, β and the fraction of the episode left.
        out: The ``(2, 16 + 4K, n)`` float32 array to fill (agent, entry, batch).

    Returns:
        ``out``.
    """
    K, n = present.shape
    offsets = np.arange(OBSTACLE_FIELDS * n).reshape(1, OBSTACLE_FIELDS, n)  # f·n + b
    for own in (0, 1):
        other = 1 - own
        p, o = positions[own], out[own]
        o[0:2] = p
        o[2:4] = velocities[own]
        o[4:6] = positions[other] - p
        o[6:8] = velocities[other] - velocities[own]
        o[8:10] = targets[own] - p
        o[10:12] = targets[other] - p
        o[12] = distance_error
        o[N_FIXED + OBSTACLE_FIELDS * K :] = weights
        if K == 0:
            continue
        slots = np.empty((K, OBSTACLE_FIELDS, n))  # the slots' entries in scenario order
        rx, ry = np.subtract(obstacles[0], p[0], out=slots[:, 0]), np.subtract(obstacles[1], p[1], out=slots[:, 1])
        key = np.sqrt(rx * rx + ry * ry) - obstacles[2]
        key[~present] = np.inf
        slots[:, 2], slots[:, 3] = obstacles[2], present
        slots[:, 0:3] *= present[:, None, :]
        # One scatter of every entry to its slot's rank: entry (k, f, b) goes to (rank[k, b], f, b) of the block.
        target = slot_ranks(key)[:, None, :] * (OBSTACLE_FIELDS * n) + offsets
        o[N_FIXED : N_FIXED + OBSTACLE_FIELDS * K].reshape(-1)[target.ravel()] = slots.ravel()
    return out
