r"""Primal-dual interior-point kernels and loop for a box MCP, and the min-map Newton polish.

Used by :class:`experts.mcp.solver.MCPSolver` (``method="interior"`` and the cold starts of ``method="auto"``).

**Interior point.** For ``z ∈ [l, u]`` with ``F(z) ⊥ z`` introduce slacks ``w_l = F ≥ 0`` on the rows with a finite
lower bound and ``w_u = −F ≥ 0`` on the rows with a finite upper bound (two-sided rows get both,
``F = w_l − w_u``), with ``y_l = z − l > 0``, ``y_u = u − z > 0``, and follow the central path

    F(z) − w_l + w_u = 0,     y_l ∘ w_l = μ,     y_u ∘ w_u = μ,     μ ↓ 0

(the relaxed primal-dual system of Nocedal & Wright, *Numerical Optimization*, 2nd ed., ch. 19, in the MCP form of
Facchinei & Pang, *Finite-Dimensional Variational Inequalities and Complementarity Problems*, ch. 11, and of
MixedComplementarityProblems.jl, CLeAR Robotics Lab). Eliminating ``Δw`` from the Newton system leaves one
square system with the fixed sparsity of ``∇F``:

    (∇F + diag(w_l/y_l + w_u/y_u) + δ_w·I_S + δ·I) Δz = −F + μ/y_l − μ/y_u,
    Δw_l = μ/y_l − w_l − (w_l/y_l)Δz,       Δw_u = μ/y_u − w_u + (w_u/y_u)Δz.

``δ_w`` on the stationarity rows ``S`` is a proximal (Levenberg–Marquardt-type) primal regularisation: in a
nonconvex problem (a game whose constraints give a player's Lagrangian negative curvature ``−σ∇²g``) the
Newton step of a cold start otherwise regularly points uphill (``docs/solver.md``). ``δ`` is a tiny
shift that keeps the matrix regular when constraint rows are duplicated (non-normalised GNE multipliers).
Steps are cut by the fraction-to-the-boundary rule with ``τ = 0.995``, separately for the bounded variables
(``α_y``) and for the free variables with the slacks (``α_w``), as MixedComplementarityProblems.jl does; ``μ``
decreases superlinearly, ``μ ← max(μ_min, min(0.2μ, μ^{1.5}))`` (IPOPT's monotone rule), once the ∞-norm of the
relaxed residual is ≤ ``κ μ``. Started from ``w = max(F(z₀), θ)``, ``y = max(z₀ − l, θ)`` and, for
multipliers (entries after ``n_primal``), the centred ``y = μ₀/w`` (inactive constraints start with small
multipliers, so little spurious curvature).

**Min-map Newton polish.** Near a solution the guessed active set is exact and one Newton step on the natural
map ``N(z) = z − mid(l, u, z − F(z))``, with the generalised Jacobian rows ``∇F_i`` where ``z_i − F_i`` lies inside
the box and ``e_i`` elsewhere, lands on the solution to round-off. It removes the slow tail of both methods
(weakly active rows on the Fischer–Burmeister kink, and the last decades of ``μ``).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from experts.mcp.kernels import Kernel
from experts.mcp.lu import make_solver, plugin_function

TAU = 0.995
"""Fraction-to-the-boundary parameter."""
SHIFT = 1e-9
"""The uniform diagonal shift ``δ`` of the interior-point matrix."""


@dataclass(frozen=True)
class InteriorSets:
    """Index masks of a box: finite lower (not fixed), finite upper (not fixed), fixed, and multipliers."""

    lower: np.ndarray
    upper: np.ndarray
    fixed: np.ndarray
    multiplier: np.ndarray

    @classmethod
    def of(cls, lower: np.ndarray, upper: np.ndarray, n_primal: int) -> InteriorSets:
        """The masks of bounds ``lower, upper`` (first ``n_primal`` entries primal)."""
        fixed = np.isfinite(lower) & np.isfinite(upper) & (lower == upper)
        multiplier = np.arange(len(lower)) >= n_primal
        return cls(np.isfinite(lower) & ~fixed, np.isfinite(upper) & ~fixed, fixed, multiplier)


def _fraction_to_boundary(value: ca.MX, change: ca.MX, mask: ca.DM) -> ca.MX:
    """``max{α ∈ (0, 1] : value + α·change ≥ (1 − τ)·value}`` over the masked entries."""
    ratio = ca.if_else(change < 0, -TAU * value / ca.fmin(change, -1e-300), 1.0)
    return ca.fmin(1.0, ca.mmin(mask * ratio + (1 - mask)))


def build_interior_functions(problem: object, stationarity: np.ndarray, plugin: str | None) -> dict[str, ca.Function]:
    """The interior-point system and update and the min-map polish step as CasADi Functions.

    Args:
        problem: The :class:`experts.mcp.solver.MCPProblem`.
        stationarity: ``(n,)`` mask of the rows that receive the proximal shift ``δ_w``.
        plugin: CasADi linear-solver plugin for the Newton system (``ip_system_linsol``), or ``None`` if
            :class:`experts.mcp.lu.SparseLU` solves it.

    Returns:
        ``ip_system(z, w_l, w_u, p, μ, δ_w) → (matrix, right-hand side, relaxed residual ∞-norm, natural residual,
        largest inequality multiplier, largest violation of an inequality row)`` (the residuals at the *current*
        point), ``ip_update(z, w_l, w_u, μ, Δz) → (z⁺, w_l⁺, w_u⁺)`` and
        ``polish(z, p, shift) → (z⁺, natural residual at z)``.
    """
    z, p, F = problem.z, problem.p, problem.F  # type: ignore[attr-defined]
    lo, up, n = problem.lower, problem.upper, problem.n  # type: ignore[attr-defined]
    sets = InteriorSets.of(lo, up, problem.n_primal)  # type: ignore[attr-defined]
    fixed = np.flatnonzero(sets.fixed).tolist()
    F_ip = ca.SX(F)
    if fixed:
        F_ip[fixed] = z[fixed] - lo[fixed]
    system = ca.Function("ip_system", [z, p], [F_ip, ca.jacobian(F_ip, z), F, ca.jacobian(F, z)])
    zm, wl, wu = ca.MX.sym("z", n), ca.MX.sym("wl", n), ca.MX.sym("wu", n)
    pm, mu, prox = ca.MX.sym("p", problem.n_param), ca.MX.sym("mu"), ca.MX.sym("prox")  # type: ignore[attr-defined]
    Fm, Jm, F_true, J_true = system(zm, pm)
    mL, mU = ca.DM(sets.lower.astype(float)), ca.DM(sets.upper.astype(float))
    yl = mL * (zm - ca.DM(np.where(sets.lower, lo, 0.0))) + (1 - mL)
    yu = mU * (ca.DM(np.where(sets.upper, up, 0.0)) - zm) + (1 - mU)
    diagonal = mL * wl / yl + mU * wu / yu + SHIFT + prox * ca.DM(stationarity.astype(float))
    matrix, rhs = Jm + ca.diag(diagonal), -Fm + mL * mu / yl - mU * mu / yu
    dz = ca.MX.sym("dz", n)
    dwl = mL * (mu / yl - wl - wl / yl * dz)
    dwu = mU * (mu / yu - wu + wu / yu * dz)
    a_y = ca.fmin(_fraction_to_boundary(yl, dz, mL), _fraction_to_boundary(yu, -dz, mU))
    a_w = ca.fmin(_fraction_to_boundary(wl, dwl, mL), _fraction_to_boundary(wu, dwu, mU))
    bounded = ca.DM((sets.lower | sets.upper).astype(float))
    z_next = zm + (a_w + (a_y - a_w) * bounded) * dz
    relaxed = ca.vertcat(Fm - mL * wl + mU * wu, mL * (yl * wl - mu), mU * (yu * wu - mu))
    natural = _natural(zm, F_true, lo, up)
    # the local-infeasibility test: the largest inequality multiplier and the largest violation of its rows
    # (constraints g = F ≥ 0 with multipliers z ≥ 0)
    rows = np.flatnonzero(sets.lower & ~sets.upper & sets.multiplier).tolist()
    largest = ca.mmax(zm[rows]) if rows else ca.MX(0)
    violation = ca.mmax(ca.fmax(-F_true[rows], 0)) if rows else ca.MX(0)
    ip_system = ca.Function(
        "mcp_ip_system",
        [zm, wl, wu, pm, mu, prox],
        [matrix, rhs, ca.mmax(ca.fabs(relaxed)), natural, largest, violation],
    )
    ip_update = ca.Function("mcp_ip_update", [zm, wl, wu, mu, dz], [z_next, wl + a_w * dwl, wu + a_w * dwu])
    # Min-map Newton: rows whose z − F lies strictly inside the box follow ∇F, the others pin z to the bound.
    shifted = zm - F_true
    inside: ca.MX = ca.MX.ones(n)
    if np.any(np.isfinite(lo)):
        inside = inside * ca.if_else(shifted > ca.DM(np.where(np.isfinite(lo), lo, -1e300)), 1, 0)
    if np.any(np.isfinite(up)):
        inside = inside * ca.if_else(shifted < ca.DM(np.where(np.isfinite(up), up, 1e300)), 1, 0)
    projected = ca.fmin(ca.fmax(shifted, ca.DM(lo)), ca.DM(up))
    # The fixed structural pattern (diag + J) keeps one symbolic factorisation for every active set.
    H = ca.diag(1 - inside) + ca.mtimes(ca.diag(inside), J_true)
    # Levenberg–Marquardt form min ‖H d + N‖² + ν‖D d‖², D² = diag(HᵀH), through the quasi-definite augmented
    # system (LDLᵀ): when constraints are dependent (LICQ fails, e.g. a speed disc implied by three saturated
    # acceleration discs) the multipliers are not unique, H is singular and the plain Newton step explodes.
    shift = ca.MX.sym("shift")
    column_scale = ca.fmax(ca.sum1(H * H).T, 1e-12)
    augmented = ca.blockcat([[ca.MX.eye(n), H], [H.T, -shift * ca.diag(column_scale)]])
    step = ca.solve(augmented, ca.vertcat(-(zm - projected), ca.MX(n, 1)), "ldl")[n:]
    polish = ca.Function("mcp_polish", [zm, pm, shift], [ca.fmin(ca.fmax(zm + step, ca.DM(lo)), ca.DM(up)), natural])
    funs = {"ip_system": ip_system, "ip_update": ip_update, "polish": polish}
    if plugin is not None:
        funs["ip_system_linsol"] = plugin_function("mcp_ip_linsol", ip_system.sparsity_out(0), plugin)
    return funs


def _natural(z: ca.MX, F: ca.MX, lo: np.ndarray, up: np.ndarray) -> ca.MX:
    """``‖z − mid(l, u, z − F)‖∞``."""
    return ca.mmax(ca.fabs(z - ca.fmin(ca.fmax(z - F, ca.DM(lo)), ca.DM(up))))


# ============================================================================================ the loops
@dataclass(frozen=True)
class InteriorConfig:
    """Parameters of :func:`run_interior` (see :class:`experts.mcp.solver.SolverConfig` for their meaning)."""

    max_iter: int = 150
    switch: float = 1e-5
    mu0: float = 0.1
    mu_min: float = 1e-11
    kappa: float = 1.0
    push: float = 1e-2
    proximal: float = 0.1
    diverged: float = 1e8
    infeasible_multiplier: float = math.inf
    infeasible_violation: float = 1e-2


class InteriorPoint:
    """The interior-point loop over compiled kernels bound to preallocated buffers.

    Args:
        funs: The functions of :func:`build_interior_functions` (possibly compiled).
        sets: The box masks.
        lower: Lower bounds.
        upper: Upper bounds.
        z: The solver's iterate buffer (read and written in place).
        p: The parameter buffer.
        residual: A kernel ``F(z)`` bound to ``z`` (``p``), to initialise the slacks.
        library: The compiled :class:`experts.mcp.lu.SparseLU`, or ``None`` for the CasADi plugin.
    """

    def __init__(
        self,
        funs: dict[str, ca.Function],
        sets: InteriorSets,
        lower: np.ndarray,
        upper: np.ndarray,
        z: np.ndarray,
        p: np.ndarray,
        residual: Kernel,
        library: ctypes.CDLL | None = None,
    ) -> None:
        n = len(lower)
        self.sets, self.z, self._residual = sets, z, residual
        self._lo = np.where(sets.lower, lower, 0.0)
        self._up = np.where(sets.upper, upper, 0.0)
        self._fixed_value = np.where(sets.fixed, lower, 0.0)
        self._wl, self._wu = np.zeros(n), np.zeros(n)
        self._mu, self._prox = np.zeros(1), np.zeros(1)
        self._system = Kernel(funs["ip_system"], [z, self._wl, self._wu, p, self._mu, self._prox])
        self._dz = np.zeros(n)
        self.linear = make_solver("ip_system", funs, self._system.out[0], self._dz, library)
        self._update = Kernel(funs["ip_update"], [z, self._wl, self._wu, self._mu, self._dz])
        self.best = np.zeros(n)
        self.infeasible = False
        """Whether the last :meth:`run` stopped at the local-infeasibility test."""

    def initialise(self, push: float, mu0: float) -> None:
        """Push ``z`` into the interior and set slacks ``w = max(±F, θ)`` and centred multipliers."""
        s, z = self.sets, self.z
        z[s.fixed] = self._fixed_value[s.fixed]
        z[s.lower] = np.maximum(z[s.lower], self._lo[s.lower] + push)
        z[s.upper] = np.minimum(z[s.upper], self._up[s.upper] - push)
        both = s.lower & s.upper
        z[both] = np.where(self._up[both] - self._lo[both] > 2 * push, z[both], 0.5 * (self._lo[both] + self._up[both]))
        self._residual()
        F = self._residual.out[0]
        self._wl[:] = np.where(s.lower, np.maximum(F, push), 0.0)
        self._wu[:] = np.where(s.upper, np.maximum(-F, push), 0.0)
        only_lo, only_up = s.lower & ~s.upper & s.multiplier, s.upper & ~s.lower & s.multiplier
        z[only_lo] = self._lo[only_lo] + np.maximum(mu0 / self._wl[only_lo], 1e-8)
        z[only_up] = self._up[only_up] - np.maximum(mu0 / self._wu[only_up], 1e-8)

    def run(self, settings: InteriorConfig, counters: object, *, resume: bool = False) -> tuple[bool, int, float]:
        """Iterate from ``z`` (already in ``self.z``); leaves the best iterate in ``z``.

        Args:
            settings: The parameters.
            counters: The solver's counters (``newton`` is incremented per iteration).
            resume: Continue from the state where the previous call stopped at ``switch`` (no initialisation).

        Returns:
            ``(reached natural residual ≤ switch, iterations, best natural residual)``; :attr:`infeasible` tells
            whether it stopped at the local-infeasibility test: an iterate with a multiplier
            ``≥ settings.infeasible_multiplier`` while an inequality is violated by ``≥ infeasible_violation``.
            Multipliers diverging at an infeasible point are how an interior point sees that the constraints
            have no point nearby; the thresholds are measured in ``docs/solver.md``.
        """
        z, out = self.z, self._system.out
        self.infeasible = False
        if not resume:
            self.initialise(settings.push, settings.mu0)
            self._mu[0], self._prox[0] = settings.mu0, settings.proximal
        best, iterations = math.inf, 0
        for _ in range(settings.max_iter):
            iterations += 1
            counters.newton += 1  # type: ignore[attr-defined]
            if not self._system():
                break
            relaxed, natural = float(out[2][0]), float(out[3][0])
            if not (math.isfinite(relaxed) and math.isfinite(natural)) or relaxed > settings.diverged:
                break
            if natural < best:
                best = natural
                self.best[:] = z
            if natural <= settings.switch:
                return True, iterations, best
            if out[4][0] >= settings.infeasible_multiplier and out[5][0] >= settings.infeasible_violation:
                self.infeasible = True
                break
            if relaxed <= settings.kappa * self._mu[0] and self._mu[0] > settings.mu_min:
                mu = float(self._mu[0])
                self._mu[0] = max(settings.mu_min, min(0.2 * mu, mu**1.5))
                continue
            if not self._advance(counters):
                break
        if math.isfinite(best):
            z[:] = self.best
        return False, iterations, best

    def _advance(self, counters: object) -> bool:
        """Solve for ``Δz`` at the point of the last system and take the step; ``False`` if the run must stop."""
        step = self._update.out
        self._dz[:] = self._system.out[1]
        if not self.linear.solve() or not self._update():
            return False
        if not (np.all(np.isfinite(step[0])) and np.all(np.isfinite(step[1])) and np.all(np.isfinite(step[2]))):
            return False
        if counters.expired():  # type: ignore[attr-defined]
            return False
        self.z[:] = step[0]
        self._wl[:] = step[1]
        self._wu[:] = step[2]
        return True


class Polisher:
    """Min-map Newton steps with a monotone safeguard on the natural residual.

    Args:
        funs: The functions of :func:`build_interior_functions`.
        z: The solver's iterate buffer.
        p: The parameter buffer.
        trial: The solver's trial buffer.
        merit: The solver's merit kernel bound to ``trial`` (outputs ψ and the natural residual).
    """

    def __init__(
        self, funs: dict[str, ca.Function], z: np.ndarray, p: np.ndarray, trial: np.ndarray, merit: Kernel, shift: float
    ) -> None:
        self.z, self.trial, self._merit, self.shift = z, trial, merit, shift
        self._shift = np.zeros(1)
        self._polish = Kernel(funs["polish"], [z, p, self._shift])

    def run(self, tol: float, steps: int, counters: object) -> float:
        """Up to ``steps`` accepted-only steps; returns the natural residual of ``z`` (``inf`` if not finite)."""
        self.trial[:] = self.z
        counters.fevals += 1  # type: ignore[attr-defined]
        if not self._merit():
            return math.inf
        natural = float(self._merit.out[1][0])
        for _ in range(steps):
            # a deadline bounds the polish too: each step factorises (the solver's promise is to stop before
            # a stretch that would overrun, and a polish after a timed-out phase is such a stretch)
            if not natural > tol or counters.expired():  # type: ignore[attr-defined]
                break
            counters.newton += 1  # type: ignore[attr-defined]
            self._shift[0] = max(self.shift * min(1.0, natural), 1e-14)
            if not self._polish():
                break
            self.trial[:] = self._polish.out[0]
            counters.fevals += 1  # type: ignore[attr-defined]
            if not self._merit() or not float(self._merit.out[1][0]) < natural:
                break
            self.z[:] = self.trial
            natural = float(self._merit.out[1][0])
        return natural if math.isfinite(natural) else math.inf
