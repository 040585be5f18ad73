"""Mixed complementarity problems and their solver.

``MCPProblem`` is what a model (``experts.game.structure``) hands over; ``MCPSolver`` is built once per problem and
solved many times: semismooth Newton (warm starts), a primal-dual interior point (:mod:`experts.mcp.interior`,
cold starts) or the measured combination ``method="auto"`` (see :class:`MCPSolver`).

A box-constrained MCP with parameters ``p``: find ``z ∈ [l, u]`` such that for every ``i``

    z_i = l_i  ⇒  F_i(z; p) ≥ 0,     l_i < z_i < u_i  ⇒  F_i(z; p) = 0,     z_i = u_i  ⇒  F_i(z; p) ≤ 0.

Free variables have ``l_i = −∞, u_i = +∞`` (so ``F_i = 0``); a multiplier ``λ ≥ 0`` of a constraint
``g(z) ≥ 0`` has ``l_i = 0, u_i = +∞`` and ``F_i = g``. The natural (min-map) residual is
``z − mid(l, u, z − F(z))`` and convergence means its ∞-norm is ≤ ``tol`` (1e-6 by default).

The data types (problem, configuration, status, result) are defined in :mod:`experts.mcp.problem` and re-exported
here; the semismooth Newton method is :mod:`experts.mcp.semismooth`, the interior point :mod:`experts.mcp.interior`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import casadi as ca
import numpy as np

from experts.mcp.interior import InteriorConfig, InteriorPoint, InteriorSets, Polisher, build_interior_functions
from experts.mcp.kernels import Kernel, compile_kernels
from experts.mcp.lu import Pivots, SparseLU, load_library
from experts.mcp.problem import METHODS, Counters, MCPProblem, MCPResult, MCPStatus, RowKind, SolverConfig
from experts.mcp.semismooth import SemismoothNewton, build_semismooth_functions

__all__ = ["METHODS", "MCPProblem", "MCPResult", "MCPSolver", "MCPStatus", "RowKind", "SolverConfig"]

FIRST_STRETCH_DECAY = 0.9
"""Per solve with a time limit, the factor on the remembered longest first stretch of each phase (the time from
a phase's start to its first clock check), so that one slow stretch (a preempted process) does not hold back the
phases of every later solve."""


class MCPSolver:
    r"""Solver of a box MCP, built once and solved many times: semismooth Newton, interior point, or both.

    ``"semismooth"`` is the penalised Fischer–Burmeister semismooth Newton method of :mod:`experts.mcp.semismooth`
    (Chen, Chen & Kanzow, Math. Program. 88, 2000), globalised like the SEMISMOOTH code of Munson, Facchinei,
    Ferris, Fischer & Kanzow (INFORMS J. Computing 13, 2001): Newton steps on ``Φ(z) = 0`` with a non-monotone
    Armijo search on ``ψ = ½‖Φ‖²``, Levenberg–Marquardt and gradient fallbacks; quadratic near a BD-regular
    solution, and a warm start at a solution stops at iteration 0.

    Every kernel (merit, Newton step with its factorisation, fallbacks) is one CasADi Function, optionally
    compiled to C, called through preallocated buffers: the Python loop only compares floats.

    **Methods** (``SolverConfig.method``). ``"interior"`` is the primal-dual interior-point method of
    :mod:`experts.mcp.interior` (Nocedal & Wright ch. 19; Facchinei & Pang ch. 11; MixedComplementarityProblems.jl):
    regularised Newton steps on ``[F − w; y∘w − μ] = 0`` with fraction-to-the-boundary, one compiled kernel and
    one sparse QR of a fixed pattern per iteration, handed at natural residual ``ip_switch`` to a min-map Newton
    polish (Levenberg–Marquardt damped, so dependent active constraints do not blow it up); if the polish fails,
    ``ip_handover_iter`` semismooth iterations from the interior point's iterate come first, and only if they do
    not converge does the interior point resume to ``0.1·tol``, then semismooth Newton starts from its best
    iterate; a failed
    attempt is retried with the larger proximal shifts ``ip_retry``. ``"auto"`` (the default) runs the interior
    point first for cold starts (after a short semismooth attempt, ``cold_semismooth_iter``) and semismooth
    Newton first for warm starts (``solve(..., warm=True)``; capped by ``warm_semismooth_iter``), each falling
    back to the other. An interior-point iterate whose multipliers diverge at a point that violates a constraint
    ends the solve as :attr:`MCPStatus.INFEASIBLE` (``SolverConfig.infeasible_multiplier``; no retry follows).
    What these choices rest on (measured on the payload game) is in ``docs/solver.md``.

    Attributes:
        problem: The MCP.
        config: The solver configuration.
        build_time: Seconds spent in the constructor (symbolics, code generation, compilation).
        compiled: Whether the kernels run as gcc-compiled code (else CasADi's virtual machine).
    """

    def __init__(self, problem: MCPProblem, config: SolverConfig | None = None) -> None:
        start = time.perf_counter()
        self.problem = problem
        self.config = config if config is not None else SolverConfig()
        n = problem.n
        self._z, self._trial = np.zeros(n), np.zeros(n)
        self._p = np.zeros(problem.n_param)
        use_lu = self.config.linear_solver == "lu" and self.config.codegen
        library = load_library(self.config.cache_dir) if use_lu else None
        fallback = "qr" if self.config.linear_solver == "lu" else self.config.linear_solver
        plugin = None if library is not None else fallback
        funs = build_semismooth_functions(problem, self.config, plugin)
        funs["report"] = _report_function(problem)
        sets = InteriorSets.of(problem.lower, problem.upper, problem.n_primal)
        funs.update(build_interior_functions(problem, problem.row_kind == RowKind.STATIONARITY, plugin))
        compiled = compile_kernels(funs, self.config.cache_dir) if self.config.codegen else None
        self.compiled = compiled is not None
        funs = compiled or funs
        self._merit = Kernel(funs["merit"], [self._trial, self._p])
        self._report = Kernel(funs["report"], [self._z, self._p])
        self._semismooth_newton = SemismoothNewton(
            funs, self.config, self._z, self._p, self._trial, self._merit, library
        )
        self._interior = InteriorPoint(
            funs, sets, problem.lower, problem.upper, self._z, self._p, self._report, library
        )
        self.linear_solver = "lu" if library is not None else plugin
        """The linear solver in use: ``"lu"`` (:class:`experts.mcp.lu.SparseLU`) or a CasADi plugin name."""
        self._polisher = Polisher(funs, self._z, self._p, self._trial, self._merit, self.config.polish_shift)
        self._settings = InteriorConfig(
            max_iter=self.config.ip_max_iter, switch=self.config.ip_switch, mu0=self.config.ip_mu0,
            proximal=self.config.ip_proximal, infeasible_multiplier=self.config.infeasible_multiplier,
            infeasible_violation=self.config.infeasible_violation,
        )  # fmt: skip
        self._default_z0 = np.clip(0.0, problem.lower, problem.upper)
        self._residuals = _Residuals(problem)
        self._start = np.zeros(n)
        self._first_stretch: dict[str, float] = {}
        self.build_time = time.perf_counter() - start

    # ------------------------------------------------------------------------------------------ public
    def solve(
        self,
        p: Any,
        z0: Any = None,
        *,
        warm: bool | None = None,
        time_limit: float | None = None,
        pivots: Any = None,
        interior_first: bool = False,
    ) -> MCPResult:
        """Solve the MCP at parameters ``p`` from ``z0``; never raises on failure (see ``status``).

        Args:
            p: Parameters, ``(n_param,)`` or ``(n_param, 1)``, finite.
            z0: Initial guess ``(n,)`` (e.g. the previous solution shifted); ``None`` uses ``clip(0, l, u)``.
            warm: Whether ``z0`` is a warm start (a nearby solution, primal and dual); it selects the first
                method of ``method="auto"``. ``None`` means ``z0 is not None``.
            time_limit: Wall-time budget [s] in ``(0, inf)``, counted from the call; every method stops before
                an iteration that would end past it (predicted from the longest stretch between its clock checks
                so far, :meth:`experts.mcp.problem.Counters.expired`), a later phase starts only if its first
                stretch fits (predicted from the longest of earlier solves, decaying by
                :data:`FIRST_STRETCH_DECAY` per solve), and the solve returns :attr:`MCPStatus.TIME_LIMIT` with
                its best iterate (unless it converged).
                ``None``: no limit (the result then depends only on ``p`` and ``z0``, not on the machine's speed).
            pivots: The :attr:`MCPResult.pivots` of an earlier solve of a nearby problem (the previous step of a
                receding horizon): the first Newton system refactorises with them instead of factorising afresh,
                which saves most of its cost. They are then an input of the solve like ``z0`` (its result depends
                on them at round-off level); ``None`` (or pivots of another problem) factorises afresh.
            interior_first: With ``method="auto"``, start with the interior point, skipping the capped semismooth
                lead (warm or cold); semismooth Newton stays the last resort. For a start the semismooth method is
                known to creep from (a stale warm start under a time limit), where the lead's iterations would only
                shorten the interior point's budget. Ignored by the other methods.

        Returns:
            The result; ``result.converged`` tells whether the natural residual is ≤ ``tol``.

        Raises:
            ValueError: ``p`` or ``z0`` has the wrong size or is not finite, or ``time_limit`` is not in
                ``(0, inf)``.
        """
        start = time.perf_counter()
        if time_limit is not None and not (
            isinstance(time_limit, float | int) and not isinstance(time_limit, bool) and 0 < time_limit < math.inf
        ):
            raise ValueError(f"time_limit must be in (0, inf) seconds or None, got {time_limit!r}")
        self._p[:] = _as_vector("p", p, self.problem.n_param)
        self._start[:] = self._default_z0 if z0 is None else _as_vector("z0", z0, self.problem.n)
        warm = z0 is not None if warm is None else bool(warm)
        deadline = math.inf if time_limit is None else start + float(time_limit)
        counters = Counters(deadline=deadline, started=start)
        # a solve depends on its inputs only: no pivot order carries over from an earlier solve unless given
        self._semismooth_newton.linear.reset()
        self._interior.linear.reset()
        if pivots is not None and isinstance(self._semismooth_newton.linear, SparseLU):
            self._semismooth_newton.linear.load(pivots)
        opts = self.config
        status, iterations = MCPStatus.MAX_ITERATIONS, 0
        for index, (phase, parameter) in enumerate(self._phases(warm, interior_first)):
            remaining = opts.max_iter - iterations
            if remaining <= 0:
                break
            if index and self._begin(counters, phase):
                status = MCPStatus.TIME_LIMIT
                break
            self._z[:] = self._start
            self._trial[:] = self._z
            if phase == "semismooth":  # parameter: an iteration cap of the phase, 0 for the whole budget left
                status, used = self._semismooth(counters, min(int(parameter) or remaining, remaining))
            else:
                status, used = self._interior_point(counters, parameter, remaining)
            iterations += used
            if status is MCPStatus.CONVERGED or status is MCPStatus.INFEASIBLE:
                break
            if counters.expired():
                status = MCPStatus.TIME_LIMIT
                break
        if deadline < math.inf:
            for phase in {*self._first_stretch, *counters.first_stretches}:
                seen = counters.first_stretches.get(phase, 0.0)
                self._first_stretch[phase] = max(FIRST_STRETCH_DECAY * self._first_stretch.get(phase, 0.0), seen)
        return self._finish(status, iterations, counters, start)

    def newton_pivots(self, p: Any, z: Any) -> Pivots | None:
        """The pivot order of the sparse LU of the semismooth Newton matrix at ``(p, z)``, for :meth:`solve`.

        A solve that starts from them refactorises its first Newton system instead of factorising it (and
        factorises afresh if a pivot no longer passes the threshold), so pivots taken at a typical start serve
        every start of that kind. ``None`` without the sparse LU or if that matrix is singular.

        Raises:
            ValueError: ``p`` or ``z`` has the wrong size or is not finite.
        """
        linear = self._semismooth_newton.linear
        if not isinstance(linear, SparseLU):
            return None
        self._p[:] = _as_vector("p", p, self.problem.n_param)
        self._z[:] = _as_vector("z", z, self.problem.n)
        return self._semismooth_newton.factor_pivots()

    # ------------------------------------------------------------------------------------------ internals
    def _phases(self, warm: bool, interior_first: bool) -> list[tuple[str, float]]:
        """The methods a solve runs in order, each with its parameter (an iteration cap or a proximal shift)."""
        opts = self.config
        interior = [("interior", proximal) for proximal in (opts.ip_proximal, *opts.ip_retry)]
        if opts.method == "semismooth":
            return [("semismooth", 0.0)]
        if opts.method == "interior":
            return interior
        if interior_first:
            return [*interior, ("semismooth", 0.0)]
        if warm and opts.warm_semismooth_iter == 0:
            return [("semismooth", 0.0), *interior]
        first = opts.warm_semismooth_iter if warm else opts.cold_semismooth_iter
        lead = [("semismooth", float(first))] if first else []  # 0: no capped semismooth attempt first
        # the last resort restarts semismooth Newton from z0 with the rest of the budget (it repeats the capped
        # lead's first steps, but its non-monotone reference carries over through ``counters``)
        return [*lead, *interior, ("semismooth", 0.0)]

    def _begin(self, counters: Counters, phase: str) -> bool:
        """Whether a phase (or a sub-phase) would overrun the deadline before its first clock check.

        A phase's first stretch (the interior point's initialisation and first factorisation of its own, larger
        system; semismooth Newton's fresh factorisation) can take ten times an iteration of the phase before it,
        so the longest stretch of this solve does not predict it; the longest of earlier solves does.
        """
        return counters.begin(phase, self._first_stretch.get(phase, 0.0))

    def _semismooth(self, counters: Counters, max_iter: int) -> tuple[MCPStatus, int]:
        """The semismooth Newton method from ``z``, then the polish if it ends near a solution."""
        status, iterations = self._semismooth_newton.run(counters, max_iter)
        if status is MCPStatus.CONVERGED or status is MCPStatus.NUMERICAL_ERROR:
            return status, iterations
        return self._polish(status, iterations, counters)

    def _interior_point(self, counters: Counters, proximal: float, budget: int) -> tuple[MCPStatus, int]:
        """The interior-point method from ``z``, then the polish.

        If the polish fails, a few semismooth iterations from the interior point's iterate
        (``ip_handover_iter``) come first; if they do not converge, the interior point resumes to the tolerance,
        then semismooth Newton starts from its best iterate.
        """
        opts = self.config
        settings = dataclasses.replace(self._settings, proximal=proximal, max_iter=min(self._settings.max_iter, budget))
        reached, iterations, best = self._interior.run(settings, counters)
        ended = self._interior_outcome(best, counters)
        if ended is not None:
            return ended, iterations
        status = MCPStatus.MAX_ITERATIONS
        if reached or best <= opts.polish_from:
            status, iterations = self._polish(status, iterations, counters)
            if status is MCPStatus.CONVERGED:
                return status, iterations
        return self._interior_tail(counters, settings, status, iterations, budget, reached)

    def _interior_tail(
        self,
        counters: Counters,
        settings: InteriorConfig,
        status: MCPStatus,
        iterations: int,
        budget: int,
        reached: bool,
    ) -> tuple[MCPStatus, int]:
        """After an interior-point run whose polish failed: hand-over, resumed run, last semismooth run.

        Each starts only if its first stretch fits in the time left (:meth:`_begin`).
        """
        if reached and iterations < budget:
            ended, iterations = self._resume(counters, settings, iterations, budget)
            if ended is not None:
                return ended, iterations
        if iterations >= budget:
            return status, iterations
        if self._begin(counters, "semismooth"):
            return MCPStatus.TIME_LIMIT, iterations
        self._trial[:] = self._z
        status, used = self._semismooth(counters, budget - iterations)
        return status, iterations + used

    def _resume(
        self, counters: Counters, settings: InteriorConfig, iterations: int, budget: int
    ) -> tuple[MCPStatus | None, int]:
        """The hand-over, then the interior point resumed to ``0.1·tol``.

        Returns:
            The status they end the phase with (``None``: it goes on) and the iterations so far.
        """
        opts = self.config
        if opts.ip_handover_iter:
            if self._begin(counters, "semismooth"):
                return MCPStatus.TIME_LIMIT, iterations
            handed, used = self._handover(counters, min(opts.ip_handover_iter, budget - iterations))
            iterations += used
            if handed:
                return MCPStatus.CONVERGED, iterations
        if iterations >= budget:
            return None, iterations
        if counters.expired():
            return MCPStatus.TIME_LIMIT, iterations
        settings = dataclasses.replace(
            settings, switch=0.1 * opts.tol, max_iter=min(settings.max_iter, budget - iterations)
        )
        _, used, best = self._interior.run(settings, counters, resume=True)
        iterations += used
        if best <= opts.tol or self._interior.infeasible:
            return (MCPStatus.CONVERGED if best <= opts.tol else MCPStatus.INFEASIBLE), iterations
        return None, iterations

    def _handover(self, counters: Counters, max_iter: int) -> tuple[bool, int]:
        """A few semismooth iterations from the interior point's iterate; whether they converged.

        If they do not, ``z`` is put back, so that the interior point resumes from its own state.
        """
        saved = self._z.copy()
        self._trial[:] = self._z
        status, used = self._semismooth_newton.run(counters, max_iter)
        if status is MCPStatus.CONVERGED:
            return True, used
        self._z[:] = saved
        return False, used

    def _interior_outcome(self, best: float, counters: Counters) -> MCPStatus | None:
        """The status an interior-point run ends the phase with (``None``: the phase goes on)."""
        if self._interior.infeasible:
            return MCPStatus.INFEASIBLE
        if not math.isfinite(best):
            return MCPStatus.NUMERICAL_ERROR
        if best <= self.config.tol:
            return MCPStatus.CONVERGED
        return MCPStatus.TIME_LIMIT if counters.expired() else None

    def _polish(self, status: MCPStatus, iterations: int, counters: Counters) -> tuple[MCPStatus, int]:
        """Min-map Newton steps from ``z`` when its natural residual is ≤ ``polish_from``."""
        opts = self.config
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

    def _finish(self, status: MCPStatus, iterations: int, counters: Counters, start: float) -> MCPResult:
        problem, z = self.problem, self._z
        projected = False
        if status is MCPStatus.CONVERGED:
            # The FB iterate may sit 1e-12 outside the box; keep the projection if it is still converged.
            np.clip(z, problem.lower, problem.upper, out=self._trial)
            projected = self._merit() and self._merit.out[1][0] <= self.config.tol
            if projected:
                z[:] = self._trial
        if not projected:
            self._trial[:] = z
            self._merit()
        self._report()
        out = self._report.out
        if math.isfinite(out[4][0]):
            stationarity, feasibility, complementarity = float(out[1][0]), float(out[2][0]), float(out[3][0])
        else:  # NaN propagates (the compiled fmax would drop it)
            stationarity, feasibility, complementarity = self._residuals(z, out[0])
        z_out = z.copy()
        z_out.setflags(write=False)
        linear = self._semismooth_newton.linear
        pivots = linear.pivots() if isinstance(linear, SparseLU) else None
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
            pivots=pivots,
        )


def _report_function(problem: MCPProblem) -> ca.Function:
    """``report(z, p) → (F, stationarity, feasibility, complementarity, Σz + ΣF)`` (see :class:`MCPResult`).

    The last output is finite iff ``z`` and ``F`` are, i.e. iff the compiled norms (whose ``fmax`` drops NaN)
    are exact.
    """
    z, F, index = problem.z, problem.F, _Residuals(problem)
    lo, up = ca.DM(problem.lower), ca.DM(problem.upper)

    def largest(*parts: ca.SX) -> ca.SX:
        return ca.mmax(ca.vertcat(ca.SX(0.0), *parts))

    has_lo, has_up = np.flatnonzero(np.isfinite(problem.lower)), np.flatnonzero(np.isfinite(problem.upper))
    lower, upper = index.comp_lower, index.comp_upper
    stationarity = largest(ca.fabs(F[index.stationarity.tolist()]))
    feasibility = largest(
        ca.fabs(F[index.equality.tolist()]),
        lo[has_lo.tolist()] - z[has_lo.tolist()],
        z[has_up.tolist()] - up[has_up.tolist()],
        -F[index.lower_only.tolist()],
        F[index.upper_only.tolist()],
    )
    complementarity = largest(
        ca.fmin(ca.fmax(z[lower.tolist()] - lo[lower.tolist()], 0), ca.fmax(F[lower.tolist()], 0)),
        ca.fmin(ca.fmax(up[upper.tolist()] - z[upper.tolist()], 0), ca.fmax(-F[upper.tolist()], 0)),
    )
    check = ca.sum1(z) + ca.sum1(F)
    return ca.Function("mcp_report", [z, problem.p], [F, stationarity, feasibility, complementarity, check])


class _Residuals:
    """Stationarity, feasibility and complementarity ∞-norms (see :class:`MCPResult`); NaN propagates.

    The row index sets of the problem are computed once.
    """

    def __init__(self, problem: MCPProblem) -> None:
        lo, up, kinds = problem.lower, problem.upper, problem.row_kind
        comp, has_lo, has_up = kinds == RowKind.COMPLEMENTARITY, np.isfinite(lo), np.isfinite(up)
        self.lo, self.up = lo, up
        self.stationarity = np.flatnonzero(kinds == RowKind.STATIONARITY)
        self.equality = np.flatnonzero(kinds == RowKind.EQUALITY)
        self.lower_only = np.flatnonzero(comp & has_lo & ~has_up)
        self.upper_only = np.flatnonzero(comp & has_up & ~has_lo)
        self.comp_lower, self.comp_upper = np.flatnonzero(comp & has_lo), np.flatnonzero(comp & has_up)

    def __call__(self, z: np.ndarray, F: np.ndarray) -> tuple[float, float, float]:
        """The three ∞-norms at ``z`` with ``F = F(z)``."""
        lo, up = self.lo, self.up
        lower, upper = self.comp_lower, self.comp_upper
        with np.errstate(invalid="ignore"):
            feasibility = (
                _max0(np.abs(F[self.equality])),
                _max0(lo - z),
                _max0(z - up),
                _max0(-F[self.lower_only]),
                _max0(F[self.upper_only]),
            )
            complementarity = (
                _max0(np.minimum(np.maximum(z[lower] - lo[lower], 0.0), np.maximum(F[lower], 0.0))),
                _max0(np.minimum(np.maximum(up[upper] - z[upper], 0.0), np.maximum(-F[upper], 0.0))),
            )
        return _max0(np.abs(F[self.stationarity])), _max0(np.array(feasibility)), _max0(np.array(complementarity))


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
