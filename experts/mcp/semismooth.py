r"""The semismooth Newton method for a box MCP: penalised Fischer–Burmeister reformulation, kernels and loop.

Used by :class:`experts.mcp.solver.MCPSolver` (``method="semismooth"``, the warm starts of ``method="auto"`` and the
fallbacks of the interior point).

**Reformulation.** The MCP is rewritten as the square semismooth system ``Φ(z) = 0`` with the penalised
Fischer–Burmeister function of Chen, Chen & Kanzow (Math. Program. 88, 2000)

    ``φ_λ(a, b) = λ(a + b − √(a² + b²)) + (1 − λ)a₊b₊,    φ_λ = 0 ⇔ a ≥ 0, b ≥ 0, ab = 0``,

applied as ``φ(z − l, F)`` to rows bounded below, ``−φ(u − z, −F)`` above, ``φ(z − l, −φ(u − z, −F))`` to
two-sided boxes (Billups) and ``Φ_i = F_i`` to free rows. Its merit ``ψ = ½‖Φ‖²`` is continuously
differentiable with ``∇ψ = Hᵀ Φ`` for any ``H = D_a + D_b ∇F ∈ ∂Φ`` (De Luca, Facchinei & Kanzow,
Math. Program. 75, 1996).

**Iteration.** Each iteration solves ``(H + δ I_B) d = −Φ`` — one sparse LU of a fixed pattern
(:mod:`experts.mcp.lu`);
``δ = reg·min(1, ‖Φ‖)`` on the bounded rows ``B`` only regularises duplicated constraint rows of
non-normalised GNE multipliers — and takes a non-monotone Armijo step
``ψ(z + t d) ≤ max_{j<M} ψ_{k−j} + σ t ∇ψᵀd`` (Grippo, Lampariello & Lucidi, SIAM J. Numer. Anal. 1986).
If the factorisation fails or ``d`` fails the descent test ``∇ψᵀd ≤ −ρ‖d‖^{2.1}``, a Levenberg–Marquardt
step ``(HᵀH + μD) d = −∇ψ`` (``D = diag(HᵀH)``, ``μ = clip(‖Φ‖, μ_min, μ_max)``) is tried, then the steepest
descent ``d = −∇ψ`` — the globalisation of the SEMISMOOTH code of Munson, Facchinei, Ferris, Fischer & Kanzow
(INFORMS J. Computing 13, 2001). Near a BD-regular solution the unit Newton step is accepted and the
convergence is quadratic; a warm start at a solution stops at iteration 0.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import casadi as ca
import numpy as np

from experts.mcp.kernels import Kernel
from experts.mcp.lu import SparseLU, make_solver, plugin_function
from experts.mcp.problem import Counters, MCPProblem, MCPStatus, SolverConfig

Accepted = tuple[float, float] | MCPStatus | None
"""A step's outcome: the accepted point's ``(ψ, residual)``; :attr:`MCPStatus.TIME_LIMIT` if the deadline ended
its search (``z`` unchanged); ``None`` if no direction gave an acceptable step."""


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


def reformulate(problem: MCPProblem, lam: float) -> tuple[ca.SX, ca.SX, ca.SX]:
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


# ============================================================================================ kernels
def build_semismooth_functions(problem: MCPProblem, config: SolverConfig, plugin: str | None) -> dict[str, ca.Function]:
    """The kernels: merit (with the natural residual), Newton system, Levenberg–Marquardt step, merit gradient.

    ``newton_system(z, p, reg) → (H + δI_B, Φ, ∇ψ, ψ, natural residual)`` with ``δ = reg·min(1, ‖Φ‖)``, so that one
    evaluation at an accepted trial point serves both its merit test and the next Newton system; with a CasADi
    linear-solver ``plugin`` also
    ``newton_system_linsol(A, b) → A⁻¹b`` (else :class:`experts.mcp.lu.SparseLU` solves it). The other direction
    kernels return ``(d, ∇ψᵀd, ‖d‖)``; ``merit(z, p) → (ψ, natural residual)``.
    """
    z, p, n = problem.z, problem.p, problem.n
    phi, da, db = reformulate(problem, config.penalty)
    # H = Da + Db·∇F; the dense diagonal keeps the pattern fixed whatever the active set.
    H = ca.diag(da) + ca.mtimes(ca.diag(db), ca.jacobian(problem.F, z))
    system = ca.Function("mcp_system", [z, p], [phi, H])
    zm, pm, mu = ca.MX.sym("z", n), ca.MX.sym("p", problem.n_param), ca.MX.sym("mu")
    phi_m, H_m = system(zm, pm)
    grad = ca.mtimes(H_m.T, phi_m)
    # Tikhonov-type shift δ on the bounded rows only (Da ≥ 0 there): it breaks the rank deficiency of
    # duplicated constraint rows (non-normalised GNE multipliers) and vanishes as δ ~ ‖Φ‖ → 0.
    bounded = np.flatnonzero(np.isfinite(problem.lower) | np.isfinite(problem.upper))
    reg = ca.SX.sym("reg")
    shift = ca.SX(n, 1)
    shift[bounded.tolist()] = reg * ca.fmin(1.0, ca.norm_2(phi))
    psi, natural = 0.5 * ca.sumsqr(phi), _natural_residual(problem)
    outputs = [H + ca.diag(shift), phi, ca.mtimes(H.T, phi), psi, natural]
    # min ‖Φ + H d‖² + μ‖d‖² through the quasi-definite augmented system [I H; Hᵀ −μI] [r; d] = [−Φ; 0]:
    # LDLᵀ of a quasi-definite matrix is stable for any symmetric ordering (Vanderbei 1995).
    column_scale = ca.fmax(ca.sum1(H_m * H_m).T, 1e-12)
    augmented = ca.blockcat([[ca.MX.eye(n), H_m], [H_m.T, -mu * ca.diag(column_scale)]])
    d_lm = ca.solve(augmented, ca.vertcat(-phi_m, ca.MX(n, 1)), "ldl")[n:]
    funs = {
        "merit": ca.Function("mcp_merit", [z, p], [psi, natural]),
        "newton_system": ca.Function("mcp_newton_system", [z, p, reg], outputs),
        "lm": ca.Function("mcp_lm", [zm, pm, mu], [d_lm, ca.dot(grad, d_lm), ca.norm_2(d_lm)]),
        "gradient": ca.Function("mcp_gradient", [zm, pm], [-grad, -ca.sumsqr(grad), ca.norm_2(grad)]),
    }
    if plugin is not None:
        sparsity = funs["newton_system"].sparsity_out(0)
        funs["newton_system_linsol"] = plugin_function("mcp_newton_linsol", sparsity, plugin)
    return funs


# ============================================================================================ the loop
class SemismoothNewton:
    """The globalised semismooth Newton loop over compiled kernels bound to preallocated buffers.

    Args:
        funs: The functions of :func:`build_semismooth_functions` (possibly compiled).
        config: The solver configuration (line search, fallbacks, stopping tests).
        z: The solver's iterate buffer (read and written in place).
        p: The parameter buffer.
        trial: The solver's trial buffer.
        merit: The solver's merit kernel bound to ``trial`` (outputs ψ and the natural residual), for the
            shorter steps of the line search.
        library: The compiled :class:`experts.mcp.lu.SparseLU`, or ``None`` for the CasADi plugin.
    """

    def __init__(
        self,
        funs: dict[str, ca.Function],
        config: SolverConfig,
        z: np.ndarray,
        p: np.ndarray,
        trial: np.ndarray,
        merit: Kernel,
        library: ctypes.CDLL | None = None,
    ) -> None:
        self.config, self.z, self.trial, self._merit = config, z, trial, merit
        self._mu, self._reg = np.zeros(1), np.array([config.regularization])
        self._system = Kernel(funs["newton_system"], [z, p, self._reg])
        self._current = False  # whether the system's outputs are those of the current z
        self._direction = np.zeros(len(z))
        self.linear = make_solver("newton_system", funs, self._system.out[0], self._direction, library)
        self._lm = Kernel(funs["lm"], [z, p, self._mu])
        self._gradient = Kernel(funs["gradient"], [z, p])

    def run(self, counters: Counters, max_iter: int) -> tuple[MCPStatus, int]:
        """Iterate from ``z``; leaves the last iterate in ``z``.

        Args:
            counters: The solve's counters (``history`` carries the non-monotone reference across calls).
            max_iter: Maximum iterations of this run.

        Returns:
            ``(status, iterations)``.
        """
        opts, out = self.config, self._system.out
        counters.fevals += 1
        self._current = self._system()
        if not self._current or not np.isfinite(out[3][0]):
            return MCPStatus.NUMERICAL_ERROR, 0
        psi, residual = float(out[3][0]), float(out[4][0])
        history = counters.history
        history.append(psi)
        best, best_iteration = psi, 0
        for iteration in range(max_iter + 1):
            if residual <= opts.tol:
                return MCPStatus.CONVERGED, iteration
            if psi < 0.99 * best:
                best, best_iteration = psi, iteration
            if iteration == max_iter:
                break
            if iteration - best_iteration >= opts.stall_iter:
                return MCPStatus.STALLED, iteration
            if counters.expired():
                return MCPStatus.TIME_LIMIT, iteration
            accepted = self._step(max(history[-opts.memory :]), psi, counters)
            if not isinstance(accepted, tuple):  # no acceptable step, or time ran out in its search (``z`` kept)
                return (MCPStatus.LINE_SEARCH_FAILED if accepted is None else accepted), iteration + 1
            psi, residual = accepted
            history.append(psi)
        return MCPStatus.MAX_ITERATIONS, max_iter

    def factor_pivots(self) -> Any:
        """The sparse LU's pivots of the Newton matrix at the current ``z`` (``None`` if it fails); then a reset."""
        self.linear.reset()
        self._current = False
        pivots = None
        if self._system():
            self._direction[:] = self._system.out[1]
            if self.linear.solve() and isinstance(self.linear, SparseLU):
                pivots = self.linear.pivots()
        self.linear.reset()
        return pivots

    def _step(self, reference: float, psi: float, counters: Counters) -> Accepted:
        """One globalised step of ``z``: Newton, else Levenberg–Marquardt, else gradient; the new ``(ψ, residual)``.

        The deadline is checked between the three directions and between the line searches' trials, not only
        once per step: a step that backtracks along all three evaluates the merit up to ``3 · max_backtracks``
        times, several Newton iterations' worth of time.
        """
        counters.newton += 1
        accepted = self._try(self._newton_direction(), reference, counters)
        if accepted is not None:
            return accepted
        counters.fallback += 1
        self._mu[0] = min(max(math.sqrt(2.0 * psi), self.config.lm_min), self.config.lm_max)
        for direction in (self._lm, self._gradient):
            if counters.expired():
                return MCPStatus.TIME_LIMIT
            accepted = self._try(_outputs(direction), reference, counters)
            if accepted is not None:
                return accepted
        return None

    def _newton_direction(self) -> tuple[np.ndarray, float, float] | None:
        """``d = −(H + δI_B)⁻¹Φ`` with ``(d, ∇ψᵀd, ‖d‖)``; ``None`` if the system or its solve fails."""
        if not self._current:
            self._current = self._system()
            if not self._current:
                return None
        d = self._direction
        d[:] = self._system.out[1]
        if not self.linear.solve():
            return None
        np.negative(d, out=d)
        return d, float(np.dot(self._system.out[2], d)), float(np.sqrt(np.dot(d, d)))

    def _try(self, candidate: tuple[np.ndarray, float, float] | None, reference: float, counters: Counters) -> Accepted:
        """If ``candidate = (d, ∇ψᵀd, ‖d‖)`` is a descent direction, run the Armijo search along it."""
        if candidate is None:
            return None
        direction, slope, norm = candidate
        if not (math.isfinite(slope) and math.isfinite(norm)) or norm == 0.0:
            return None
        if slope > -self.config.descent_rho * norm**2.1:
            return None
        return self._line_search(direction, slope, reference, counters)

    def _line_search(self, direction: np.ndarray, slope: float, reference: float, counters: Counters) -> Accepted:
        """Non-monotone Armijo backtracking of ``z`` along ``direction``; the accepted point's ``(ψ, residual)``.

        The unit step is tested with the Newton system at the trial point (its ψ and residual are outputs), which
        the next iteration then reuses when the step is accepted, as it is near a solution; shorter steps only
        evaluate the merit. NaN compares False and is backtracked like an insufficient decrease. A deadline
        that expires between trials ends the search with ``z`` unchanged (:attr:`MCPStatus.TIME_LIMIT`).
        """
        opts, z, trial, out = self.config, self.z, self.trial, self._system.out
        trial[:] = z
        z += direction
        counters.fevals += 1
        self._current = self._system()
        if self._current and out[3][0] <= reference + opts.armijo * slope:
            return float(out[3][0]), float(out[4][0])
        z[:] = trial
        self._current = False
        merit = self._merit.out
        step = opts.backtrack
        for _ in range(opts.max_backtracks - 1):
            if counters.expired():
                return MCPStatus.TIME_LIMIT
            np.multiply(direction, step, out=trial)
            trial += z
            counters.fevals += 1
            if self._merit() and merit[0][0] <= reference + opts.armijo * step * slope:
                z[:] = trial
                return float(merit[0][0]), float(merit[1][0])
            step *= opts.backtrack
        return None


def _outputs(kernel: Kernel) -> tuple[np.ndarray, float, float] | None:
    """A direction kernel's ``(d, ∇ψᵀd, ‖d‖)``; ``None`` if it fails."""
    if not kernel():
        return None
    return kernel.out[0], float(kernel.out[1][0]), float(kernel.out[2][0])
