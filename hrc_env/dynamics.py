"""The one model of the task: dynamics, limits and shared constraints (docs/formulation.md §1).

Every function here is written once and evaluates on numpy arrays *and* on CasADi symbols, so the
environment and the game (``experts.game.structure``) use exactly the same equations; ``tests/hrc_env`` checks
that they agree.

Conventions:
    * A point is a numpy array whose *last* axis has length 2 (so batches broadcast), a CasADi ``(2, 1)``
      column, or a plain ``(x, y)`` tuple of floats (the environment's allocation-free hot path).
    * Inequality constraints are returned in the form ``g ≥ 0``.
    * The payload point at parameter ``c ∈ [0, 1]`` is ``c·x_1 + (1 − c)·x_2`` (``c = 1`` is the human).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

_SYMBOLIC = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*values: Any) -> bool:
    """Whether any argument is a CasADi matrix (SX, MX or DM)."""
    return any(isinstance(v, _SYMBOLIC) for v in values)


def _xy(p: Any) -> tuple[Any, Any]:
    """Split a point into its components: float tuples, numpy batches (last axis) and CasADi columns."""
    if isinstance(p, tuple):
        return p[0], p[1]
    if isinstance(p, _SYMBOLIC):
        return p[0], p[1]
    p = np.asarray(p)
    return p[..., 0], p[..., 1]


def _sqrt(x: Any) -> Any:
    if isinstance(x, float):
        return math.sqrt(x)
    return ca.sqrt(x) if isinstance(x, _SYMBOLIC) else np.sqrt(x)


def _clip01(x: Any) -> Any:
    if isinstance(x, float):
        return min(max(x, 0.0), 1.0)
    return ca.fmin(ca.fmax(x, 0.0), 1.0) if isinstance(x, _SYMBOLIC) else np.minimum(np.maximum(x, 0.0), 1.0)


def _maximum(a: Any, b: Any) -> Any:
    if isinstance(a, float) and isinstance(b, float):
        return max(a, b)
    return ca.fmax(a, b) if is_symbolic(a, b) else np.maximum(a, b)


# --------------------------------------------------------------------------------------------- dynamics
def step(position: Any, velocity: Any, acceleration: Any, dt: float) -> tuple[Any, Any]:
    """Exact zero-order-hold discretisation of the double integrator.

    ``x⁺ = x + dt·v + ½·dt²·a`` and ``v⁺ = v + dt·a``.

    Args:
        position: Position [m].
        velocity: Velocity [m/s].
        acceleration: Acceleration held over the step [m/s²].
        dt: Sampling period [s].

    Returns:
        The next position and velocity.
    """
    return position + dt * velocity + (0.5 * dt * dt) * acceleration, velocity + dt * acceleration


def squared_norm(p: Any) -> Any:
    """``‖p‖²`` of a point (or a batch of points)."""
    px, py = _xy(p)
    return px * px + py * py


def squared_distance(p: Any, q: Any) -> Any:
    """``‖p − q‖²``."""
    px, py = _xy(p)
    qx, qy = _xy(q)
    dx, dy = px - qx, py - qy
    return dx * dx + dy * dy


# --------------------------------------------------------------------------------------------- limits
def speed_constraint(velocity: Any, v_max: Any) -> Any:
    """Private speed limit as ``v_max² − ‖v‖² ≥ 0`` (``v_max`` [m/s] broadcasts against a batch of velocities)."""
    return v_max * v_max - squared_norm(velocity)


def acceleration_constraint(acceleration: Any, a_max: Any) -> Any:
    """Private acceleration limit as ``a_max² − ‖a‖² ≥ 0`` (``a_max`` [m/s²] broadcasts against a batch)."""
    return a_max * a_max - squared_norm(acceleration)


def project_to_disc(u: Any, radius: Any = 1.0) -> Any:
    """Project vectors onto the disc of ``radius`` (radial scaling, numpy only).

    ``u`` is an array whose last axis is 2, or a tuple ``(u_x, u_y)`` of arrays (then a tuple is returned, the
    layout of the vector environments); ``radius`` broadcasts against the vectors.
    """
    norm = np.sqrt(squared_norm(u))
    scale = np.minimum(1.0, radius / np.maximum(norm, 1e-300))
    if isinstance(u, tuple):
        return u[0] * scale, u[1] * scale
    return u * scale[..., None] if np.ndim(scale) else u * scale


# --------------------------------------------------------------------------------------------- payload band
def band_constraints(x1: Any, x2: Any, slack: Any, d: float, eps: float) -> tuple[Any, Any]:
    """The relaxed payload band ``(d−ε)² − s ≤ ‖x_1 − x_2‖² ≤ (d+ε)² + s`` as two ``g ≥ 0``.

    Returns:
        ``(‖Δ‖² − (d−ε)² + s, (d+ε)² + s − ‖Δ‖²)``.
    """
    r2 = squared_distance(x1, x2)
    return r2 - (d - eps) ** 2 + slack, (d + eps) ** 2 + slack - r2


def band_violation(x1: Any, x2: Any, d: float, eps: float) -> Any:
    """The least slack ``s ≥ 0`` that satisfies :func:`band_constraints` [m²]."""
    lower, upper = band_constraints(x1, x2, 0.0, d, eps)
    return _maximum(_maximum(-lower, -upper), 0.0)


def distance_error(x1: Any, x2: Any, d: float) -> Any:
    """Signed payload distance error ``‖x_1 − x_2‖ − d`` [m]."""
    return _sqrt(squared_distance(x1, x2)) - d


# --------------------------------------------------------------------------------------------- obstacles
def segment_parameters(n_samples: int) -> np.ndarray:
    """The interpolation coefficients ``c ∈ {0, 1/n_p, …, 1}`` of the sampled payload (``n_p + 1`` points)."""
    if n_samples < 1:
        raise ValueError(f"segment_samples must be in [1, inf), got {n_samples!r}")
    return np.linspace(0.0, 1.0, n_samples + 1)


def sampled_clearance(x1: Any, x2: Any, center: Any, radius: Any, n_samples: int) -> Any:
    """Sampled obstacle constraints ``‖c·x_1 + (1−c)·x_2 − p‖² − r² ≥ 0`` for every ``c``.

    Args:
        x1: Human position [m].
        x2: Robot position [m].
        center: Obstacle centre ``p`` [m].
        radius: Obstacle radius ``r`` [m].
        n_samples: ``n_p``; ``n_p + 1`` points are checked, both ends included.

    Returns:
        CasADi column of length ``n_p + 1``, or a numpy array with a trailing axis of that length.
    """
    (ax, ay), (bx, by) = _xy(x1), _xy(x2)
    if is_symbolic(x1, x2, center, radius):
        rows = []
        for c in segment_parameters(n_samples):
            point = (c * ax + (1.0 - c) * bx, c * ay + (1.0 - c) * by)
            rows.append(squared_distance(point, center) - radius * radius)
        return ca.vertcat(*rows)
    # numpy: the same operations in the same order, the samples along a new last axis
    c = segment_parameters(n_samples)
    qx, qy = _xy(center)
    ax, ay, bx, by, qx, qy = (np.asarray(v, dtype=float)[..., None] for v in (ax, ay, bx, by, qx, qy))
    dx, dy = (c * ax + (1.0 - c) * bx) - qx, (c * ay + (1.0 - c) * by) - qy
    return dx * dx + dy * dy - np.asarray(radius * radius, dtype=float)[..., None]


def segment_point_distance(x1: Any, x2: Any, point: Any) -> Any:
    """Exact Euclidean distance from ``point`` to the segment ``[x_2, x_1]`` [m].

    The closest point is ``x_2 + t*(x_1 − x_2)`` with ``t* = clip(((p − x_2)·(x_1 − x_2)) / ‖x_1 − x_2‖², 0, 1)``;
    a degenerate segment (coincident ends) falls back to the distance to ``x_2``.
    """
    ax, ay = _xy(x2)
    bx, by = _xy(x1)
    px, py = _xy(point)
    ux, uy = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    length2 = ux * ux + uy * uy
    t = _clip01((wx * ux + wy * uy) / _maximum(length2, 1e-300))
    dx, dy = wx - t * ux, wy - t * uy
    return _sqrt(dx * dx + dy * dy)


def segment_clearance(x1: Any, x2: Any, center: Any, radius: Any) -> Any:
    """Exact clearance of the payload segment from a disc: distance to the centre minus radius [m].

    Negative means the segment penetrates the obstacle; zero is tangent contact.
    """
    return segment_point_distance(x1, x2, center) - radius


# --------------------------------------------------------------------------------------------- costs
def tracking_cost(position: Any, target: Any) -> Any:
    """Stage tracking cost ``‖x − x_f‖²`` [m²]."""
    return squared_distance(position, target)


def effort_cost(acceleration: Any, lambda_a: float) -> Any:
    """Stage effort cost ``λ_a ‖a‖²``."""
    return lambda_a * squared_norm(acceleration)
