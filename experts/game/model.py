"""Layouts and equations of the payload game (the symbolic model behind :mod:`experts.game.structure`).

Every equation is taken from :mod:`hrc_env.dynamics` (the one model) and scaled as documented in
:mod:`experts.game.structure`. ``Layout`` names the blocks of the flat vectors ``z`` (MCP variables) and ``p``
(runtime parameters); the validation helpers raise ``ValueError`` naming the argument and its range.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from hrc_env import dynamics


# ============================================================================================ layouts
class Layout:
    """Named blocks of a flat vector, each a C-ordered array of a fixed shape.

    Args:
        blocks: ``(name, shape)`` pairs in storage order.
    """

    def __init__(self, blocks: list[tuple[str, tuple[int, ...]]]) -> None:
        self.offsets: dict[str, tuple[int, tuple[int, ...]]] = {}
        self._slices: dict[str, slice] = {}  # looked up on every solve of a receding horizon: built once
        offset = 0
        for name, shape in blocks:
            self.offsets[name] = (offset, shape)
            self._slices[name] = slice(offset, offset + math.prod(shape))
            offset += math.prod(shape)
        self.size = offset

    def slice(self, name: str) -> slice:
        """The index range of a block."""
        return self._slices[name]

    def get(self, vector: np.ndarray, name: str) -> np.ndarray:
        """A copy of one block of a numpy vector, reshaped."""
        return np.array(vector[self._slices[name]]).reshape(self.offsets[name][1])

    def index(self, name: str) -> np.ndarray:
        """The flat indices of a block, shaped like it (to address SX entries in C order)."""
        start, shape = self.offsets[name]
        return start + np.arange(math.prod(shape)).reshape(shape)


def primal_layout(N: int, K: int = 0, soft: bool = False) -> Layout:
    """``z_1 = [x_1 (N,2), v_1 (N,2), a_1 (N,2)]``, then ``z_2`` alike, then ``s (N,)``.

    With soft obstacles the robot's obstacle slack ``t (K, N)`` (one per obstacle and step) follows ``s``.
    """
    blocks: list[tuple[str, tuple[int, ...]]] = []
    for i in (1, 2):
        blocks += [(f"x{i}", (N, 2)), (f"v{i}", (N, 2)), (f"a{i}", (N, 2))]
    blocks.append(("s", (N,)))
    return Layout([*blocks, ("t", (K, N))] if soft else blocks)


def z_layout(N: int, K: int, n_p: int, soft: bool = False) -> Layout:
    """The MCP vector: the primal blocks, then the multipliers.

    ``μ_i (N, 4)`` (per step: position x, y, velocity x, y), ``λ_i (2, N)`` (speed at k=1..N, acceleration
    at k=0..N−1), ``σ`` band ``(N, 2)`` (lower, upper) and obstacles ``(K, N, n_p+1)``.
    """
    primal = list(primal_layout(N, K, soft).offsets.items())
    blocks = [(name, shape) for name, (_, shape) in primal]
    blocks += [("mu1", (N, 4)), ("mu2", (N, 4)), ("lam1", (2, N)), ("lam2", (2, N))]
    return Layout([*blocks, ("band", (N, 2)), ("obstacle", (K, N, n_p + 1))])


def parameter_layout(N: int, K: int, n_p: int, soft: bool = False) -> Layout:
    """The parameter vector ``p``.

    ``x0 (2,4), targets (2,2), obstacles (K,3), mask (K,), w1, w2 (m0,), λ_a, λ_s, dt, d, ε, v_max (2,),
    a_max (2,)`` with ``m0 = 2N + K·N·(n_p+1)`` shared rows; with soft obstacles then ``λ_o, λ_o2`` (the
    slack's linear and quadratic weights).
    """
    m0 = 2 * N + K * N * (n_p + 1)
    blocks: list[tuple[str, tuple[int, ...]]] = [("x0", (2, 4)), ("targets", (2, 2)), ("obstacles", (K, 3))]
    blocks += [("mask", (K,)), ("w1", (m0,)), ("w2", (m0,))]
    blocks += [(name, (1,)) for name in ("lambda_a", "lambda_s", "dt", "d", "eps")]
    blocks += [("v_max", (2,)), ("a_max", (2,))]
    return Layout([*blocks, ("lambda_o", (1,)), ("lambda_o2", (1,))] if soft else blocks)


# ============================================================================================ the model
def _column(vector: Any, index: np.ndarray) -> Any:
    return vector[[int(i) for i in np.ravel(index)]]


def model_rows(w: Any, p: Any, N: int, K: int, n_p: int, soft: bool = False) -> dict[str, Any]:
    """Costs and constraint rows of the game from :mod:`hrc_env.dynamics` (SX in, SX out).

    With ``soft`` the robot's slack ``t(j, k) ≥ 0`` is added to every sampled row of obstacle ``j`` at step ``k``
    and costs it ``λ_o·t + λ_o2·t²`` (an exact L1 penalty with a strongly convex term; see
    :mod:`experts.game.structure`).
    """
    zl, pl = primal_layout(N, K, soft), parameter_layout(N, K, n_p, soft)
    par = {name: _column(p, pl.index(name)) for name in pl.offsets}
    dt, d, eps = par["dt"], par["d"], par["eps"]
    x0 = pl.index("x0")
    out: dict[str, Any] = {}
    positions = []
    for i in (1, 2):
        xs, vs, acc = (zl.index(f"{name}{i}") for name in ("x", "v", "a"))
        pos = [_column(p, x0[i - 1, :2])] + [_column(w, xs[k]) for k in range(N)]
        vel = [_column(p, x0[i - 1, 2:])] + [_column(w, vs[k]) for k in range(N)]
        a = [_column(w, acc[k]) for k in range(N)]
        dyn = []
        for k in range(N):
            nxt_pos, nxt_vel = dynamics.step(pos[k], vel[k], a[k], dt)
            dyn += [(pos[k + 1] - nxt_pos) / dt, (vel[k + 1] - nxt_vel) / dt]
        v_max, a_max = par["v_max"][i - 1], par["a_max"][i - 1]
        speed = [dynamics.speed_constraint(vel[k], v_max) / (2 * v_max) for k in range(1, N + 1)]
        accel = [dynamics.acceleration_constraint(a[k], a_max) / (2 * a_max) for k in range(N)]
        target = _column(p, pl.index("targets")[i - 1])
        out[f"J{i}"] = sum(dynamics.tracking_cost(pos[k], target) for k in range(1, N + 1)) + sum(
            dynamics.effort_cost(a[k], par["lambda_a"]) for k in range(N)
        )
        out[f"h{i}"], out[f"g{i}"] = ca.vertcat(*dyn), ca.vertcat(*speed, *accel)
        positions.append(pos)
    s = _column(w, zl.index("s"))
    out["J2"] += par["lambda_s"] * ca.sumsqr(s)
    shared = []
    for k in range(1, N + 1):
        lower, upper = dynamics.band_constraints(positions[0][k], positions[1][k], s[k - 1], d, eps)
        shared += [lower / (2 * d), upper / (2 * d)]
    obstacles, mask = pl.index("obstacles"), par["mask"]
    t = _column(w, zl.index("t")) if soft else None
    for j in range(K):
        centre, radius = _column(p, obstacles[j, :2]), p[int(obstacles[j, 2])]
        for k in range(1, N + 1):
            rows = dynamics.sampled_clearance(positions[0][k], positions[1][k], centre, radius, n_p)
            row = mask[j] * rows / (2 * radius) + (1 - mask[j])
            shared.append(row if t is None else row + t[j * N + k - 1])
    if t is not None:
        out["J2"] += par["lambda_o"] * ca.sum1(t) + par["lambda_o2"] * ca.sumsqr(t)
    out["g"] = ca.vertcat(*shared)
    return out


MODEL_OUTPUTS = ("J1", "J2", "h1", "h2", "g1", "g2", "g")
"""Outputs of :attr:`GameStructure.model`, a CasADi ``Function(w, p)`` of the primal ``w = z[:n_primal]``."""


def inf_norm(values: np.ndarray) -> float:
    """∞-norm, 0 for an empty array."""
    return float(np.max(np.abs(values))) if values.size else 0.0


def finite_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a finite float array of ``shape``, else ``ValueError`` naming ``name``."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a finite float array of shape {shape}, got {value!r}") from error
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite (no NaN or inf), got {array.tolist()}")
    return array


def obstacle_array(obstacles: Any, slots: int) -> np.ndarray:
    """Obstacles as a finite ``(M, 3)`` array with positive radii and ``M ≤ slots``."""
    array = np.array([] if obstacles is None else obstacles, dtype=float)
    array = array.reshape(0, 3) if array.size == 0 else array
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"obstacles must have shape (K, 3) (cx, cy, radius), got {array.shape}")
    if len(array) > slots:
        raise ValueError(f"obstacles: at most max_obstacles={slots} obstacles, got {len(array)}")
    array = finite_array("obstacles", array, array.shape)
    if np.any(array[:, 2] <= 0):
        raise ValueError(f"obstacles radius must be in (0, inf), got {array[:, 2].tolist()}")
    return array


def check_count(name: str, value: int, low: int, high: float = math.inf) -> int:
    """``value`` as an integer in ``[low, high]`` (bools rejected), else ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)
