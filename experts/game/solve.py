"""Solving the payload game: one call from a measured state to an equilibrium (:func:`solve_game`).

The structure of :mod:`experts.game.structure` and its :class:`~experts.mcp.MCPSolver` are built once per
``(N, K, n_p)`` and cached; each call only packs the parameters, solves and unpacks the trajectories. A call
solves the game of the obstacles its plans can reach (:mod:`experts.game.screening`): the same solutions, on
the structure with that many slots.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from experts.game import screening
from experts.game.model import check_count, finite_array, obstacle_array
from experts.game.second_order import prepare as prepare_second_order
from experts.game.second_order import second_order as second_order_check
from experts.game.slack import ObstacleSlack, multiplier_bound
from experts.game.structure import GameStructure, build_game
from experts.mcp import MCPSolver, MCPStatus, SolverConfig
from hrc_env.config import TaskConfig

OVERRIDES = ("dt", "payload_length", "band_tolerance", "lambda_a", "lambda_s", "v_max", "a_max")
"""The task values :func:`solve_game` accepts as keyword overrides of its ``config``."""


@dataclass(frozen=True, eq=False)
class GameSolution:
    """An equilibrium (or the last iterate of a failed solve) of :func:`solve_game`.

    Attributes:
        positions: ``(2, N+1, 2)`` positions, ``k = 0`` (the measured state) included [m].
        velocities: ``(2, N+1, 2)`` velocities, ``k = 0`` included [m/s].
        accelerations: ``(2, N, 2)`` accelerations ``a(0..N−1)`` [m/s²].
        slack: ``(N,)`` band slack ``s(1..N)`` [m²].
        obstacle_slack: ``(K, N)`` obstacle slack ``t`` of a soft game (:mod:`experts.game.slack`), zeros in a
            hard one [m].
        converged: Whether the natural residual reached the solver tolerance.
        residual: Natural-residual ∞-norm.
        iterations: Newton iterations.
        solve_time: Wall time of the solve (excluding any build) [s].
        status: The solver status.
        z: The MCP vector (read-only).
        multipliers: Multipliers by group (:meth:`GameStructure.multipliers`).
        stationarity: ∞-norm of the stationarity rows.
        feasibility: Constraint and sign violation (see :class:`experts.mcp.solver.MCPResult`).
        complementarity: Complementarity violation (see :class:`experts.mcp.solver.MCPResult`).
        parameters: The parameter vector ``p`` of the solve.
        structure: The structure it was solved with.
        local_equilibrium: Whether both players' reduced Hessians are positive definite at the solution, each
            plan a strict local best response (:func:`experts.game.second_order.second_order`); ``None`` when
            :func:`solve_game` did not check it.
        pivots: The pivot order of the solver's sparse LU at the end of the solve
            (:attr:`experts.mcp.MCPResult.pivots`), for :func:`solve_game`'s ``pivots`` of the next step.
    """

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    slack: np.ndarray
    obstacle_slack: np.ndarray
    converged: bool
    residual: float
    iterations: int
    solve_time: float
    status: MCPStatus
    z: np.ndarray
    multipliers: dict[str, np.ndarray]
    stationarity: float
    feasibility: float
    complementarity: float
    parameters: np.ndarray
    structure: GameStructure
    local_equilibrium: bool | None = None
    pivots: Any = None

    @property
    def soft(self) -> bool:
        """Whether this is a solution of the soft game (obstacle slack, :mod:`experts.game.slack`)."""
        return self.structure.soft_obstacles

    @property
    def multiplier_bound(self) -> float:
        """The robot's largest obstacle-multiplier sum per obstacle and step.

        See :func:`experts.game.slack.multiplier_bound`; below the soft game's slope ``λ_o`` the penalty is
        exact.
        """
        s = self.structure
        shape = (s.n_obstacles, s.horizon, s.segment_samples + 1)
        robot = self.parameters[s.p_layout.slice("w2")][2 * s.horizon :].reshape(shape)
        return multiplier_bound(self.multipliers["obstacle"], robot)

    @property
    def penalty_ratio(self) -> float:
        """:attr:`multiplier_bound` over the slack's slope ``λ_o`` (below 1: exact); NaN for a hard game."""
        if not self.soft:
            return float("nan")
        return self.multiplier_bound / float(self.parameters[self.structure.p_layout.slice("lambda_o")][0])

    def shifted(self) -> np.ndarray:
        """The warm start of the next receding-horizon step (:meth:`GameStructure.shift`)."""
        dt = float(self.parameters[self.structure.p_layout.slice("dt")][0])
        return self.structure.shift(self.z, dt)


CURVATURE_RETRY = {"method": "interior", "ip_proximal": 1.0}
"""The solver options of :func:`solve_game`'s second-order safeguard: a converged solution that fails the
second-order check (a saddle of a player's problem) is solved again from the same start by the interior point
alone with a stronger proximal term. On 1024 random cold instances the default solve ended at a saddle of the
robot's problem 14 times, and this retry found a local equilibrium in all 14 (``docs/solver.md``)."""


def game_solver(key: tuple[int, int, int, bool], solver: SolverConfig | None = None) -> MCPSolver:
    """The :class:`MCPSolver` of ``build_game(*key)``, built once per structure and solver configuration (cached)."""
    return _game_solver(tuple(key), solver)  # one cache entry whether ``solver`` is passed or defaulted


@functools.lru_cache(maxsize=64)
def _game_solver(key: tuple[int, int, int, bool], solver: SolverConfig | None) -> MCPSolver:
    return MCPSolver(build_game(*key).problem, solver)


game_solver.cache_info = _game_solver.cache_info  # type: ignore[attr-defined]


@functools.lru_cache(maxsize=64)
def cold_pivots(key: tuple[int, int, int, bool], solver: SolverConfig | None = None) -> Any:
    """The pivot order a cold solve of structure ``key`` starts from (:meth:`MCPSolver.newton_pivots`).

    They are those of the Newton matrix at :meth:`GameStructure.initial_guess` of one fixed instance: both players
    at rest on the band, their targets 4 m ahead, the obstacles 2 m ahead in a row, α = ½. A cold start is
    always of that kind (plans at rest, zero multipliers), so its first Newton system is refactorised with them
    (about a factorisation saved per cold solve) rather than factorised. A function of the structure only, so a
    cold solve still depends on its inputs alone. ``None`` without the sparse LU.
    """
    structure = build_game(*key)
    d, K = TaskConfig().payload_length, key[1]
    x0 = np.array([[0.0, 0.0, 0.0, 0.0], [d, 0.0, 0.0, 0.0]])
    obstacles = [[d / 2 + 1.5 * (j - (K - 1) / 2), 2.0, 0.4] for j in range(K)]
    p = structure.parameters(x0, x0[:, :2] + [0.0, 4.0], obstacles, 0.5)
    return game_solver(key, solver).newton_pivots(p, structure.initial_guess(p))


def _effective(solver: SolverConfig | None, soft: bool) -> SolverConfig | None:
    """The solver configuration :func:`solve_game` runs.

    The soft game is feasible by construction, so its solves run without the infeasibility test (its iterates can
    show large multipliers on the way to a solution).
    """
    return dataclasses.replace(solver or SolverConfig(), infeasible_multiplier=math.inf) if soft else solver


def prepare(
    key: tuple[int, int, int, bool],
    solver: SolverConfig | None = None,
    *,
    second_order: bool = True,
    fewer_slots: bool = True,
) -> None:
    """Build (and compile, or load from the disk cache) what :func:`solve_game` uses for structure ``key``.

    Everything is otherwise built on first use (a solver takes about a second to build, more to compile), which a
    real-time loop should not pay for in a step; the caches are per process.

    Args:
        key: ``(N, K, n_p, soft)`` of :func:`build_game`.
        solver: The ``solver`` argument the solves will get.
        second_order: Also build the second-order check and the solver of its :data:`CURVATURE_RETRY`.
        fewer_slots: Also build the structures with ``0..K−1`` slots, which the obstacle screening of
            :func:`solve_game` solves on.
    """
    effective = _effective(solver, key[3])
    for slots in range(key[1] + 1) if fewer_slots else (key[1],):
        sub = (key[0], slots, key[2], key[3])
        game_solver(sub, effective)
        cold_pivots(sub, effective)
        if second_order:
            game_solver(sub, dataclasses.replace(effective or SolverConfig(), **CURVATURE_RETRY))  # type: ignore[arg-type]
            prepare_second_order(sub)


def _warm_start(warm_start: Any, structure: GameStructure) -> np.ndarray | None:
    if warm_start is None:
        return None
    if isinstance(warm_start, GameSolution):
        if warm_start.structure.key[:3] == structure.key[:3]:  # hard ↔ soft: embed (zero or dropped slack)
            return structure.embed(warm_start.z, warm_start.structure)
        if warm_start.structure.key != structure.key:
            raise ValueError(
                f"warm_start must come from the same structure (N, K, n_p, soft)={structure.key}, "
                f"got {warm_start.structure.key}"
            )
        return warm_start.z
    return finite_array("warm_start", np.asarray(warm_start, dtype=float).reshape(-1), (structure.n,))


def solve_game(
    x0: Any,
    targets: Any,
    obstacles: Any,
    alpha: float,
    beta: float | None = None,
    *,
    config: TaskConfig | None = None,
    horizon: int = 10,
    segment_samples: int = 10,
    warm_start: Any = None,
    max_obstacles: int | None = None,
    weights: tuple[Any, Any] | None = None,
    solver: SolverConfig | None = None,
    obstacle_slack: ObstacleSlack | None = None,
    time_limit: float | None = None,
    second_order: bool | None = None,
    pivots: Any = None,
    screen_obstacles: bool = True,
    interior_first: bool = False,
    **overrides: Any,
) -> GameSolution:
    """Solve the non-normalized GNE of the payload game from a measured state.

    The structure ``(horizon, max_obstacles, segment_samples)`` and its solver are built once and cached;
    everything else is a runtime parameter. See :meth:`GameStructure.parameters` for the physical arguments
    (units, ranges) and the module docstring for the maths.

    Args:
        x0: ``(2, 4)`` states, rows human, robot; ``px, py, vx, vy`` [m, m/s].
        targets: ``(2, 2)`` target positions [m].
        obstacles: ``(M, 3)`` discs ``cx, cy, r`` [m]; ``M`` may be 0.
        alpha: Band responsibility weight of the human in (0, 1).
        beta: Obstacle weight in (0, 1); ``None`` means α.
        config: The task: dt, d, ε, the speed and acceleration limits, λ_a and λ_s (``None``:
            :class:`TaskConfig()`).
        horizon: ``N ≥ 1``.
        segment_samples: ``n_p ≥ 1``.
        warm_start: A previous :class:`GameSolution` of the same structure, or a ``z`` (e.g.
            :meth:`GameSolution.shifted`); ``None`` uses :meth:`GameStructure.initial_guess`.
        max_obstacles: Obstacle slots ``K ≥ M`` of the solution's layout (pad so that solutions of varying obstacle
            counts share one layout and warm-start each other); ``None`` means ``M``. With ``screen_obstacles`` the
            solve itself runs on the game of the obstacles within reach.
        weights: Optional per-shared-row weights ``(w_1, w_2)`` overriding α, β.
        solver: Solver configuration (``None``: the defaults of :class:`experts.mcp.SolverConfig`). With the
            defaults a hard game whose constraints admit no point near the start stops early with status
            ``INFEASIBLE`` (``SolverConfig.infeasible_multiplier``).
        obstacle_slack: Solve the soft game with these slack weights (:mod:`experts.game.slack`); ``None``
            solves the paper's hard game. The soft game is feasible by construction, so its solves run without
            the infeasibility test (its iterates can show large multipliers on the way to a solution). A
            converged soft solution without slack whose :attr:`GameSolution.penalty_ratio` reaches
            ``obstacle_slack.warn_ratio`` raises a ``RuntimeWarning`` (the penalty is close to losing exactness).
        time_limit: Wall-time budget of the call [s] (``None``: none), counted from its start: building the
            parameter vector, the warm start's layout and the screening spend it too. Past it the solve stops
            with status ``TIME_LIMIT`` (:meth:`experts.mcp.MCPSolver.solve`).
        second_order: The second-order safeguard: check that a converged solution is a local equilibrium
            (:attr:`GameSolution.local_equilibrium`) and, if it is a saddle of a player's problem, solve again
            with :data:`CURVATURE_RETRY` and keep the retry if it is a local equilibrium. ``None`` (default)
            checks cold starts only (``warm_start=None``; no warm closed-loop solve has failed the check, and it
            costs about 0.45 ms, a warm solve); ``True`` checks every solve, ``False`` none.
        pivots: The :attr:`GameSolution.pivots` of the previous step (with its shifted solution as
            ``warm_start``): the first Newton system reuses its pivot order, which saves about a factorisation
            per solve. An input of the solve like the warm start; ``None`` factorises afresh.
        screen_obstacles: Solve the game without the obstacles (and padded slots) that no plan of the horizon
            can reach (:mod:`experts.game.screening`), which has the same solutions, and return its solution in
            the ``max_obstacles`` layout with zero multipliers for them. ``False`` solves every slot.
        interior_first: Start with the interior point instead of the solver's semismooth lead
            (:meth:`experts.mcp.MCPSolver.solve`), e.g. for a stale warm start under a time limit.
        **overrides: Single values overriding ``config`` (``dt``, ``payload_length``, ``band_tolerance``,
            ``lambda_a``, ``lambda_s``, ``v_max``, ``a_max``; see :meth:`GameStructure.parameters`).

    Returns:
        The solution; check ``converged`` (a failed solve returns its last iterate, it does not raise).

    Raises:
        ValueError: an argument with a wrong shape, a non-finite value or out of its range (the message names
            the argument and the allowed range).
    """
    called = time.perf_counter()
    obs = obstacle_array(obstacles, 64 if max_obstacles is None else check_count("max_obstacles", max_obstacles, 0))
    slots = len(obs) if max_obstacles is None else int(max_obstacles)
    if obstacle_slack is not None and not isinstance(obstacle_slack, ObstacleSlack):
        raise TypeError(f"obstacle_slack must be an ObstacleSlack, got {type(obstacle_slack).__name__}")
    structure = build_game(horizon, slots, segment_samples, obstacle_slack is not None)
    unknown = set(overrides) - set(OVERRIDES)
    if unknown:
        raise TypeError(f"solve_game() got unexpected keyword arguments {sorted(unknown)}; overrides: {OVERRIDES}")
    p = structure.parameters(
        x0, targets, obs, alpha, beta, config=config, weights=weights, obstacle_slack=obstacle_slack, **overrides
    )
    z0 = _warm_start(warm_start, structure)
    solver = _effective(solver, obstacle_slack is not None)
    check = (z0 is None) if second_order is None else bool(second_order)
    if time_limit is not None:
        if isinstance(time_limit, bool) or not isinstance(time_limit, float | int) or not 0 < time_limit < math.inf:
            raise ValueError(f"time_limit must be in (0, inf) seconds or None, got {time_limit!r}")
        time_limit = max(time_limit - (time.perf_counter() - called), 1e-9)  # what the setup took is spent
    solution, spent = None, 0.0
    if screen_obstacles:
        solution, spent = _screened(structure, p, len(obs), z0, solver, time_limit, check, pivots, interior_first)
    if solution is None:
        remaining = None if time_limit is None else max(time_limit - spent, 1e-9)
        solution = _solve_on(structure, p, z0, solver, remaining, check, pivots, spent, interior_first)
    _warn_near_bound(solution, obstacle_slack)
    return solution


def _solve_on(
    structure: GameStructure,
    p: np.ndarray,
    z0: np.ndarray | None,
    solver: SolverConfig | None,
    time_limit: float | None,
    check: bool,
    pivots: Any,
    spent: float = 0.0,
    interior_first: bool = False,
) -> GameSolution:
    """One solve of ``structure`` at ``p`` (from ``z0`` or the initial guess), with the second-order safeguard.

    ``spent`` [s] is added to the solution's ``solve_time`` (the screening before it).
    """
    start = structure.initial_guess(p) if z0 is None else z0
    if z0 is None and pivots is None:
        pivots = cold_pivots(structure.key, solver)
    result = game_solver(structure.key, solver).solve(
        p, start, warm=z0 is not None, time_limit=time_limit, pivots=pivots, interior_first=interior_first
    )
    solution = _solution(structure, p, result, spent)
    if solution.converged and check:
        solution = _safeguard(solution, start, solver, time_limit)
    return solution


def _screened(
    structure: GameStructure,
    p: np.ndarray,
    present: int,
    z0: np.ndarray | None,
    solver: SolverConfig | None,
    time_limit: float | None,
    check: bool,
    pivots: Any,
    interior_first: bool = False,
) -> tuple[GameSolution | None, float]:
    """The solve of the game without the obstacles no plan can reach (:mod:`experts.game.screening`).

    Returns:
        The solution embedded in ``structure``'s layout (its ``solve_time`` includes the screening), or
        ``None`` when every slot is kept or the dropped rows do not hold at the smaller game's plan; then
        ``structure`` itself is to be solved, and the second element is the time spent here [s].
    """
    if structure.n_obstacles == 0:
        return None, 0.0
    begin = time.perf_counter()
    layout, N, n_p = structure.p_layout, structure.horizon, structure.segment_samples
    x0, obstacles = layout.get(p, "x0"), layout.get(p, "obstacles")[:present]
    dt, v_max = float(p[layout.slice("dt")][0]), layout.get(p, "v_max")
    relevant = screening.relevant_obstacles(x0, obstacles, dt, v_max, N, n_p)
    keep = np.flatnonzero(relevant)
    if len(keep) == structure.n_obstacles:
        return None, time.perf_counter() - begin
    spent = time.perf_counter() - begin
    small = build_game(N, len(keep), n_p, structure.soft_obstacles)
    game_solver(small.key, solver)  # built (or loaded) outside the clock, as for the caller's structure
    if z0 is None and pivots is None:
        cold_pivots(small.key, solver)
    if check:
        prepare_second_order(small.key)
        game_solver(small.key, dataclasses.replace(solver or SolverConfig(), **CURVATURE_RETRY))  # type: ignore[arg-type]
    # the clock counts what the screening adds, like the solve's own solve_time (not the unpacking of either)
    begin = time.perf_counter()
    p_small = screening.restrict_parameters(p, structure, small, keep)
    z_small = None if z0 is None else screening.restrict(z0, structure, small, keep)
    spent += time.perf_counter() - begin
    limit = None if time_limit is None else max(time_limit - spent, 1e-9)
    reduced = _solve_on(small, p_small, z_small, solver, limit, check, pivots, interior_first=interior_first)
    begin = time.perf_counter()
    if not screening.certified(reduced.positions, obstacles[~relevant], n_p):
        return None, spent + reduced.solve_time + time.perf_counter() - begin
    z = screening.embed(reduced.z, small, structure, keep)
    z.setflags(write=False)
    # the plan is the smaller game's; only the obstacle blocks gain the dropped slots (zeros)
    obstacle = np.zeros((structure.n_obstacles, N, n_p + 1))
    obstacle[keep] = reduced.multipliers["obstacle"]
    slack = np.zeros((structure.n_obstacles, N))
    slack[keep] = reduced.obstacle_slack
    spent += time.perf_counter() - begin
    embedded = dataclasses.replace(
        reduced, z=z, multipliers={**reduced.multipliers, "obstacle": obstacle}, obstacle_slack=slack,
        parameters=p, structure=structure, solve_time=reduced.solve_time + spent,
    )  # fmt: skip
    return embedded, 0.0


def _solution(structure: GameStructure, p: np.ndarray, result: Any, spent: float = 0.0) -> GameSolution:
    """The :class:`GameSolution` of an :class:`~experts.mcp.MCPResult` (``spent`` [s] added to its time)."""
    z = result.z
    return GameSolution(
        **structure.trajectories(z, p),  # type: ignore[arg-type]  # the four array fields
        converged=result.converged,
        residual=result.residual,
        iterations=result.iterations,
        solve_time=result.solve_time + spent,
        status=result.status,
        z=z,
        multipliers=structure.multipliers(z),
        stationarity=result.stationarity,
        feasibility=result.feasibility,
        complementarity=result.complementarity,
        parameters=p,
        structure=structure,
        pivots=result.pivots,
    )


def _safeguard(
    solution: GameSolution, start: np.ndarray, solver: SolverConfig | None, time_limit: float | None
) -> GameSolution:
    """The second-order check of a converged solution and the :data:`CURVATURE_RETRY` of a saddle.

    The returned solution's ``solve_time`` and ``iterations`` include the check and the retry.
    """
    begin = time.perf_counter()
    if second_order_check(solution).local_equilibrium:
        return dataclasses.replace(solution, local_equilibrium=True, solve_time=solution.solve_time
                                   + time.perf_counter() - begin)  # fmt: skip
    retry_solver = dataclasses.replace(solver or SolverConfig(), **CURVATURE_RETRY)  # type: ignore[arg-type]
    remaining = None if time_limit is None else time_limit - solution.solve_time - (time.perf_counter() - begin)
    best, extra = solution, 0
    if remaining is None or remaining > 0:
        p = solution.parameters
        result = game_solver(solution.structure.key, retry_solver).solve(p, start, warm=False, time_limit=remaining)
        retry, extra = _solution(solution.structure, p, result), result.iterations
        if retry.converged and second_order_check(retry).local_equilibrium:
            best = dataclasses.replace(retry, local_equilibrium=True)
    if best is solution:
        best = dataclasses.replace(solution, local_equilibrium=False)
    return dataclasses.replace(best, iterations=solution.iterations + extra,
                               solve_time=solution.solve_time + time.perf_counter() - begin)  # fmt: skip


def _warn_near_bound(solution: GameSolution, obstacle_slack: ObstacleSlack | None) -> None:
    # With a positive slack the ratio is ≥ 1 by complementarity (the least-violation plan of an infeasible hard
    # game); the warning is for slack-free solutions whose multipliers come close to the slope.
    slack_free = not np.any(solution.obstacle_slack > 0.0)
    if (
        obstacle_slack is not None
        and slack_free
        and solution.converged
        and (solution.penalty_ratio >= obstacle_slack.warn_ratio)
    ):
        warnings.warn(
            f"soft obstacle penalty near its exactness bound: multiplier sum {solution.multiplier_bound:.3g} is "
            f"{solution.penalty_ratio:.0%} of the slope weight={obstacle_slack.weight:.3g}; raise ObstacleSlack.weight",
            RuntimeWarning,
            stacklevel=3,
        )
