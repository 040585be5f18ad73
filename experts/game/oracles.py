r"""IPOPT references for the game of :mod:`experts.game.structure` (docs/formulation.md §2, the two oracles).

**Weighted-sum NLP** (valid when one weight α applies to every shared row, β = α). The costs are separable
(``J_i`` depends on ``z_i`` only), so dividing player i's stationarity by its weight ``c_1 = α``,
``c_2 = 1 − α`` shows that the game's KKT system is the KKT system of

    min_z  J_1/α + J_2/(1 − α)   s.t.   h_1 = h_2 = 0,  g_1, g_2 ≥ 0,  g ≥ 0,  s ≥ 0,

with the NLP multipliers ``(μ̂, λ̂, ν)`` mapping to the game's as ``μ_i = c_i μ̂_i``, ``λ_i = c_i λ̂_i`` and
``σ = c_1 ν / w_1`` (``= ν`` for the default weights ``w_1 = α``, ``w_2 = 1 − α``). CasADi's ``nlpsol``
Lagrangian is ``f + lam_gᵀ g``, so ``(μ̂, λ̂, ν) = −lam_g``. The constraints are the game's own (scaled)
rows from :attr:`experts.game.structure.GameStructure.model`, so :meth:`WeightedNLP.to_mcp` gives a point at which
the MCP residual can be evaluated (a check of the F assembly that needs no MCP solver).

**Unilateral deviation** (any weights). With the other player's plan frozen, player i solves its own
optimal-control problem (own dynamics, private and shared constraints); at a GNE, started there, it finds
no lower cost (the definition of a GNE, local for the nonconvex obstacle rows).

Both are built once per ``(N, K, n_p)`` (and player) and take the game's parameter vector at runtime.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from experts.game.model import MODEL_OUTPUTS
from experts.game.structure import GameStructure, build_game

IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-12,
    "ipopt.acceptable_tol": 1e-12,
    "ipopt.constr_viol_tol": 1e-10,
    "ipopt.max_iter": 3000,
    "ipopt.bound_relax_factor": 0.0,
}
"""IPOPT settings of the references: silent and tight. IPOPT relaxes every bound by 1e-8 by default; with the soft
game's penalty slope of 10⁵ that relaxation alone is worth 10⁻³ of cost, so it is switched off."""


@dataclass(frozen=True, eq=False)
class NLPResult:
    """One IPOPT solve.

    Attributes:
        w: Primal solution (the game's primal layout).
        lam_g: IPOPT constraint multipliers (CasADi sign convention).
        cost: Objective value.
        success: IPOPT reported success.
        status: IPOPT's return status.
        solve_time: Wall time [s].
    """

    w: np.ndarray
    lam_g: np.ndarray
    cost: float
    success: bool
    status: str
    solve_time: float


def _solve(solver: ca.Function, bounds: dict[str, np.ndarray], p: np.ndarray, w0: np.ndarray) -> NLPResult:
    start = time.perf_counter()
    out = solver(x0=w0, p=p, **bounds)
    stats = solver.stats()
    return NLPResult(
        w=np.asarray(out["x"]).ravel(),
        lam_g=np.asarray(out["lam_g"]).ravel(),
        cost=float(out["f"]),
        success=bool(stats["success"]),
        status=str(stats["return_status"]),
        solve_time=time.perf_counter() - start,
    )


def _model(structure: GameStructure, w: Any, p: Any) -> dict[str, Any]:
    return dict(zip(MODEL_OUTPUTS, structure.model(w, p), strict=True))


@dataclass(frozen=True, eq=False)
class WeightedNLP:
    """The weighted-sum NLP of one structure (build with :func:`weighted_nlp`).

    Attributes:
        structure: The game it mirrors.
        solver: ``nlpsol`` with parameters ``[p; α]``.
        bounds: ``lbx, ubx, lbg, ubg``.
        build_time: Wall time of the build [s].
    """

    structure: GameStructure
    solver: ca.Function
    bounds: dict[str, np.ndarray]
    build_time: float

    def solve(self, p: np.ndarray, alpha: float, w0: np.ndarray | None = None) -> NLPResult:
        """Solve from ``w0`` (default: the game's initial guess) for the game parameters ``p``."""
        if w0 is None:
            w0 = self.structure.initial_guess(p)[: self.structure.n_primal]
        return _solve(self.solver, self.bounds, np.r_[p, alpha], w0)

    def to_mcp(self, w: np.ndarray, lam_g: np.ndarray, p: np.ndarray, alpha: float) -> np.ndarray:
        """The MCP point ``z`` of an NLP primal-dual pair (see the module docstring)."""
        s = self.structure
        N = s.horizon
        w1 = p[s.p_layout.slice("w1")]
        scale = np.r_[np.full(4 * N, alpha), np.full(4 * N, 1 - alpha)]
        scale = np.r_[scale, np.full(2 * N, alpha), np.full(2 * N, 1 - alpha), alpha / w1]
        return np.r_[w, -scale * lam_g]


@functools.lru_cache(maxsize=16)
def weighted_nlp(
    horizon: int = 10, n_obstacles: int = 0, segment_samples: int = 10, soft_obstacles: bool = False
) -> WeightedNLP:
    """Build (cached) the weighted-sum NLP mirroring :func:`experts.game.structure.build_game`."""
    start = time.perf_counter()
    s = build_game(horizon, n_obstacles, segment_samples, soft_obstacles)
    w, p, alpha = ca.SX.sym("w", s.n_primal), ca.SX.sym("p", s.p_layout.size), ca.SX.sym("alpha")
    m = _model(s, w, p)
    g = ca.vertcat(m["h1"], m["h2"], m["g1"], m["g2"], m["g"])
    nlp = {"x": w, "p": ca.vertcat(p, alpha), "f": m["J1"] / alpha + m["J2"] / (1 - alpha), "g": g}
    solver = ca.nlpsol("weighted_nlp", "ipopt", nlp, IPOPT_OPTIONS)
    n_eq, N = 8 * s.horizon, s.horizon
    lbx = np.r_[np.full(12 * N, -np.inf), np.zeros(s.n_primal - 12 * N)]  # the slacks s (and t) are ≥ 0
    bounds = {
        "lbx": lbx,
        "ubx": np.full(s.n_primal, np.inf),
        "lbg": np.zeros(g.shape[0]),
        "ubg": np.r_[np.zeros(n_eq), np.full(g.shape[0] - n_eq, np.inf)],
    }
    return WeightedNLP(s, solver, bounds, time.perf_counter() - start)


# ============================================================================================ deviation
@dataclass(frozen=True, eq=False)
class DeviationResult:
    """Player i's best response to the other's frozen plan, started at the equilibrium.

    Attributes:
        player: 1 (human) or 2 (robot).
        moved: ``‖w_i* − w_i‖∞`` between the best response and the equilibrium plan.
        cost_equilibrium: ``J_i`` at the equilibrium.
        cost_deviation: ``J_i`` at the best response.
        nlp: The IPOPT result.
    """

    player: int
    moved: float
    cost_equilibrium: float
    cost_deviation: float
    nlp: NLPResult

    @property
    def improvement(self) -> float:
        """Relative cost decrease ``(J_eq − J_dev) / max(1, |J_eq|)`` (≤ ~0 at a GNE)."""
        return (self.cost_equilibrium - self.cost_deviation) / max(1.0, abs(self.cost_equilibrium))


def _own_indices(structure: GameStructure, player: int) -> np.ndarray:
    lay = structure.z_layout
    names = ["x1", "v1", "a1"] if player == 1 else ["x2", "v2", "a2", "s", *(["t"] if structure.soft_obstacles else [])]
    return np.concatenate([np.arange(structure.n_primal)[lay.slice(name)] for name in names])


@functools.lru_cache(maxsize=16)
def _deviation_solver(key: tuple[int, int, int, bool], player: int) -> tuple[ca.Function, dict[str, np.ndarray]]:
    s = build_game(*key)
    own = _own_indices(s, player)
    other = np.setdiff1d(np.arange(s.n_primal), own)
    w_own, w_other = ca.SX.sym("w_own", len(own)), ca.SX.sym("w_other", len(other))
    p = ca.SX.sym("p", s.p_layout.size)
    w = ca.SX.zeros(s.n_primal)
    w[own.tolist()], w[other.tolist()] = w_own, w_other
    m = _model(s, w, p)
    g = ca.vertcat(m[f"h{player}"], m[f"g{player}"], m["g"])
    nlp = {"x": w_own, "p": ca.vertcat(p, w_other), "f": m[f"J{player}"], "g": g}
    solver = ca.nlpsol(f"deviation_{player}", "ipopt", nlp, IPOPT_OPTIONS)
    n_eq = 4 * s.horizon
    lbx = np.full(len(own), -np.inf)
    if player == 2:  # the slacks s (and t) follow the robot's 6N trajectory entries x2, v2, a2
        lbx[6 * s.horizon :] = 0.0
    bounds = {
        "lbx": lbx,
        "ubx": np.full(len(own), np.inf),
        "lbg": np.zeros(g.shape[0]),
        "ubg": np.r_[np.zeros(n_eq), np.full(g.shape[0] - n_eq, np.inf)],
    }
    return solver, bounds


def unilateral_deviation(structure: GameStructure, z: np.ndarray, p: np.ndarray, player: int) -> DeviationResult:
    """Solve player ``player``'s problem with the other's plan in ``z`` frozen, started at ``z``.

    Args:
        structure: The game.
        z: An equilibrium candidate (only its primal part is used).
        p: Its parameters.
        player: 1 (human) or 2 (robot).
    """
    if player not in (1, 2):
        raise ValueError(f"player must be in {{1, 2}}, got {player!r}")
    solver, bounds = _deviation_solver(structure.key, player)
    w = np.asarray(z, dtype=float)[: structure.n_primal]
    own = _own_indices(structure, player)
    other = np.setdiff1d(np.arange(structure.n_primal), own)
    result = _solve(solver, bounds, np.r_[p, w[other]], w[own])
    cost = float(_model(structure, w, p)[f"J{player}"])
    moved = float(np.max(np.abs(result.w - w[own])))
    return DeviationResult(player, moved, cost, result.cost, result)
