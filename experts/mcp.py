"""Mixed complementarity problems and their solver.

``MCPProblem`` is what a model (``experts.game``) hands over; ``MCPSolver`` is built once per problem and
solved many times: semismooth Newton (warm starts), a primal-dual interior point (:mod:`experts.interior`,
cold starts) or the measured combination ``method="auto"`` (see :class:`MCPSolver`).

A box-constrained MCP with parameters ``p``: find ``z ∈ [l, u]`` such that for every ``i``

    z_i = l_i  ⇒  F_i(z; p) ≥ 0,     l_i < z_i < u_i  ⇒  F_i(z; p) = 0,     z_i = u_i  ⇒  F_i(z; p) ≤ 0.

Free variables have ``l_i = −∞, u_i = +∞`` (so ``F_i = 0``); a multiplier ``λ ≥ 0`` of a constraint
``g(z) ≥ 0`` has ``l_i = 0, u_i = +∞`` and ``F_i = g``. The natural (min-map) residual is
``z − mid(l, u, z − F(z))`` and convergence means its ∞-norm is ≤ ``tol`` (1e-6 by default).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from experts._kernels import Kernel, compile_kernels
from experts.interior import InteriorPoint, InteriorSets, InteriorSettings, Polisher, build_interior_functions


class RowKind(enum.IntEnum):
    """What a row of ``F`` means, so residuals can be reported separately."""

    STATIONARITY = 0
    """Gradient of a player's Lagrangian with respect to a free primal variable (``F_i = 0``)."""
    EQUALITY = 1
    """An equality constraint (dynamics), paired with its free multiplier (``F_i = 0``)."""
    COMPLEMENTARITY = 2
    """A bounded variable and its function: a multiplier with its constraint, or a bounded primal with its
    Lagrangian gradient (``0 ≤ z_i ⊥ F_i ≥ 0`` for ``l = 0, u = ∞``)."""


@dataclass(frozen=True)
class MCPProblem:
    """A parametric box MCP, given symbolically (CasADi SX).

    Attributes:
        z: Decision symbol, a dense ``(n, 1)`` SX column.
        p: Parameter symbol, a dense ``(n_p, 1)`` SX column.
        F: Expression of ``F(z; p)``, ``(n, 1)``, built from ``z`` and ``p``.
        lower: Lower bounds ``l`` (``(n,)``, ``-inf`` allowed).
        upper: Upper bounds ``u`` (``(n,)``, ``+inf`` allowed).
        row_kind: ``(n,)`` array of :class:`RowKind` values.
        n_primal: The first ``n_primal`` entries of ``z`` are primal variables, the rest are multipliers.
    """

    z: ca.SX
    p: ca.SX
    F: ca.SX
    lower: np.ndarray
    upper: np.ndarray
    row_kind: np.ndarray
    n_primal: int

    def __post_init__(self) -> None:
        n = int(self.z.shape[0])
        if self.z.shape[1] != 1 or not self.z.is_dense() or not self.z.is_valid_input():
            raise ValueError(f"z must be a dense (n, 1) column of pure SX symbols, got shape {self.z.shape}")
        if self.p.shape[1] != 1 or not self.p.is_dense() or not self.p.is_valid_input():
            raise ValueError(f"p must be a dense (n_p, 1) column of pure SX symbols, got shape {self.p.shape}")
        if tuple(self.F.shape) != (n, 1):
            raise ValueError(f"F must have shape ({n}, 1) like z, got {tuple(self.F.shape)}")
        for name in ("lower", "upper", "row_kind"):
            array = np.array(getattr(self, name), dtype=int if name == "row_kind" else float).reshape(-1)
            if array.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {np.shape(getattr(self, name))}")
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)) or np.any(self.lower > self.upper):
            raise ValueError("lower and upper must be non-NaN with lower <= upper elementwise")
        if np.any(self.lower == np.inf) or np.any(self.upper == -np.inf):
            raise ValueError("lower must be in [-inf, inf) and upper in (-inf, inf]")
        if not np.all(np.isin(self.row_kind, [k.value for k in RowKind])):
            raise ValueError(f"row_kind must hold RowKind values {[int(k) for k in RowKind]}")
        if isinstance(self.n_primal, bool) or not 0 <= int(self.n_primal) <= n:
            raise ValueError(f"n_primal must be an integer in [0, {n}], got {self.n_primal!r}")
        try:
            ca.Function("check", [self.z, self.p], [self.F])
        except RuntimeError as error:
            raise ValueError(f"F must depend on z and p only: {error}") from error

    @property
    def n(self) -> int:
        """Number of variables (and rows)."""
        return int(self.z.shape[0])

    @property
    def n_param(self) -> int:
        """Number of parameters."""
        return int(self.p.shape[0])


# ============================================================================================ options & result
_LINEAR_SOLVERS = ("qr", "csparse", "lapacklu", "lapackqr", "mumps")
METHODS = ("auto", "semismooth", "interior")


@dataclass(frozen=True)
class SolverOptions:
    """Options of :class:`MCPSolver`; validated on construction.

    Attributes:
        tol: Convergence tolerance on the ∞-norm of the natural residual, in ``(0, 1)``.
        max_iter: Maximum number of Newton iterations of one solve, all methods and fallbacks together, in
            ``[1, 10⁵]`` (a semismooth run alone also stops at ``stall_iter`` without progress).
        penalty: Weight ``λ ∈ (0, 1]`` of the penalised Fischer–Burmeister function
            ``λ·φ_FB + (1 − λ)·a₊b₊`` (``1`` is the plain FB function).
        armijo: Armijo constant ``σ ∈ (0, 0.5)`` of the line search.
        backtrack: Step contraction ``β ∈ (0, 1)`` of the line search.
        max_backtracks: Maximum contractions per line search, in ``[1, 200]``.
        memory: Length ``M ∈ [1, 50]`` of the non-monotone (Grippo–Lampariello–Lucidi) reference; 1 is
            monotone.
        stall_iter: Iterations without a 1 % decrease of the best merit before stopping as STALLED.
        descent_rho: ``ρ > 0`` of the descent test ``∇ψᵀd ≤ −ρ‖d‖^q`` (``q = 2.1``).
        regularization: Shift ``δ = reg·min(1, ‖Φ‖)`` added to the bounded rows of the Newton matrix, in
            ``[0, 1)``; it regularises duplicated constraint rows (non-normalised GNE multipliers).
        lm_min: Least Levenberg–Marquardt damping of the fallback step, in ``(0, lm_max]``.
        lm_max: Largest Levenberg–Marquardt damping, in ``[lm_min, inf)``.
        linear_solver: CasADi plugin for the (unsymmetric) Newton systems; the built-in sparse ``qr``
            measured fastest here (55 µs for n = 410 against 2.9 ms for ``csparse``) and is code-generated.
        codegen: Compile the iteration functions to C with gcc (cached on disk); falls back to the
            interpreted CasADi functions if compilation fails.
        cache_dir: Directory of compiled code; ``None`` uses ``$HRC_MCP_CACHE`` or ``~/.cache/hrc_game/mcp``.
        method: ``"semismooth"`` (the penalised Fischer–Burmeister Newton method), ``"interior"`` (the
            primal-dual interior-point method of :mod:`experts.interior`, polished) or ``"auto"``: interior
            point for cold starts and semismooth Newton for warm starts, each falling back to the other (see
            :class:`MCPSolver` for the measurements behind it).
        ip_max_iter: Maximum interior-point iterations per attempt, in ``[1, 10⁵]``.
        ip_proximal: Proximal shift ``δ_w ≥ 0`` on the stationarity rows of the interior-point matrix.
        ip_mu0: Initial barrier parameter ``μ₀ > 0`` (also the centring of the initial multipliers).
        ip_switch: Natural residual at which the interior point hands over to the polish, in ``(0, 1)``.
        polish_steps: Min-map Newton polish steps after a phase ends near a solution, in ``[0, 100]``.
        polish_from: Largest natural residual from which a failed semismooth solve is polished, in ``(0, inf)``.
        polish_shift: Levenberg–Marquardt damping of the polish, relative to the natural residual, in ``(0, inf)``.
        cold_semismooth_iter: ``"auto"`` cold starts first try this many semismooth iterations (0: none): where
            they suffice they keep the semismooth method's equilibrium (the interior point, which has no
            second-order safeguard, can end at a KKT point that is not a player's local minimum).
    """

    tol: float = 1e-6
    max_iter: int = 1000
    penalty: float = 0.95
    armijo: float = 1e-4
    backtrack: float = 0.5
    max_backtracks: int = 40
    memory: int = 4
    stall_iter: int = 40
    descent_rho: float = 1e-10
    regularization: float = 1e-4
    lm_min: float = 1e-10
    lm_max: float = 1e-1
    linear_solver: str = "qr"
    codegen: bool = True
    cache_dir: str | None = None
    method: str = "auto"
    ip_max_iter: int = 150
    ip_proximal: float = 0.1
    ip_retry: tuple[float, ...] = (1.0, 3.0)
    ip_mu0: float = 0.1
    ip_switch: float = 1e-5
    polish_steps: int = 5
    polish_from: float = 1e-3
    polish_shift: float = 1e-2
    cold_semismooth_iter: int = 25

    def __post_init__(self) -> None:
        _check_open("tol", self.tol, 0.0, 1.0)
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        _check_int("ip_max_iter", self.ip_max_iter, 1, 100_000)
        if not (isinstance(self.ip_proximal, float | int) and 0.0 <= self.ip_proximal < math.inf):
            raise ValueError(f"ip_proximal must be in [0, inf), got {self.ip_proximal!r}")
        if not isinstance(self.ip_retry, tuple) or not all(
            isinstance(v, float | int) and not isinstance(v, bool) and 0.0 <= v < math.inf for v in self.ip_retry
        ):
            raise ValueError(f"ip_retry must be a tuple of proximal shifts in [0, inf), got {self.ip_retry!r}")
        _check_open("ip_mu0", self.ip_mu0, 0.0, math.inf)
        _check_open("ip_switch", self.ip_switch, 0.0, 1.0)
        _check_int("polish_steps", self.polish_steps, 0, 100)
        _check_open("polish_from", self.polish_from, 0.0, math.inf)
        _check_open("polish_shift", self.polish_shift, 0.0, math.inf)
        _check_int("cold_semismooth_iter", self.cold_semismooth_iter, 0, 100_000)
        _check_int("max_iter", self.max_iter, 1, 100_000)
        _check_open("penalty", self.penalty, 0.0, 1.0, closed_high=True)
        _check_open("armijo", self.armijo, 0.0, 0.5)
        _check_open("backtrack", self.backtrack, 0.0, 1.0)
        _check_int("max_backtracks", self.max_backtracks, 1, 200)
        _check_int("memory", self.memory, 1, 50)
        _check_int("stall_iter", self.stall_iter, 1, 100_000)
        _check_open("descent_rho", self.descent_rho, 0.0, math.inf)
        _check_open("lm_min", self.lm_min, 0.0, math.inf)
        if not (isinstance(self.regularization, float | int) and 0.0 <= self.regularization < 1.0):
            raise ValueError(f"regularization must be in [0, 1), got {self.regularization!r}")
        _check_open("lm_max", self.lm_max, 0.0, math.inf)
        if self.lm_max < self.lm_min:
            raise ValueError(f"lm_max must be in [lm_min={self.lm_min}, inf), got {self.lm_max!r}")
        if self.linear_solver not in _LINEAR_SOLVERS:
            raise ValueError(f"linear_solver must be one of {_LINEAR_SOLVERS}, got {self.linear_solver!r}")
        if not isinstance(self.codegen, bool):
            raise ValueError(f"codegen must be a bool (True or False), got {self.codegen!r}")


def _check_open(name: str, value: float, low: float, high: float, *, closed_high: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and low < value and (value <= high if closed_high else value < high)
    if not ok:
        raise ValueError(f"{name} must be in ({low}, {high}{']' if closed_high else ')'}, got {value!r}")


def _check_int(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


class MCPStatus(enum.Enum):
    """Outcome of :meth:`MCPSolver.solve`."""

    CONVERGED = "converged"
    """The natural residual is ≤ ``tol``."""
    MAX_ITERATIONS = "max_iterations"
    """``max_iter`` iterations without convergence."""
    LINE_SEARCH_FAILED = "line_search_failed"
    """No direction (Newton, Levenberg–Marquardt, gradient) decreased the merit: a stationary point of the
    merit that is not a solution (typical of an infeasible or locally unsolvable problem)."""
    STALLED = "stalled"
    """The merit fell by less than 1 % in ``stall_iter`` iterations: a local minimiser of the merit."""
    NUMERICAL_ERROR = "numerical_error"
    """``F`` or its Jacobian is not finite at the iterate (e.g. NaN from the model)."""


@dataclass(frozen=True, eq=False)
class MCPResult:
    """Result of one solve; all residuals are ∞-norms.

    Attributes:
        status: The outcome.
        z: The final iterate ``(n,)`` (read-only).
        n_primal: Number of primal entries at the front of ``z``.
        residual: Natural residual ``‖z − mid(l, u, z − F)‖∞``.
        stationarity: ``max |F_i|`` over STATIONARITY rows.
        feasibility: ``max`` of ``|F_i|`` on EQUALITY rows, ``max(0, −F_i)`` (``max(0, F_i)``) on
            COMPLEMENTARITY rows bounded only below (only above), and bound violations of ``z``.
        complementarity: ``max`` over COMPLEMENTARITY rows of ``min((z−l)₊, F₊)`` and ``min((u−z)₊, (−F)₊)``.
        merit: Final merit ``½‖Φ(z)‖²`` of the Fischer–Burmeister reformulation.
        iterations: Newton iterations taken.
        n_fevals: Merit evaluations (each one evaluation of ``F``).
        n_newton: Newton-system evaluations (``F``, Jacobian and one sparse factorisation each).
        n_fallback: Iterations that used the Levenberg–Marquardt or gradient fallback.
        solve_time: Wall time of :meth:`MCPSolver.solve` [s].
    """

    status: MCPStatus
    z: np.ndarray
    n_primal: int
    residual: float
    stationarity: float
    feasibility: float
    complementarity: float
    merit: float
    iterations: int
    n_fevals: int
    n_newton: int
    n_fallback: int
    solve_time: float

    @property
    def converged(self) -> bool:
        """Whether the status is CONVERGED."""
        return self.status is MCPStatus.CONVERGED

    @property
    def primal(self) -> np.ndarray:
        """``z[:n_primal]``."""
        return self.z[: self.n_primal]

    @property
    def dual(self) -> np.ndarray:
        """``z[n_primal:]``."""
        return self.z[self.n_primal :]


# ============================================================================================ reformulation
def _penalized_fb(a: Any, b: Any, lam: float) -> tuple[Any, Any, Any]:
    """``φ(a, b) = λ(a + b − √(a²+b²)) + (1−λ)a₊b₊`` with an element of its generalised gradient.

    ``φ = 0 ⇔ a ≥ 0, b ≥ 0, ab = 0``. At the kink ``a = b = 0`` the element ``(λ, λ)`` (the centre of
    Clarke's disc) is taken; it keeps the Newton matrix regular under BD-regularity.
    """
    r = ca.sqrt(a * a + b * b)
    r_safe = ca.fmax(r, 1e-300)
    a_pos, b_pos = ca.fmax(a, 0), ca.fmax(b, 0)
    phi = lam * (a + b - r) + (1 - lam) * a_pos * b_pos
    da = lam * (1 - a / r_safe) + (1 - lam) * b_pos * (a > 0)
    db = lam * (1 - b / r_safe) + (1 - lam) * a_pos * (b > 0)
    return phi, da, db


def _reformulate(problem: MCPProblem, lam: float) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The equation reformulation ``Φ(z) = 0`` and diagonals ``Da, Db`` with ``H = Da + Db·∇F ∈ ∂Φ``.

    Rows by bound type (Billups' composition for two-sided boxes):
    free ``Φ = F``; lower ``φ(z−l, F)``; upper ``−φ(u−z, −F)``; box ``φ(z−l, −φ(u−z, −F))``;
    fixed (``l = u``) ``Φ = z − l``.
    """
    z, F, lo, up = problem.z, problem.F, problem.lower, problem.upper
    has_lo, has_up = np.isfinite(lo), np.isfinite(up)
    n = problem.n
    phi, da, db = ca.SX.zeros(n, 1), ca.SX.zeros(n, 1), ca.SX.zeros(n, 1)
    free = np.flatnonzero(~has_lo & ~has_up).tolist()
    if free:
        phi[free], db[free] = F[free], 1.0
    idx = np.flatnonzero(has_lo & ~has_up).tolist()
    if idx:
        phi[idx], da[idx], db[idx] = _penalized_fb(z[idx] - lo[idx], F[idx], lam)
    idx = np.flatnonzero(~has_lo & has_up).tolist()
    if idx:
        value, da[idx], db[idx] = _penalized_fb(up[idx] - z[idx], -F[idx], lam)
        phi[idx] = -value
    idx = np.flatnonzero(has_lo & has_up & (lo < up)).tolist()
    if idx:
        inner, ia, ib = _penalized_fb(up[idx] - z[idx], -F[idx], lam)
        phi[idx], oa, ob = _penalized_fb(z[idx] - lo[idx], -inner, lam)
        da[idx], db[idx] = oa + ob * ia, ob * ib
    idx = np.flatnonzero(has_lo & has_up & (lo == up)).tolist()
    if idx:
        phi[idx], da[idx] = z[idx] - lo[idx], 1.0
    return phi, da, db


def _natural_residual(problem: MCPProblem) -> ca.SX:
    """``‖z − mid(l, u, z − F)‖∞`` (infinite bounds drop out of fmin/fmax)."""
    z = problem.z
    projected = ca.fmin(ca.fmax(z - problem.F, ca.DM(problem.lower)), ca.DM(problem.upper))
    return ca.mmax(ca.fabs(z - projected))


# ============================================================================================ solver
def _build_functions(problem: MCPProblem, options: SolverOptions) -> dict[str, ca.Function]:
    """The five kernels: merit, Newton step, Levenberg–Marquardt step, merit gradient, and ``F``."""
    z, p, n = problem.z, problem.p, problem.n
    phi, da, db = _reformulate(problem, options.penalty)
    # H = Da + Db·∇F; the dense diagonal keeps the pattern fixed whatever the active set.
    H = ca.diag(da) + ca.mtimes(ca.diag(db), ca.jacobian(problem.F, z))
    system = ca.Function("mcp_system", [z, p], [phi, H])
    zm, pm, mu = ca.MX.sym("z", n), ca.MX.sym("p", problem.n_param), ca.MX.sym("mu")
    phi_m, H_m = system(zm, pm)
    grad = ca.mtimes(H_m.T, phi_m)
    # Tikhonov-type shift δ on the bounded rows only (Da ≥ 0 there): it breaks the rank deficiency of
    # duplicated constraint rows (non-normalised GNE multipliers) and vanishes as δ ~ ‖Φ‖ → 0.
    bounded = ca.DM(np.isfinite(problem.lower) | np.isfinite(problem.upper)).T
    d_newton = -ca.solve(H_m + ca.diag(mu * bounded), phi_m, options.linear_solver)
    # min ‖Φ + H d‖² + μ‖d‖² through the quasi-definite augmented system [I H; Hᵀ −μI] [r; d] = [−Φ; 0]:
    # LDLᵀ of a quasi-definite matrix is stable for any symmetric ordering (Vanderbei 1995).
    column_scale = ca.fmax(ca.sum1(H_m * H_m).T, 1e-12)
    augmented = ca.blockcat([[ca.MX.eye(n), H_m], [H_m.T, -mu * ca.diag(column_scale)]])
    d_lm = ca.solve(augmented, ca.vertcat(-phi_m, ca.MX(n, 1)), "ldl")[n:]
    return {
        "merit": ca.Function("mcp_merit", [z, p], [0.5 * ca.sumsqr(phi), _natural_residual(problem)]),
        "newton": ca.Function("mcp_newton", [zm, pm, mu], [d_newton, ca.dot(grad, d_newton), ca.norm_2(d_newton)]),
        "lm": ca.Function("mcp_lm", [zm, pm, mu], [d_lm, ca.dot(grad, d_lm), ca.norm_2(d_lm)]),
        "gradient": ca.Function("mcp_gradient", [zm, pm], [-grad, -ca.sumsqr(grad), ca.norm_2(grad)]),
        "report": ca.Function("mcp_report", [z, p], [problem.F]),
    }


@dataclass
class _Counters:
    fevals: int = 0
    newton: int = 0
    fallback: int = 0
    history: list[float] = field(default_factory=list)


class MCPSolver:
    r"""Semismooth Newton method for a box MCP, built once and solved many times.

    The MCP is rewritten as the square semismooth system ``Φ(z) = 0`` with the penalised Fischer–Burmeister
    function of Chen, Chen & Kanzow (Math. Program. 88, 2000)

        ``φ_λ(a, b) = λ(a + b − √(a² + b²)) + (1 − λ)a₊b₊,    φ_λ = 0 ⇔ a ≥ 0, b ≥ 0, ab = 0``,

    applied as ``φ(z − l, F)`` to rows bounded below, ``−φ(u − z, −F)`` above, ``φ(z − l, −φ(u − z, −F))`` to
    two-sided boxes (Billups) and ``Φ_i = F_i`` to free rows. Its merit ``ψ = ½‖Φ‖²`` is continuously
    differentiable with ``∇ψ = Hᵀ Φ`` for any ``H = D_a + D_b ∇F ∈ ∂Φ`` (De Luca, Facchinei & Kanzow,
    Math. Program. 75, 1996). Each iteration solves ``(H + δ I_B) d = −Φ`` — one sparse QR of a fixed
    pattern; ``δ = reg·min(1, ‖Φ‖)`` on the bounded rows ``B`` only regularises duplicated constraint rows
    of non-normalised GNE multipliers — and takes a non-monotone Armijo step
    ``ψ(z + t d) ≤ max_{j<M} ψ_{k−j} + σ t ∇ψᵀd`` (Grippo, Lampariello & Lucidi, SIAM J. Numer. Anal. 1986).
    If the factorisation fails or ``d`` fails the descent test ``∇ψᵀd ≤ −ρ‖d‖^{2.1}``, a Levenberg–Marquardt
    step ``(HᵀH + μD) d = −∇ψ`` (``D = diag(HᵀH)``, ``μ = clip(‖Φ‖, μ_min, μ_max)``) is tried, then
    the steepest descent
    ``d = −∇ψ`` — the globalisation of the SEMISMOOTH code of Munson, Facchinei, Ferris, Fischer & Kanzow
    (INFORMS J. Computing 13, 2001). Near a BD-regular solution the unit Newton step is accepted and the
    convergence is quadratic; a warm start at a solution stops at iteration 0.

    Every kernel (merit, Newton step with its factorisation, fallbacks) is one CasADi Function, optionally
    compiled to C, called through preallocated buffers: the Python loop only compares floats.

    **Methods** (``SolverOptions.method``). ``"interior"`` is the primal-dual interior-point method of
    :mod:`experts.interior` (Nocedal & Wright ch. 19; Facchinei & Pang ch. 11; MixedComplementarityProblems.jl):
    regularised Newton steps on ``[F − w; y∘w − μ] = 0`` with fraction-to-the-boundary, one compiled kernel and
    one sparse QR of a fixed pattern per iteration, handed at natural residual ``ip_switch`` to a min-map Newton
    polish (Levenberg–Marquardt damped, so dependent active constraints do not blow it up); if the polish fails
    the interior point resumes to ``0.1·tol``, then semismooth Newton starts from its best iterate; a failed
    attempt is retried with the larger proximal shifts ``ip_retry``. ``"auto"`` (the default) runs the interior
    point first for cold starts and semismooth Newton first for warm starts (``solve(..., warm=True)``), each
    falling back to the other. Measured on the payload game (n = 600, K = 3, 2-core CPU, compiled kernels):

    * cold, 1024 random instances (``scripts/bench_expert.py``): semismooth 26 % failures on the first 200
      (local minima of the FB merit, residual 1e-2..30); interior point without the proximal shift 3–9 %,
      with ``δ_w = 0.1`` 0.7 % (divergences and polish stalls at 2e-6 where LICQ fails), with the resume and
      the ``δ_w ∈ {1, 3}`` retries 0/1024 failures (median 19 ms, p95 84 ms);
    * warm, scenario 2 closed loop, 94 steps: semismooth first 2.2 ms median (7 iterations, 2 fall back to
      the interior point); min-map Newton first 4.9 ms; the interior point warm-starts poorly (it re-centres).

    Attributes:
        problem: The MCP.
        options: The solver options.
        build_time: Seconds spent in the constructor (symbolics, code generation, compilation).
        compiled: Whether the kernels run as gcc-compiled code (else CasADi's virtual machine).
    """

    def __init__(self, problem: MCPProblem, options: SolverOptions | None = None) -> None:
        start = time.perf_counter()
        self.problem = problem
        self.options = options if options is not None else SolverOptions()
        n = problem.n
        self._z, self._trial = np.zeros(n), np.zeros(n)
        self._p, self._mu, self._delta = np.zeros(problem.n_param), np.zeros(1), np.zeros(1)
        funs = _build_functions(problem, self.options)
        sets = InteriorSets.of(problem.lower, problem.upper, problem.n_primal)
        funs.update(
            build_interior_functions(problem, problem.row_kind == RowKind.STATIONARITY, self.options.linear_solver)
        )
        compiled = compile_kernels(funs, self.options.cache_dir) if self.options.codegen else None
        self.compiled = compiled is not None
        funs = compiled or funs
        self._merit = Kernel(funs["merit"], [self._trial, self._p])
        self._newton = Kernel(funs["newton"], [self._z, self._p, self._delta])
        self._lm = Kernel(funs["lm"], [self._z, self._p, self._mu])
        self._gradient = Kernel(funs["gradient"], [self._z, self._p])
        self._report = Kernel(funs["report"], [self._z, self._p])
        self._interior = InteriorPoint(funs, sets, problem.lower, problem.upper, self._z, self._p, self._report)
        self._polisher = Polisher(funs, self._z, self._p, self._trial, self._merit, self.options.polish_shift)
        self._settings = InteriorSettings(
            max_iter=self.options.ip_max_iter, switch=self.options.ip_switch, mu0=self.options.ip_mu0,
            proximal=self.options.ip_proximal,
        )  # fmt: skip
        self._default_z0 = np.clip(0.0, problem.lower, problem.upper)
        self._start = np.zeros(n)
        self.build_time = time.perf_counter() - start

    # ------------------------------------------------------------------------------------------ public
    def solve(self, p: Any, z0: Any = None, *, warm: bool | None = None) -> MCPResult:
        """Solve the MCP at parameters ``p`` from ``z0``; never raises on failure (see ``status``).

        Args:
            p: Parameters, ``(n_param,)`` or ``(n_param, 1)``, finite.
            z0: Initial guess ``(n,)`` (e.g. the previous solution shifted); ``None`` uses ``clip(0, l, u)``.
            warm: Whether ``z0`` is a warm start (a nearby solution, primal and dual); it selects the first
                method of ``method="auto"``. ``None`` means ``z0 is not None``.

        Returns:
            The result; ``result.converged`` tells whether the natural residual is ≤ ``tol``.

        Raises:
            ValueError: ``p`` or ``z0`` has the wrong size or is not finite.
        """
        start = time.perf_counter()
        self._p[:] = _as_vector("p", p, self.problem.n_param)
        self._start[:] = self._default_z0 if z0 is None else _as_vector("z0", z0, self.problem.n)
        warm = z0 is not None if warm is None else bool(warm)
        counters = _Counters()
        opts = self.options
        interior = [("interior", proximal) for proximal in (opts.ip_proximal, *opts.ip_retry)]
        if opts.method == "semismooth":
            phases = [("semismooth", 0.0)]
        elif opts.method == "interior":
            phases = interior
        elif warm:
            phases = [("semismooth", 0.0), *interior]
        else:
            phases = [("semismooth", float(opts.cold_semismooth_iter)), *interior, ("semismooth", 0.0)]
        status, iterations = MCPStatus.MAX_ITERATIONS, 0
        for phase, parameter in phases:
            remaining = opts.max_iter - iterations
            if remaining <= 0:
                break
            self._z[:] = self._start
            self._trial[:] = self._z
            if phase == "semismooth":
                status, used = self._semismooth(counters, min(int(parameter) or remaining, remaining))
            else:
                status, used = self._interior_point(counters, parameter, remaining)
            iterations += used
            if status is MCPStatus.CONVERGED:
                break
        return self._finish(status, iterations, counters, start)

    # ------------------------------------------------------------------------------------------ internals
    def _semismooth(self, counters: _Counters, max_iter: int | None = None) -> tuple[MCPStatus, int]:
        """The semismooth Newton method from ``z``, then the polish if it ends near a solution."""
        status, iterations = self._run(counters, max_iter or self.options.max_iter)
        if status is MCPStatus.CONVERGED or status is MCPStatus.NUMERICAL_ERROR:
            return status, iterations
        return self._polish(status, iterations, counters)

    def _interior_point(self, counters: _Counters, proximal: float, budget: int) -> tuple[MCPStatus, int]:
        """The interior-point method from ``z``, then the polish.

        If the polish fails the interior point resumes to the tolerance, then semismooth Newton starts from its
        best iterate.
        """
        opts = self.options
        settings = dataclasses.replace(self._settings, proximal=proximal, max_iter=min(self._settings.max_iter, budget))
        reached, iterations, best = self._interior.run(settings, counters)
        if not math.isfinite(best):
            return MCPStatus.NUMERICAL_ERROR, iterations
        if best <= opts.tol:
            return MCPStatus.CONVERGED, iterations
        status = MCPStatus.MAX_ITERATIONS
        if reached or best <= opts.polish_from:
            status, iterations = self._polish(status, iterations, counters)
            if status is MCPStatus.CONVERGED:
                return status, iterations
        if reached and iterations < budget:
            settings = dataclasses.replace(
                settings, switch=0.1 * opts.tol, max_iter=min(settings.max_iter, budget - iterations)
            )
            _, used, best = self._interior.run(settings, counters, resume=True)
            iterations += used
            if best <= opts.tol:
                return MCPStatus.CONVERGED, iterations
        if iterations >= budget:
            return status, iterations
        self._trial[:] = self._z
        status, used = self._semismooth(counters, budget - iterations)
        return status, iterations + used

    def _polish(self, status: MCPStatus, iterations: int, counters: _Counters) -> tuple[MCPStatus, int]:
        """Min-map Newton steps from ``z`` when its natural residual is ≤ ``polish_from``."""
        opts = self.options
        self._trial[:] = self._z
        counters.fevals += 1
        if opts.polish_steps == 0 or not self._merit() or not self._merit.out[1][0] <= opts.polish_from:
            return status, iterations
        before = self._z.copy()
        natural = self._polisher.run(1e-2 * opts.tol, opts.polish_steps, counters)
        if natural <= opts.tol:
            return MCPStatus.CONVERGED, iterations + 1
        self._z[:] = before
        return status, iterations + 1

    def _run(self, counters: _Counters, max_iter: int) -> tuple[MCPStatus, int]:
        opts = (
            dataclasses.replace(self.options, max_iter=max_iter) if max_iter != self.options.max_iter else self.options
        )
        counters.fevals += 1
        if not self._merit() or not np.isfinite(self._merit.out[0][0]):
            return MCPStatus.NUMERICAL_ERROR, 0
        psi, residual = float(self._merit.out[0][0]), float(self._merit.out[1][0])
        history = counters.history
        history.append(psi)
        best, best_iteration = psi, 0
        for iteration in range(opts.max_iter + 1):
            if residual <= opts.tol:
                return MCPStatus.CONVERGED, iteration
            if psi < 0.99 * best:
                best, best_iteration = psi, iteration
            if iteration == opts.max_iter:
                break
            if iteration - best_iteration >= opts.stall_iter:
                return MCPStatus.STALLED, iteration
            if not self._step(max(history[-opts.memory :]), psi, counters):
                return MCPStatus.LINE_SEARCH_FAILED, iteration + 1
            self._z[:] = self._trial
            psi, residual = float(self._merit.out[0][0]), float(self._merit.out[1][0])
            history.append(psi)
        return MCPStatus.MAX_ITERATIONS, opts.max_iter

    def _step(self, reference: float, psi: float, counters: _Counters) -> bool:
        """One globalised step into ``self._trial``: Newton, else Levenberg–Marquardt, else gradient."""
        counters.newton += 1
        norm_phi = math.sqrt(2.0 * psi)
        self._delta[0] = self.options.regularization * min(1.0, norm_phi)
        if self._try(self._newton, reference, counters):
            return True
        counters.fallback += 1
        self._mu[0] = min(max(norm_phi, self.options.lm_min), self.options.lm_max)
        return self._try(self._lm, reference, counters) or self._try(self._gradient, reference, counters)

    def _try(self, kernel: Kernel, reference: float, counters: _Counters) -> bool:
        """Evaluate a direction kernel; if it is a descent direction, run the Armijo search along it."""
        if not kernel():
            return False
        direction, slope, norm = kernel.out[0], float(kernel.out[1][0]), float(kernel.out[2][0])
        if not (math.isfinite(slope) and math.isfinite(norm)) or norm == 0.0:
            return False
        if slope > -self.options.descent_rho * norm**2.1:
            return False
        return self._line_search(direction, slope, reference, counters)

    def _line_search(self, direction: np.ndarray, slope: float, reference: float, counters: _Counters) -> bool:
        opts, trial, psi_out = self.options, self._trial, self._merit.out[0]
        step = 1.0
        for _ in range(opts.max_backtracks):
            np.multiply(direction, step, out=trial)
            trial += self._z
            counters.fevals += 1
            # NaN merit compares False and is backtracked like an insufficient decrease.
            if self._merit() and psi_out[0] <= reference + opts.armijo * step * slope:
                return True
            step *= opts.backtrack
        return False

    def _finish(self, status: MCPStatus, iterations: int, counters: _Counters, start: float) -> MCPResult:
        problem, z = self.problem, self._z
        if status is MCPStatus.CONVERGED:
            # The FB iterate may sit 1e-12 outside the box; keep the projection if it is still converged.
            self._trial[:] = np.clip(z, problem.lower, problem.upper)
            if self._merit() and self._merit.out[1][0] <= self.options.tol:
                z[:] = self._trial
        self._trial[:] = z
        self._merit()
        self._report()
        stationarity, feasibility, complementarity = _residuals(problem, z, self._report.out[0])
        z_out = z.copy()
        z_out.setflags(write=False)
        return MCPResult(
            status=status,
            z=z_out,
            n_primal=problem.n_primal,
            residual=float(self._merit.out[1][0]),
            stationarity=stationarity,
            feasibility=feasibility,
            complementarity=complementarity,
            merit=float(self._merit.out[0][0]),
            iterations=iterations,
            n_fevals=counters.fevals,
            n_newton=counters.newton,
            n_fallback=counters.fallback,
            solve_time=time.perf_counter() - start,
        )


def _residuals(problem: MCPProblem, z: np.ndarray, F: np.ndarray) -> tuple[float, float, float]:
    """Stationarity, feasibility and complementarity ∞-norms (see :class:`MCPResult`); NaN propagates."""
    lo, up, kinds = problem.lower, problem.upper, problem.row_kind
    comp, has_lo, has_up = kinds == RowKind.COMPLEMENTARITY, np.isfinite(lo), np.isfinite(up)
    with np.errstate(invalid="ignore"):
        feasibility = [np.abs(F[kinds == RowKind.EQUALITY]), lo - z, z - up]
        feasibility += [-F[comp & has_lo & ~has_up], F[comp & has_up & ~has_lo]]
        overlap_lo = np.minimum(np.maximum(z - lo, 0.0), np.maximum(F, 0.0))[comp & has_lo]
        overlap_up = np.minimum(np.maximum(up - z, 0.0), np.maximum(-F, 0.0))[comp & has_up]
    return (
        _max0(np.abs(F[kinds == RowKind.STATIONARITY])),
        _max0(np.concatenate(feasibility)),
        _max0(np.concatenate([overlap_lo, overlap_up])),
    )


def _max0(values: np.ndarray) -> float:
    """``max(0, max(values))``; 0 for an empty array, NaN if any entry is NaN."""
    return float(np.max(values, initial=0.0))


def _as_vector(name: str, value: Any, size: int) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a numeric array of {size} entries: {error}") from error
    if array.size != size or array.ndim > 2 or (array.ndim == 2 and 1 not in array.shape):
        raise ValueError(f"{name} must have shape ({size},), got {array.shape}")
    array = array.reshape(-1)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got NaN or inf at index {int(np.argmin(np.isfinite(array)))}")
    return array
