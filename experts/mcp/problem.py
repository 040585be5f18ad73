"""The data types of :mod:`experts.mcp.solver`: problem, configuration, status, result and the per-solve counters.

They live apart from the solver so that the method modules (:mod:`experts.mcp.semismooth`) can import them
without an import cycle; import them from :mod:`experts.mcp.solver`, which re-exports them (the problem definition
is in its docstring).
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np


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


# ============================================================================================ configuration & result
_LINEAR_SOLVERS = ("lu", "qr", "csparse", "lapacklu", "lapackqr", "mumps")
METHODS = ("auto", "semismooth", "interior")


@dataclass(frozen=True)
class SolverConfig:
    """Options of :class:`experts.mcp.solver.MCPSolver`; validated on construction.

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
        linear_solver: Solver of the (unsymmetric) Newton systems of the semismooth and interior-point methods:
            ``"lu"``, the project's sparse LU with refactorisation (:mod:`experts.mcp.lu`; it needs ``codegen``
            and gcc, and falls back to ``"qr"`` without them), or a CasADi plugin: ``"qr"`` (CasADi's
            code-generated sparse QR), ``"csparse"``, ``"lapacklu"``, ``"lapackqr"``, ``"mumps"``.
        codegen: Compile the iteration functions to C with gcc (cached on disk); falls back to the
            interpreted CasADi functions if compilation fails.
        cache_dir: Directory of compiled code; ``None`` uses ``$HRC_MCP_CACHE`` or ``~/.cache/hrc_game/mcp``.
        method: ``"semismooth"`` (the penalised Fischer–Burmeister Newton method of :mod:`experts.mcp.semismooth`),
            ``"interior"`` (the primal-dual interior-point method of :mod:`experts.mcp.interior`, polished) or
            ``"auto"``: interior point for cold starts and semismooth Newton for warm starts, each falling back
            to the other (see :class:`experts.mcp.solver.MCPSolver` for the measurements behind it).
        ip_max_iter: Maximum interior-point iterations per attempt, in ``[1, 10⁵]``.
        ip_proximal: Proximal shift ``δ_w ≥ 0`` on the stationarity rows of the interior-point matrix.
        ip_mu0: Initial barrier parameter ``μ₀ > 0`` (also the centring of the initial multipliers).
        ip_switch: Natural residual at which the interior point hands over to the polish, in ``(0, 1)``.
        ip_handover_iter: If the polish fails after the interior point reached ``ip_switch``, this many
            semismooth iterations from its iterate come first (``0``: none), in ``[0, 10⁵]``; only if they do not
            converge does the interior point resume to the tolerance. Near a solution the semismooth method
            usually needs one or two, where the resumed interior point often runs its whole ``ip_max_iter``.
        polish_steps: Min-map Newton polish steps after a phase ends near a solution, in ``[0, 100]``.
        polish_from: Largest natural residual from which a failed semismooth solve is polished, in ``(0, inf)``.
        polish_shift: Levenberg–Marquardt damping of the polish, relative to the natural residual, in ``(0, inf)``.
        cold_semismooth_iter: ``"auto"`` cold starts first try this many semismooth iterations (0: none): where
            they suffice they keep the semismooth method's equilibrium (the interior point, which has no
            second-order safeguard, can end at a KKT point that is not a player's local minimum).
        warm_semismooth_iter: Iteration cap of the first, semismooth, phase of an ``"auto"`` warm start before
            it hands over to the interior point (then semismooth Newton again with the rest of ``max_iter``);
            ``0`` lets it run until it converges, stalls or uses the whole budget.
        infeasible_multiplier: Local-infeasibility test of the interior point, multiplier part, in ``(0, inf]``:
            the solve stops as :attr:`MCPStatus.INFEASIBLE` once an interior-point iterate has a multiplier
            ``≥ infeasible_multiplier`` while a constraint it multiplies is violated by ``≥ infeasible_violation``;
            ``inf`` switches the test off (every solve then runs to convergence or the end of ``max_iter``).
        infeasible_violation: Local-infeasibility test, violation part (``F_i < 0`` on a multiplier row), in
            ``(0, inf)``.

    ``warm_semismooth_iter=30`` by default, the closed-loop hand-over measured in ``docs/solver.md``: with it an
    unshifted or stale warm start converges. ``max_iter=1000`` by default keeps every one of 1024 random cold
    instances converging (300, the receding-horizon expert's budget, loses 7 of them). The infeasibility test
    (``infeasible_multiplier=1e6``, ``infeasible_violation=1e-2``) is the one measured in ``docs/solver.md``: it
    stops most solves of an infeasible game after a few dozen iterations instead of the whole budget, and it
    stopped none of 1024 random cold instances.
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
    linear_solver: str = "lu"
    codegen: bool = True
    cache_dir: str | None = None
    method: str = "auto"
    ip_max_iter: int = 150
    ip_proximal: float = 0.1
    ip_retry: tuple[float, ...] = (1.0, 3.0)
    ip_mu0: float = 0.1
    ip_switch: float = 1e-5
    ip_handover_iter: int = 5
    polish_steps: int = 5
    polish_from: float = 1e-3
    polish_shift: float = 1e-2
    warm_semismooth_iter: int = 30
    cold_semismooth_iter: int = 25
    infeasible_multiplier: float = 1e6
    infeasible_violation: float = 1e-2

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
        _check_int("ip_handover_iter", self.ip_handover_iter, 0, 100_000)
        _check_int("polish_steps", self.polish_steps, 0, 100)
        _check_open("polish_from", self.polish_from, 0.0, math.inf)
        _check_open("polish_shift", self.polish_shift, 0.0, math.inf)
        _check_int("cold_semismooth_iter", self.cold_semismooth_iter, 0, 100_000)
        _check_int("warm_semismooth_iter", self.warm_semismooth_iter, 0, 100_000)
        _check_int("max_iter", self.max_iter, 1, 100_000)
        if not (isinstance(self.infeasible_multiplier, float | int) and not isinstance(self.infeasible_multiplier, bool)
                and 0.0 < self.infeasible_multiplier <= math.inf):  # fmt: skip
            raise ValueError(f"infeasible_multiplier must be in (0, inf], got {self.infeasible_multiplier!r}")
        _check_open("infeasible_violation", self.infeasible_violation, 0.0, math.inf)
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
    """Outcome of :meth:`experts.mcp.solver.MCPSolver.solve`."""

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
    TIME_LIMIT = "time_limit"
    """The solve's ``time_limit`` passed before convergence (the best iterate so far is returned)."""
    INFEASIBLE = "infeasible"
    """Local infeasibility: an interior-point iterate violated a constraint while its multiplier diverged
    (``SolverConfig.infeasible_multiplier``), the sign that no point near the start satisfies the constraints;
    the solve stops there instead of running the rest of its budget. A test, not a certificate: the
    least-violation problem (for the payload game, the soft game of :mod:`experts.game.slack`) certifies it."""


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
        solve_time: Wall time of :meth:`experts.mcp.solver.MCPSolver.solve` [s].
        pivots: The pivot order of the semismooth Newton systems' sparse LU at the end of the solve
            (:class:`experts.mcp.lu.Pivots`), for the ``pivots`` argument of the next solve of a nearby problem;
            ``None`` without the LU or a factorisation.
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
    pivots: Any = None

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


@dataclass
class Counters:
    """Work counters of one solve, shared by all its methods (reported in :class:`MCPResult`).

    ``history`` holds the merit of every accepted semismooth iterate of the solve (the non-monotone reference);
    ``deadline`` is the ``time.perf_counter()`` instant by which every method stops (``inf``: none);
    ``started`` the instant the solve started (its first stretch is measured from it; ``-inf``: from the first
    check). ``first_stretches`` holds, per phase begun with :meth:`begin`, the time from its start to its first
    check.
    """

    fevals: int = 0
    newton: int = 0
    fallback: int = 0
    history: list[float] = field(default_factory=list)
    deadline: float = math.inf
    started: float = -math.inf
    first_stretches: dict[str, float] = field(default_factory=dict)
    _last_check: float = field(default=-math.inf, repr=False)
    _longest_gap: float = field(default=0.0, repr=False)
    _phase: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self._last_check = self.started

    def expired(self) -> bool:
        """Whether the work up to the next check would end past the deadline (no clock read without one).

        The methods check once or twice per iteration. The longest time seen between two checks of this solve
        predicts the next stretch, so a method stops before a stretch that would overrun the deadline instead
        of after it (the overrun is then the packing of the result, not an iteration, on any machine). The
        first stretch of a phase begun with :meth:`begin` (its initialisation, a first factorisation of its own
        system) is recorded in ``first_stretches`` instead: it says nothing of the phase's later stretches.
        """
        if self.deadline == math.inf:
            return False
        now = self._lap()
        return now + self._longest_gap > self.deadline

    def begin(self, phase: str, ahead: float = 0.0) -> bool:
        """Whether a phase would end past the deadline before its first check; if not, time that stretch.

        Args:
            phase: The phase's name, the key of its stretch in ``first_stretches``.
            ahead: The predicted time [s] from the phase's start to its first check (the longest such stretch
                of earlier solves); the longest stretch of this solve predicts it if that is longer.

        Returns:
            ``True`` if the phase must not start (no clock read without a deadline, and then ``False``).
        """
        if self.deadline == math.inf:
            return False
        now = self._lap()
        if now + max(ahead, self._longest_gap) > self.deadline:
            return True
        self._phase = phase
        return False

    def _lap(self) -> float:
        """Read the clock and record the stretch since the last check (a phase's first, or a general one)."""
        now = time.perf_counter()
        if self._last_check > -math.inf:
            gap = now - self._last_check
            if self._phase is None:
                self._longest_gap = max(self._longest_gap, gap)
            else:
                self.first_stretches[self._phase] = max(self.first_stretches.get(self._phase, 0.0), gap)
                self._phase = None
        self._last_check = now
        return now
