r"""The two-player non-normalized GNE of the payload task as a parametric MCP (docs/formulation.md §1–2).

Players ``i = 1`` (human) and ``i = 2`` (robot) plan over ``N`` steps from the measured state at ``k = 0``
(a parameter, not a decision). Player ``i`` decides ``z_i = {x_i(k), v_i(k)}_{k=1..N} ∪ {a_i(k)}_{k=0..N−1}``;
the robot also owns the band slack ``s(k) ≥ 0``, ``k = 1..N``. Every equation comes from
:mod:`hrc_env.dynamics` (the one model): ``h_i`` are the dynamics (:func:`~hrc_env.dynamics.step`),
``g_i ≥ 0`` the private speed and acceleration discs, ``g ≥ 0`` the shared constraints (payload band with
the robot's slack, sampled payload–obstacle clearance). The costs are

    J_1 = Σ_{k=1..N} ‖x_1(k) − x_1,f‖² + λ_a Σ_{k=0..N−1} ‖a_1(k)‖²
    J_2 = Σ_{k=1..N} ‖x_2(k) − x_2,f‖² + λ_a Σ_{k=0..N−1} ‖a_2(k)‖² + λ_s Σ_{k=1..N} s(k)².

Sign convention (all inequalities ``≥ 0``, all multipliers of inequalities ``≥ 0``)::

    L_i = J_i − μ_iᵀ h_i − λ_iᵀ g_i − (w_i ⊙ σ)ᵀ g,     σ ≥ 0 one multiplier per shared row.

The non-normalized GNE (paper "Non-Normalized Vs Normalized GNE", σ_1 = A_1 σ, σ_2 = A_2 σ with diagonal
positive ``A_i``; Theorem 1 of Pustilnik & Borrelli, "pustilnik2025generalized" in the paper) uses the
per-row weights ``w_1 = α, w_2 = 1 − α`` on the band rows and ``w_1 = β, w_2 = 1 − β`` on the obstacle
rows (β = α by default; α = β = ½ is Rosen's normalized GNE). The weights are runtime parameters, so any
positive pair per shared row (the general diagonal ``A_i``) is allowed. Stacking both players' KKT
conditions gives the MCP in ``z = [z_1; z_2; s; μ_1; μ_2; λ_1; λ_2; σ]``::

    ∇_{z_i} L_i = 0          (free, RowKind.STATIONARITY)
    0 ≤ s ⊥ ∂L_2/∂s ≥ 0      (RowKind.COMPLEMENTARITY)
    h_1 = 0, h_2 = 0         (μ free, RowKind.EQUALITY)
    0 ≤ λ_i ⊥ g_i ≥ 0,  0 ≤ σ ⊥ g ≥ 0   (RowKind.COMPLEMENTARITY)

By Theorem 1, a solution is a GNE when a constraint qualification holds and each player's problem is
locally convex enough for its KKT point to be a minimum (the obstacle rows are nonconvex: the equilibrium
is local, checked by the unilateral-deviation oracle in :mod:`experts.game.oracles`).

Scaling (it changes only the multipliers, never the equilibrium): the dynamics rows are divided by ``dt``
(units m/s and m/s²); the band rows by ``2d`` and an obstacle's rows by ``2r`` (so ``(‖Δ‖² − ρ²)/(2ρ) ≈
‖Δ‖ − ρ`` near the boundary, in metres); the speed and acceleration discs by ``2·v_max,i`` and
``2·a_max,i``. The slack stays in m² as in docs/formulation.md §1. Absent obstacle slots (mask 0) become the constant
row ``1 ≥ 0``, so their multipliers are 0.

The structure depends only on ``(N, K, n_p)`` and is built once (:func:`build_game`, cached); the state,
targets, obstacles (with their mask), weights, λ_a, λ_s, dt, d, ε, v_max and a_max are all parameters.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from experts.game.model import (
    MODEL_OUTPUTS,
    Layout,
    check_count,
    finite_array,
    inf_norm,
    model_rows,
    obstacle_array,
    parameter_layout,
    primal_layout,
    z_layout,
)
from experts.game.slack import ObstacleSlack
from experts.mcp import MCPProblem, RowKind
from hrc_env import dynamics
from hrc_env.config import TaskConfig, as_pair, check_positive, check_range


@dataclass(frozen=True, eq=False)
class GameStructure:
    """The compiled game for one ``(N, K, n_p)``; build it with :func:`build_game` (cached).

    Attributes:
        horizon: ``N``.
        n_obstacles: Obstacle slots ``K`` (absent slots are masked out at runtime).
        segment_samples: ``n_p`` (``n_p + 1`` payload points per obstacle and step).
        soft_obstacles: Whether the robot owns an obstacle slack ``t (K, N)`` (:mod:`experts.game.slack`).
        problem: The MCP handed to :class:`experts.mcp.solver.MCPSolver`.
        model: ``Function(w, p) → (J1, J2, h1, h2, g1, g2, g)``, the primal model (for the oracles).
        residual_function: ``Function(z, p) → F``.
        z_layout: Blocks of ``z``.
        p_layout: Blocks of ``p``.
        build_time: Wall time of the build [s].
    """

    horizon: int
    n_obstacles: int
    segment_samples: int
    soft_obstacles: bool
    problem: MCPProblem
    model: ca.Function
    residual_function: ca.Function
    z_layout: Layout
    p_layout: Layout
    build_time: float

    @property
    def key(self) -> tuple[int, int, int, bool]:
        """``(N, K, n_p, soft_obstacles)``, what the structure depends on (the arguments of :func:`build_game`)."""
        return self.horizon, self.n_obstacles, self.segment_samples, self.soft_obstacles

    def __reduce__(self) -> tuple[Any, tuple[int, int, int, bool]]:
        """Pickle as its key: unpickling calls :func:`build_game`, which returns the cached structure.

        CasADi's symbols cannot be pickled, and a structure is a function of its key. A solution or an expert
        that refers to it can then be pickled, e.g. in a training checkpoint.
        """
        return build_game, self.key

    @property
    def n(self) -> int:
        """Number of MCP variables."""
        return self.problem.n

    @property
    def n_primal(self) -> int:
        """Number of primal variables ``13N`` (``13N + K·N`` with soft obstacles)."""
        return self.problem.n_primal

    @property
    def n_shared(self) -> int:
        """Number of shared rows ``m0 = 2N + K·N·(n_p+1)``."""
        return 2 * self.horizon + self.n_obstacles * self.horizon * (self.segment_samples + 1)

    # ---------------------------------------------------------------------------------------- parameters
    def parameters(
        self,
        x0: Any,
        targets: Any,
        obstacles: Any,
        alpha: float,
        beta: float | None = None,
        *,
        config: TaskConfig | None = None,
        dt: float | None = None,
        payload_length: float | None = None,
        band_tolerance: float | None = None,
        lambda_a: float | None = None,
        lambda_s: float | None = None,
        v_max: float | tuple[float, float] | None = None,
        a_max: float | tuple[float, float] | None = None,
        weights: tuple[Any, Any] | None = None,
        obstacle_slack: ObstacleSlack | None = None,
    ) -> np.ndarray:
        """Validate the arguments of one solve and pack them into ``p``.

        Args:
            x0: ``(2, 4)`` initial states, rows human, robot; ``px, py, vx, vy`` [m, m/s].
            targets: ``(2, 2)`` target positions [m].
            obstacles: ``(M, 3)`` discs ``cx, cy, r`` with ``M ≤ K``; the other slots are masked out [m].
            alpha: Band weight α ∈ (0, 1) of the human (the robot gets 1 − α).
            beta: Obstacle weight β ∈ (0, 1); ``None`` means α.
            config: The task: dt, d, ε, the limits and the cost weights (``None``: :class:`TaskConfig()`). The
                keyword arguments below override single values of it.
            dt: Sampling period [s].
            payload_length: ``d`` [m].
            band_tolerance: ``ε ∈ (0, d)`` [m].
            lambda_a: Acceleration weight (> 0).
            lambda_s: Slack weight (> 0).
            v_max: Speed limits (human, robot) or one scalar [m/s].
            a_max: Acceleration limits (human, robot) or one scalar [m/s²].
            weights: Optional ``(w_1, w_2)``, positive per-shared-row weights of shape ``(m0,)`` in the
                order of ``σ`` (the paper's diagonal ``A_i``); they override α and β.
            obstacle_slack: The slack weights of a soft structure (``None``: :class:`ObstacleSlack()`); a hard
                structure rejects them.

        Returns:
            The parameter vector ``p``.

        Raises:
            ValueError: naming the argument and its allowed range.
        """
        task = config if config is not None else TaskConfig()
        if not isinstance(task, TaskConfig):
            raise TypeError(f"config must be a TaskConfig, got {type(config).__name__}")
        dt = task.dt if dt is None else dt
        payload_length = task.payload_length if payload_length is None else payload_length
        band_tolerance = task.band_tolerance if band_tolerance is None else band_tolerance
        lambda_a = task.cost.lambda_a if lambda_a is None else lambda_a
        lambda_s = task.cost.lambda_s if lambda_s is None else lambda_s
        v_max = task.v_max if v_max is None else v_max
        a_max = task.a_max if a_max is None else a_max
        N, K = self.horizon, self.n_obstacles
        x0 = finite_array("x0", x0, (2, 4))
        targets = finite_array("targets", targets, (2, 2))
        obs = obstacle_array(obstacles, K)
        check_range("alpha", alpha, 0.0, 1.0)
        beta = alpha if beta is None else beta
        check_range("beta", beta, 0.0, 1.0)
        for name, value in (("dt", dt), ("payload_length", payload_length)):
            check_positive(name, value)
        for name, value in (("lambda_a", lambda_a), ("lambda_s", lambda_s)):
            check_positive(name, value)
        check_range("band_tolerance", band_tolerance, 0.0, payload_length)
        p = np.zeros(self.p_layout.size)
        lay = self.p_layout
        p[lay.slice("x0")], p[lay.slice("targets")] = x0.ravel(), targets.ravel()
        padded = np.tile([0.0, 0.0, 1.0], (K, 1))
        padded[: len(obs)] = obs
        p[lay.slice("obstacles")] = padded.ravel()
        p[lay.slice("mask")] = np.arange(K) < len(obs)
        if weights is None:  # α and β are checked, so the weights are in (0, 1)
            w1 = p[lay.slice("w1")]
            w1[: 2 * N], w1[2 * N :] = alpha, beta
            p[lay.slice("w2")] = 1.0 - w1
        else:
            for name, value in zip(("w1", "w2"), weights, strict=True):
                w = finite_array(f"weights[{name}]", value, (self.n_shared,))
                if np.any(w <= 0):
                    raise ValueError(f"weights[{name}] must be in (0, inf) elementwise, got min {w.min()!r}")
                p[lay.slice(name)] = w
        scalars = dict(lambda_a=lambda_a, lambda_s=lambda_s, dt=dt, d=payload_length, eps=band_tolerance)
        for name, value in scalars.items():
            p[lay.slice(name)] = value
        p[lay.slice("v_max")], p[lay.slice("a_max")] = as_pair("v_max", v_max), as_pair("a_max", a_max)
        if obstacle_slack is not None and not isinstance(obstacle_slack, ObstacleSlack):
            raise TypeError(f"obstacle_slack must be an ObstacleSlack, got {type(obstacle_slack).__name__}")
        if self.soft_obstacles:
            slack = obstacle_slack if obstacle_slack is not None else ObstacleSlack()
            p[lay.slice("lambda_o")], p[lay.slice("lambda_o2")] = slack.weight, slack.quadratic
        elif obstacle_slack is not None:
            raise ValueError("obstacle_slack needs a soft structure (build_game(..., soft_obstacles=True))")
        return p

    # ---------------------------------------------------------------------------------------- unpacking
    def trajectories(self, z: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """The trajectories of a ``z`` (or of a primal ``w``) with its ``p``.

        Returns:
            ``positions (2, N+1, 2)`` and ``velocities (2, N+1, 2)`` including ``k = 0``,
            ``accelerations (2, N, 2)``, ``slack (N,)`` and ``obstacle_slack (K, N)`` (zeros in a hard structure).
        """
        x0, zl = self.p_layout.get(p, "x0"), self.z_layout
        out = {}
        for key, name, start in (("positions", "x", x0[:, None, :2]), ("velocities", "v", x0[:, None, 2:])):
            rest = np.stack([zl.get(z, f"{name}1"), zl.get(z, f"{name}2")])
            out[key] = np.concatenate([start, rest], axis=1)
        out["accelerations"] = np.stack([zl.get(z, "a1"), zl.get(z, "a2")])
        out["slack"] = zl.get(z, "s")
        soft = self.soft_obstacles
        out["obstacle_slack"] = zl.get(z, "t") if soft else np.zeros((self.n_obstacles, self.horizon))
        return out

    def multipliers(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Multipliers by group, for the scaled rows described in the module docstring.

        Returns:
            ``dynamics (2, N, 4)``, ``speed (2, N)``, ``acceleration (2, N)``, ``band (N, 2)`` and
            ``obstacle (K, N, n_p+1)`` (σ; player i's own shared multipliers are ``w_i ⊙ σ``).
        """
        zl = self.z_layout
        lam = np.stack([zl.get(z, "lam1"), zl.get(z, "lam2")])
        return {
            "dynamics": np.stack([zl.get(z, "mu1"), zl.get(z, "mu2")]),
            "speed": lam[:, 0],
            "acceleration": lam[:, 1],
            "band": zl.get(z, "band"),
            "obstacle": zl.get(z, "obstacle"),
        }

    # ---------------------------------------------------------------------------------------- guesses
    def initial_guess(self, p: np.ndarray) -> np.ndarray:
        """Constant-velocity rollout from ``x0`` (zero acceleration, zero slack, zero multipliers)."""
        N, zl = self.horizon, self.z_layout
        x0, dt = self.p_layout.get(p, "x0"), float(p[self.p_layout.slice("dt")][0])
        z = np.zeros(self.n)
        steps = np.arange(1, N + 1)[:, None]
        for i in (1, 2):
            z[zl.slice(f"x{i}")] = (x0[i - 1, :2] + dt * steps * x0[i - 1, 2:]).ravel()
            z[zl.slice(f"v{i}")] = np.tile(x0[i - 1, 2:], N)
        return z

    def shift(self, z: np.ndarray, dt: float) -> np.ndarray:
        """Warm start for the next step: every block advanced by one step, the last step repeated.

        Positions and velocities are advanced with the repeated last acceleration through
        :func:`hrc_env.dynamics.step`, so the shifted primal satisfies the dynamics from the predicted
        ``x(1)``; multipliers and the slack repeat their last step.
        """
        z = np.asarray(z, dtype=float)
        out = z[self._shift_source]
        last = self._last_steps
        for i in (1, 2):
            x, v, a = (z[last[f"{name}{i}"]] for name in ("x", "v", "a"))
            out[last[f"x{i}"]], out[last[f"v{i}"]] = dynamics.step(x, v, a, dt)
        return out

    @functools.cached_property
    def _shift_source(self) -> np.ndarray:
        """The gather of :meth:`shift`: ``shift(z)[j] = z[source[j]]`` except the last positions and velocities.

        Each block's step ``k`` takes step ``k + 1`` and its last step repeats: one gather instead of a loop over
        the blocks on every step.
        """
        zl = self.z_layout
        source = np.arange(self.n)
        axis_of = {"x1": 0, "v1": 0, "x2": 0, "v2": 0, "a1": 0, "a2": 0, "mu1": 0, "mu2": 0, "lam1": 1, "lam2": 1,
                   "band": 0, "obstacle": 1, "s": 0}  # fmt: skip  # the axis of the horizon in each block
        if self.soft_obstacles:
            axis_of["t"] = 1
        for name, axis in axis_of.items():
            index = zl.index(name)
            moved = np.concatenate([np.delete(index, 0, axis), np.take(index, [-1], axis)], axis)
            source[zl.slice(name)] = moved.ravel()
        source.setflags(write=False)
        return source

    @functools.cached_property
    def _last_steps(self) -> dict[str, np.ndarray]:
        """The flat indices of the last step of each player's positions, velocities and accelerations."""
        return {f"{name}{i}": self.z_layout.index(f"{name}{i}")[-1] for name in ("x", "v", "a") for i in (1, 2)}

    def embed(self, z: np.ndarray, source: GameStructure) -> np.ndarray:
        """``z`` of ``source`` (same ``N, K, n_p``) in this structure's layout; blocks it lacks are zero.

        It carries a hard solution into the soft game (zero obstacle slack) and back (slack dropped), so either
        can warm-start the other.
        """
        if source.key[:3] != self.key[:3]:
            raise ValueError(f"source must have the same (N, K, n_p)={self.key[:3]}, got {source.key[:3]}")
        out = np.zeros(self.n)
        for name in self.z_layout.offsets:
            if name in source.z_layout.offsets:
                out[self.z_layout.slice(name)] = np.asarray(z, dtype=float)[source.z_layout.slice(name)]
        return out

    # ---------------------------------------------------------------------------------------- residuals
    def residual_vector(self, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``F(z; p)`` as a numpy vector."""
        return np.asarray(self.residual_function(z, p)).ravel()

    def residuals(self, z: np.ndarray, p: np.ndarray) -> dict[str, float]:
        """∞-norm residuals of ``z`` (definitions of :class:`experts.mcp.solver.MCPResult`).

        Returns:
            ``natural`` (``‖z − mid(l, u, z − F)‖``), ``stationarity`` (STATIONARITY rows), ``feasibility``
            (EQUALITY rows, ``g < 0``, ``∂L_2/∂s < 0`` and bound violations of ``z``) and
            ``complementarity`` (``min((z − l)₊, F₊)`` on COMPLEMENTARITY rows).
        """
        F, z = self.residual_vector(z, p), np.asarray(z, dtype=float)
        lower, kind = self.problem.lower, self.problem.row_kind
        comp = kind == RowKind.COMPLEMENTARITY
        natural = z - np.clip(z - F, lower, self.problem.upper)
        feasibility = [
            np.abs(F[kind == RowKind.EQUALITY]),
            np.maximum(-F[comp], 0.0),
            np.maximum(lower - z, 0),
        ]
        return {
            "natural": inf_norm(natural),
            "stationarity": inf_norm(F[kind == RowKind.STATIONARITY]),
            "feasibility": inf_norm(np.concatenate(feasibility)),
            "complementarity": inf_norm(np.minimum(np.maximum(z[comp], 0.0), np.maximum(F[comp], 0.0))),
        }


def build_game(
    horizon: int = 10, n_obstacles: int = 0, segment_samples: int = 10, soft_obstacles: bool = False
) -> GameStructure:
    """Build (once per ``(N, K, n_p, soft_obstacles)``, cached) the symbolic MCP of the game.

    Args:
        horizon: ``N ≥ 1``.
        n_obstacles: Obstacle slots ``K ≥ 0``.
        segment_samples: ``n_p ≥ 1``.
        soft_obstacles: Give the robot the obstacle slack of :mod:`experts.game.slack` (``False``: the
            paper's hard constraint).

    Returns:
        The structure; the same object for the same arguments.
    """
    N = check_count("horizon", horizon, 1)
    K = check_count("n_obstacles", n_obstacles, 0)
    n_p = check_count("segment_samples", segment_samples, 1)
    if not isinstance(soft_obstacles, bool | np.bool_):
        raise ValueError(f"soft_obstacles must be a bool (True or False), got {soft_obstacles!r}")
    return _build(N, K, n_p, bool(soft_obstacles))


@functools.lru_cache(maxsize=64)
def _build(N: int, K: int, n_p: int, soft: bool) -> GameStructure:
    """:func:`build_game` on validated arguments, cached on their normalised values (one object per structure)."""
    start = time.perf_counter()
    zl, pl = z_layout(N, K, n_p, soft), parameter_layout(N, K, n_p, soft)
    blocks = {name: ca.SX.sym(name, math.prod(shape)) for name, (_, shape) in zl.offsets.items()}
    z, p = ca.vertcat(*blocks.values()), ca.SX.sym("p", pl.size)
    n_primal = primal_layout(N, K, soft).size
    w = z[:n_primal]
    m = model_rows(w, p, N, K, n_p, soft)
    w1, w2 = p[pl.slice("w1")], p[pl.slice("w2")]
    sigma = ca.vertcat(blocks["band"], blocks["obstacle"])
    lagrangians = [
        m[f"J{i}"]
        - ca.dot(blocks[f"mu{i}"], m[f"h{i}"])
        - ca.dot(blocks[f"lam{i}"], m[f"g{i}"])
        - ca.dot(wi * sigma, m["g"])
        for i, wi in ((1, w1), (2, w2))
    ]
    z1 = ca.vertcat(blocks["x1"], blocks["v1"], blocks["a1"])
    z2 = ca.vertcat(blocks["x2"], blocks["v2"], blocks["a2"])
    F = ca.vertcat(
        ca.gradient(lagrangians[0], z1),
        ca.gradient(lagrangians[1], z2),
        ca.gradient(lagrangians[1], blocks["s"]),
        *([ca.gradient(lagrangians[1], blocks["t"])] if soft else []),
        m["h1"],
        m["h2"],
        m["g1"],
        m["g2"],
        m["g"],
    )
    n_free, n_dyn = 12 * N, 8 * N
    lower = np.r_[
        np.full(n_free, -np.inf), np.zeros(n_primal - n_free), np.full(n_dyn, -np.inf),
        np.zeros(zl.size - n_primal - n_dyn),
    ]  # fmt: skip
    kinds = np.full(zl.size, int(RowKind.COMPLEMENTARITY))
    kinds[:n_free], kinds[n_primal : n_primal + n_dyn] = RowKind.STATIONARITY, RowKind.EQUALITY
    problem = MCPProblem(z=z, p=p, F=F, lower=lower, upper=np.full(zl.size, np.inf), row_kind=kinds, n_primal=n_primal)
    model = ca.Function("game_model", [w, p], [m[name] for name in MODEL_OUTPUTS], ["w", "p"], list(MODEL_OUTPUTS))
    residual = ca.Function("game_F", [z, p], [F], ["z", "p"], ["F"])
    return GameStructure(N, K, n_p, soft, problem, model, residual, zl, pl, time.perf_counter() - start)


build_game.cache_info = _build.cache_info  # type: ignore[attr-defined]
build_game.cache_clear = _build.cache_clear  # type: ignore[attr-defined]
