"""A safety filter for any controller of the payload task: the nearest action whose predicted payload stays clear.

A learned policy that imitates the GNE expert well on average still misses by a few centimetres where the
expert rides the obstacle boundary (its hard constraint is active there). :class:`SafetyFilter` wraps any
``act(obs)`` controller and replaces its action by the nearest one that keeps the predicted payload segment a
margin away from every obstacle and the payload length inside a band, from the agent's own observation alone.

**Maths.** Let ``u`` (``‖u‖ ≤ 1``) be the normalized action of the filtered agent, ``a = a_max·u``. Holding ``u``
for ``s`` steps from its state ``(p, v)`` puts the agent at ``p_s(u) = p + s·dt·v + ½(s·dt)²·a_max·u`` (the
double integrator of :func:`hrc_env.dynamics.step`; the speed clip is ignored), and the partner is predicted at
constant velocity, ``q_s = q + s·dt·w``. With ``D(o; q, p)`` the distance of a point ``o`` to the segment
``[q, p]`` (:func:`hrc_env.dynamics.segment_point_distance`), the filter solves ::

    min ‖u − u_π‖²   s.t.   ‖u‖ ≤ 1,
                            D(o_j; q_s, p_s(u)) ≥ r_j + δ          for every obstacle j and s = 1..H,
                            | ‖q_1 − p_1(u)‖ − d | ≤ m_band,

with every distance linearised at the proposed action ``u_π`` (or, where the predicted payload has passed the
obstacle's centre, at the action retreating along the current segment's normal: the gradient at ``u_π`` would
point on through). ``D`` is jointly convex in the segment's end points (a partial minimum over ``c ∈ [0, 1]``
of the norm of an affine map) and ``p_s`` is affine in ``u``, so a linearisation at any point is a global
lower bound and the linearised obstacle rows are an inner (conservative) approximation of the true ones. The
linearised problem is a strictly convex QP in two variables with at most ``2 + K·H`` linear rows and one
disc; it is solved exactly by enumerating the active sets that can hold its optimum (none, one row or the
disc, two of them): a constant number of candidates, no iterations.

**Guarantee (H ≥ 1).** The partner's position after one step differs from its constant-velocity prediction by at
most ``½·a_max,partner·dt²`` (0.025 m for the human of the default task), and ``D`` is 1-Lipschitz in each end
point. So with ``δ`` at least that large, an action the filter accepts or projects with status
:data:`PROJECTED` keeps the payload out of every obstacle at the next step *whatever the partner does*.
Rows for ``s ≥ 2`` are a look-ahead (they let the filter brake early) without that guarantee. When no action
satisfies every row (the partner's end is the one nearest the obstacle and this agent cannot move it away, or
the payload is already inside) the filter reports :data:`INFEASIBLE` and returns the action nearest the proposal
among those whose worst row is violated at most ``tolerance`` more than the least possible worst violation
(:func:`solve_qp2`): it acts as hard as it can where acting gains clearance, and leaves the proposal alone
where it has no authority over the row. It never raises on a valid observation.

This is a different controller from the one it wraps: results of a filtered policy are reported under their
own name (``NAME+filter`` in ``hrc evaluate``). :class:`SafetyFilterWrapper` puts the filter around the robot
of the Gymnasium env (RL behind a shield).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from hrc_env.config import TaskConfig, check_range
from hrc_env.observation import (
    N_FIXED,
    OBSTACLE_FIELDS,
    OWN_VELOCITY,
    PARTNER_POSITION,
    PARTNER_VELOCITY,
    observation_size,
)
from hrc_env.protocol import parse_action

PASSED, PROJECTED, INFEASIBLE = 0, 1, 2
"""Filter status of one action: unchanged, replaced by the QP's solution, or no action satisfies every row."""

_TOL = 1e-9
# Offsets into the observation read as a list of floats (the filter's hot path works on plain floats).
_V, _Q, _W = OWN_VELOCITY.start, PARTNER_POSITION.start, PARTNER_VELOCITY.start


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Settings of :class:`SafetyFilter`.

    Attributes:
        margin: Clearance δ [m] kept between the predicted payload segment and every obstacle, in ``[0, 1]``.
            The default 0.03 m exceeds the human's largest one-step deviation from its constant-velocity
            prediction, ``½·a_max,human·dt² = 0.025`` m, which is what the next-step guarantee needs.
        horizon: Steps ``H`` the action is held in the prediction, in ``[1, 10]``; rows for every ``s ≤ H``.
        band_fraction: The payload-length row bounds ``|‖q_1 − p_1‖ − d|`` by this fraction of the task's drop
            distance, in ``[0, 1]``; 0 drops the row. The default 0.5 keeps the filter from trading a collision
            for a drop.
        agent: The filtered agent, 0 (human) or 1 (robot).
        tolerance: Where no action satisfies every row, the action nearest the proposal whose worst row is
            violated by at most this much [m] more than the least possible worst violation, in ``[0, 1]``
            (:func:`solve_qp2`). 0 takes the least-violating action itself; then the filter answers an obstacle at
            the partner's end with full-magnitude actions that gain nothing, and the payload starts to oscillate.
            The default 0.005 is compared with 0, 2 and 10 mm in ``results/imitation/evaluation.md``.
    """

    margin: float = 0.03
    horizon: int = 2
    band_fraction: float = 0.5
    agent: int = 1
    tolerance: float = 0.005

    def __post_init__(self) -> None:
        check_range("margin", self.margin, 0.0, 1.0, closed=True)
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or not 1 <= self.horizon <= 10:
            raise ValueError(f"horizon must be an integer in [1, 10], got {self.horizon!r}")
        check_range("band_fraction", self.band_fraction, 0.0, 1.0, closed=True)
        check_range("tolerance", self.tolerance, 0.0, 1.0, closed=True)
        if self.agent not in (0, 1):
            raise ValueError(f"agent must be 0 (human) or 1 (robot), got {self.agent!r}")

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain values (metadata, fingerprints)."""
        return {
            "margin": self.margin,
            "horizon": self.horizon,
            "band_fraction": self.band_fraction,
            "agent": self.agent,
            "tolerance": self.tolerance,
        }


@dataclass
class FilterStats:
    """Counts of filter outcomes since the last :meth:`SafetyFilter.reset` (or ever, for ``total``)."""

    steps: int = 0
    projected: int = 0
    infeasible: int = 0
    total: dict[str, int] = field(default_factory=lambda: {"steps": 0, "projected": 0, "infeasible": 0})

    def count(self, status: int) -> None:
        """Record one filtered step."""
        self.steps += 1
        self.total["steps"] += 1
        if status == PASSED:
            return
        if status == PROJECTED:
            self.projected += 1
            self.total["projected"] += 1
        elif status == INFEASIBLE:
            self.infeasible += 1
            self.total["infeasible"] += 1


def segment_distance_and_gradient(
    qx: float, qy: float, px: float, py: float, ox: float, oy: float
) -> tuple[float, float, float]:
    """Distance of ``o`` to the segment ``[q, p]`` and its gradient with respect to the end ``p``.

    The closest point is ``p + t·(q − p)`` with ``t`` clipped to ``[0, 1]`` (as in
    :func:`hrc_env.dynamics.segment_point_distance`); the gradient is ``(1 − t)·n``, ``n`` the unit vector from
    ``o`` to the closest point (a subgradient where the distance is 0).
    """
    distance, t, nx, ny = _closest(qx, qy, px, py, ox, oy)
    return distance, (1.0 - t) * nx, (1.0 - t) * ny


def _closest(qx: float, qy: float, px: float, py: float, ox: float, oy: float) -> tuple[float, float, float, float]:
    """Distance of ``o`` to ``[q, p]``, the closest point's ``t`` and the unit normal ``n`` from ``o`` to it."""
    ux, uy = qx - px, qy - py
    wx, wy = ox - px, oy - py
    length2 = ux * ux + uy * uy
    t = min(max((wx * ux + wy * uy) / length2, 0.0), 1.0) if length2 > 1e-300 else 0.0
    dx, dy = px + t * ux - ox, py + t * uy - oy
    distance = math.hypot(dx, dy)
    if distance < 1e-12:
        return distance, t, 0.0, 0.0
    return distance, t, dx / distance, dy / distance


def _feasible(x: float, y: float, rows: list[tuple[float, float, float]]) -> bool:
    if x * x + y * y > 1.0 + _TOL:
        return False
    return all(gx * x + gy * y >= b - _TOL for gx, gy, b in rows)


def _candidates(ux: float, uy: float, rows: list[tuple[float, float, float]]) -> list[tuple[float, float]]:
    """Every point where the optimum of ``min ‖x − u‖² s.t. rows, ‖x‖ ≤ 1`` can lie (one per active set)."""
    out = [(ux, uy)]
    norm = math.hypot(ux, uy)
    if norm > 1.0:
        out.append((ux / norm, uy / norm))
    for gx, gy, b in rows:
        gg = gx * gx + gy * gy
        if gg < 1e-18:
            continue
        step = (b - gx * ux - gy * uy) / gg
        out.append((ux + step * gx, uy + step * gy))
        # The row's line meets the unit circle (row and disc both active).
        cx, cy = b * gx / gg, b * gy / gg
        rest = 1.0 - cx * cx - cy * cy
        if rest >= 0.0:
            h = math.sqrt(rest / gg)
            out += [(cx - h * gy, cy + h * gx), (cx + h * gy, cy - h * gx)]
    for i, (g1x, g1y, b1) in enumerate(rows):
        for g2x, g2y, b2 in rows[i + 1 :]:
            det = g1x * g2y - g1y * g2x
            if abs(det) > 1e-12:
                out.append(((b1 * g2y - b2 * g1y) / det, (g1x * b2 - g2x * b1) / det))
    return out


def solve_qp2(
    ux: float, uy: float, rows: list[tuple[float, float, float]], tolerance: float = 0.0
) -> tuple[float, float, int]:
    """The nearest point to ``u`` in the unit disc with ``g·x ≥ b`` for every row ``(gx, gy, b)``.

    Exact: the optimum of this strictly convex problem lies where some set of at most two constraints is
    active, and :func:`_candidates` lists the minimiser of every such set. Returns the point and
    :data:`PASSED` (``u`` itself is feasible), :data:`PROJECTED`, or :data:`INFEASIBLE`: no point satisfies all
    rows. Then ``v* = max_x min_i (g_i·x − b_i)``, the least worst violation, is taken over the candidates
    (and each row's own best direction), and the point returned is the nearest to ``u`` among those whose
    worst violation is within ``tolerance`` of it: the same QP with every ``b_i`` lowered to
    ``b_i + v* − tolerance``, feasible by construction. ``tolerance = 0`` returns the least-violating candidate
    itself, which can be a full-magnitude action that gains a fraction of a millimetre (a row of an obstacle
    at the partner's end, over which the agent has almost no authority).
    """
    if _feasible(ux, uy, rows):
        return ux, uy, PASSED
    best, best_d2 = None, math.inf
    candidates = _candidates(ux, uy, rows)
    for x, y in candidates:
        d2 = (x - ux) ** 2 + (y - uy) ** 2
        if d2 < best_d2 and _feasible(x, y, rows):
            best, best_d2 = (x, y), d2
    if best is not None:
        return best[0], best[1], PROJECTED
    # No feasible point: the least-violating candidate, also trying each row's own best direction.
    for gx, gy, _ in rows:
        norm = math.hypot(gx, gy)
        if norm > 1e-18:
            candidates.append((gx / norm, gy / norm))
    scored = []
    for cx, cy in candidates:
        scale = min(1.0, 1.0 / max(math.hypot(cx, cy), 1e-300))
        x, y = scale * cx, scale * cy
        scored.append((min(gx * x + gy * y - b for gx, gy, b in rows), x, y))
    worst, x, y = max(scored)
    if tolerance > 0.0:
        relaxed = [(gx, gy, b + worst - tolerance) for gx, gy, b in rows]
        rx, ry, status = solve_qp2(ux, uy, relaxed)
        if status != INFEASIBLE:  # always, but for rounding: (x, y) satisfies every relaxed row
            x, y = rx, ry
    return x, y, INFEASIBLE


class SafetyFilter:
    """Wraps an ``act(obs)`` controller (a policy, the expert's robot side) with the module's filter.

    Args:
        controller: The wrapped controller; ``None`` to use :meth:`filter` on actions directly.
        config: The filter's :class:`SafetyFilterConfig` (``None``: the defaults).
        task: The task (dt, limits, payload length, drop distance, obstacle slots; ``None``: the defaults).

    Attributes:
        stats: Outcome counts (:class:`FilterStats`); ``last_status`` is the status of the latest action.
    """

    def __init__(
        self, controller: Any = None, config: SafetyFilterConfig | None = None, task: TaskConfig | None = None
    ) -> None:
        self.controller = controller
        self.config = config or SafetyFilterConfig()
        self.task = task or TaskConfig()
        cfg, agent = self.task, self.config.agent
        self._obs_dim = observation_size(cfg.max_obstacles)
        # (s·dt, ½(s·dt)²·a_max) for s = 1..H: how far the agent coasts, and how far u moves it, in s steps.
        self._reach = [
            (s * cfg.dt, 0.5 * (s * cfg.dt) ** 2 * cfg.a_max[agent]) for s in range(1, self.config.horizon + 1)
        ]
        self._slots = [N_FIXED + OBSTACLE_FIELDS * j for j in range(cfg.max_obstacles)]
        self._d = cfg.payload_length
        self._band = self.config.band_fraction * cfg.drop_distance
        self.stats = FilterStats()
        self.last_status = PASSED
        self.meta = dict(getattr(controller, "meta", {}) or {}, safety_filter=self.config.to_dict())

    def reset(self) -> None:
        """Reset the per-episode counts (and the wrapped controller, if it has a ``reset``)."""
        self.stats.steps = self.stats.projected = self.stats.infeasible = 0
        reset = getattr(self.controller, "reset", None)
        if callable(reset):
            reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The wrapped controller's action at ``obs``, filtered."""
        if self.controller is None:
            raise ValueError("SafetyFilter.act needs a wrapped controller; use filter(obs, action)")
        return self.filter(obs, self.controller.act(obs))

    def filter(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The nearest safe action to ``action`` (normalized) at the agent's observation ``obs``.

        An action that passes is returned as given (the same array); a changed one is a new float64 array.

        Raises:
            TypeError, ValueError: ``obs`` is not a finite vector of this task's observation size, or ``action``
                is not two finite numbers.
        """
        array = np.asarray(obs, dtype=float)
        if array.shape != (self._obs_dim,):
            raise ValueError(
                f"obs must have shape ({self._obs_dim},) (config.max_obstacles slots), got shape {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError("obs must be finite")
        o = array.tolist()
        ux, uy = parse_action("proposal", action)
        status = PASSED
        if ux * ux + uy * uy > 1.0 + _TOL or not self._clear(o, ux, uy):
            rows, violated = self.rows(o, ux, uy)
            if violated or ux * ux + uy * uy > 1.0 + _TOL:
                x, y, status = solve_qp2(ux, uy, rows, self.config.tolerance)
        self.last_status = status
        self.stats.count(status)
        if status == PASSED:
            return action if isinstance(action, np.ndarray) else np.asarray(action, dtype=np.float64)
        return np.array([x, y])

    def _clear(self, o: list[float], ux: float, uy: float) -> bool:
        """A cheap sufficient test that ``u`` satisfies every row (most steps: then no row is built).

        Per obstacle one distance: ``D_s(u) ≥ D_0 − s·dt·‖w‖ − ‖s·dt·v + ½(s·dt)²·a_max·u‖`` (1-Lipschitz ends).
        """
        vx, vy = o[_V], o[_V + 1]
        qx, qy = o[_Q], o[_Q + 1]
        wx, wy = vx + o[_W], vy + o[_W + 1]
        partner = math.hypot(wx, wy)
        worst = 0.0
        for t, gain in self._reach:
            worst = max(worst, t * partner + math.hypot(t * vx + gain * ux, t * vy + gain * uy))
        worst += self.config.margin
        length2 = qx * qx + qy * qy
        for k in self._slots:
            if o[k + 3] < 0.5:
                continue
            # distance of the obstacle centre to the current segment [q, 0] (the agent at the origin)
            ox, oy = o[k], o[k + 1]
            c = min(max((ox * qx + oy * qy) / length2, 0.0), 1.0) if length2 > 1e-300 else 0.0
            if math.hypot(c * qx - ox, c * qy - oy) - worst < o[k + 2]:
                return False
        if self._band > 0.0:
            t, gain = self._reach[0]
            length = math.hypot(qx + t * wx - (t * vx + gain * ux), qy + t * wy - (t * vy + gain * uy))
            if abs(length - self._d) > self._band:
                return False
        return True

    def rows(self, o: list[float], ux: float, uy: float) -> tuple[list[tuple[float, float, float]], bool]:
        """The linearised rows ``g·u ≥ b`` at the proposed action ``u``, and whether ``u`` violates one.

        Coordinates are relative to the agent. An obstacle whose rows hold for *every* action of the disc is
        left out: ``D`` is 1-Lipschitz in each end, so ``D_s ≥ D_0 − s·dt·(‖w‖ + ‖v‖) − ½(s·dt)²·a_max`` bounds
        every step's distance from the current one ``D_0`` (one distance per far obstacle instead of ``H``).
        """
        vx, vy = o[_V], o[_V + 1]
        qx, qy = o[_Q], o[_Q + 1]  # partner relative to the agent
        wx, wy = vx + o[_W], vy + o[_W + 1]  # partner velocity
        margin = self.config.margin
        t_last, gain_last = self._reach[-1]
        reach = t_last * (math.hypot(wx, wy) + math.hypot(vx, vy)) + gain_last
        rows = []
        violated = False
        for j in range(self.task.max_obstacles):
            k = N_FIXED + OBSTACLE_FIELDS * j
            if o[k + 3] < 0.5:
                continue
            ox, oy, radius = o[k], o[k + 1], o[k + 2]
            now, _, n0x, n0y = _closest(qx, qy, 0.0, 0.0, ox, oy)
            if now - reach >= radius + margin:
                continue
            for t, gain in self._reach:
                hx, hy = qx + t * wx, qy + t * wy
                distance, c, nx, ny = _closest(hx, hy, t * vx + gain * ux, t * vy + gain * uy, ox, oy)
                violated = violated or distance < radius + margin
                lx, ly = ux, uy
                if nx * n0x + ny * n0y < 0.0:
                    # The predicted payload has passed the obstacle's centre (it tunnelled through in one step):
                    # the gradient there would push the agent on through. Linearise at the action that retreats
                    # along the current normal instead: still a lower bound (convexity), on the current side.
                    lx, ly = n0x, n0y
                    distance, c, nx, ny = _closest(hx, hy, t * vx + gain * lx, t * vy + gain * ly, ox, oy)
                gx, gy = gain * (1.0 - c) * nx, gain * (1.0 - c) * ny
                rows.append((gx, gy, radius + margin - distance + gx * lx + gy * ly))
        if self._band > 0.0:
            t, gain = self._reach[0]
            dx, dy = qx + t * wx - (t * vx + gain * ux), qy + t * wy - (t * vy + gain * uy)
            length = math.hypot(dx, dy)
            if length > 1e-12:
                # d‖q − p(u)‖/du = −gain·(q − p)/‖q − p‖
                gx, gy = -gain * dx / length, -gain * dy / length
                lin = length - gx * ux - gy * uy
                rows.append((-gx, -gy, lin - self._d - self._band))  # ‖·‖ ≤ d + m
                rows.append((gx, gy, self._d - self._band - lin))  # ‖·‖ ≥ d − m
                violated = violated or abs(length - self._d) > self._band
        return rows, violated


class SafetyFilterWrapper(gym.Wrapper):
    """The filter around the robot's action of ``hrc_env/PayloadCarry-v0`` (RL training behind a shield).

    ``step(action)`` executes the filtered action; ``info["safety_filter"]`` is its status (:data:`PASSED`,
    :data:`PROJECTED` or :data:`INFEASIBLE`) and ``info["filtered_action"]`` the executed action. The agent
    learns on its own actions, so algorithms that need the executed one (off-policy replay) can read it there.

    Args:
        env: A ``PayloadCarry-v0`` env (its ``unwrapped.config`` is the task the filter predicts with).
        settings: The filter's :class:`SafetyFilterConfig` (the robot is filtered).
    """

    def __init__(self, env: gym.Env, config: SafetyFilterConfig | None = None) -> None:
        super().__init__(env)
        config = config or SafetyFilterConfig()
        if config.agent != 1:
            raise ValueError(f"agent must be 1 (the gym env's agent is the robot), got {config.agent!r}")
        self.shield = SafetyFilter(None, config, env.unwrapped.config)  # type: ignore[attr-defined]
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the filter's per-episode counts."""
        obs, info = self.env.reset(**kwargs)
        self.shield.reset()
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step with the filtered action."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        executed = self.shield.filter(self._obs, np.asarray(action, dtype=np.float64))
        obs, reward, terminated, truncated, info = self.env.step(executed.astype(np.float32))
        self._obs = obs
        info = dict(info, safety_filter=self.shield.last_status, filtered_action=executed)
        return obs, reward, terminated, truncated, info
