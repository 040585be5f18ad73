"""The receding-horizon GNE expert (``docs/formulation.md`` §3): solve from the measured state, apply the first input.

Every step the expert rebuilds the physical situation from an observation (or the env state), with its obstacles
in one fixed order (:func:`canonical`; each agent's observation lists them nearest first), solves the
non-normalized GNE (:func:`experts.game.solve.solve_game`) warm-started from the previous solution shifted by one
step (primal and dual), and returns the first acceleration of the players it controls, normalized by
``a_max``. A failed solve is never a crash: the expert retries (from a re-initialised guess, or with the soft
obstacle game of :mod:`experts.game.slack`), and counts all of it in :class:`ExpertStats`. A step whose solves all
fail replays the previous plan's next input; in the soft game it first runs a continuation in the penalty
(:data:`CONTINUATION`) and, if that fails too, applies the plan of its best iterate, the least-violation plan from
the measured state (unless replaying would keep clearer of the obstacles, as on a late step below).

**Obstacle formulations** (``obstacles=``): ``"hard"`` is the paper's sampled constraint; ``"soft"`` always plays
the soft game (the robot may pay for penetration, so an infeasible instance still gets the least-violation plan);
``"fallback"`` plays the hard game and switches to the soft one only for a step whose hard solves fail, staying
soft while its plans need slack (the hard game is then most likely still infeasible). It is also the formulation
with both safeguards: its hard solves stop at the solver's infeasibility test (status ``INFEASIBLE``), so such a
step reaches the soft game quickly, and its cold solves pass :func:`~experts.game.solve.solve_game`'s
second-order check (a saddle of a player's problem is solved again). ``"hard"`` and ``"soft"`` run without them,
as measured in the reproduction.

**Deadline** (``deadline=``): every step returns within the wall-time budget (the solver stops before any stretch
of work that would overrun, the budget of a solve counts its setup, the work after the last solve is kept in
hand as measured on this machine with room for a stall of the process, :data:`LATE_RESERVE` and
:data:`TAIL_DECAY`, no attempt starts once less than :data:`MIN_ATTEMPT` is left beyond that reserve, and Python's
garbage collector waits until the step has returned). Its solves run within it; a
solve that runs out of time ends the step's attempts and counts a deadline hit. The step is then answered, in this
order of preference, by:

1. the plan of the solve's best iterate, if it has one (``anytime=True``, the default): its accelerations, clipped
   to the limits, rolled out from the measured state, with the least band (and soft obstacle) slack
   (:func:`experts.game.rollout.consistent_plans`, with the previous plan's remainder in the same pass), if that
   keeps both players within their speed limits and, in the hard game, the payload clear of the obstacles (every
   row within :data:`ANYTIME_FEASIBILITY`; ``"fallback"`` reads a hard iterate through an obstacle as the soft
   game's, whose plan pays for it), and, if it pays for a penetration, if replaying the previous plan from the
   same state would penetrate at least as deep. It becomes
   the step's plan and warm start, and :attr:`ExpertStats.late_iterates` counts it. Its multipliers and
   stationarity are not asked for: only the plan is applied, and every finite iterate of the soft game has one;
2. the previous plan's next input (only the warm solves run when there is a plan to fall back on: cold restarts
   are left to the steps without one);
3. braking, without a plan (an episode's first step, one after an unrecovered or braking step, or once the plan
   is used up): both players get the input that stops them fastest within their acceleration limits, and the
   next step solves again.

Every late soft-game step has such a plan, one from the current state rather than from a step before; on the
held-out episodes it leaves fewer steps unanswered than replaying the plan, with no more drops
(``results/bench_realtime.md`` compares both). The step after one that ran out of time starts its warm solves with
the interior point (``solve_game(interior_first=True)``): from a warm start at least a step staler, the semismooth
lead tends to creep, and its iterations would leave the interior point too little of the budget; on a slow CPU that
cascade of replayed plans ended in drops (``results/bench_realtime.md``). Solvers are built on first use (an
obstacle count's first step builds them before its clock starts); :meth:`GNEExpert.build` builds them all
beforehand.

**Defaults.** ``GNEExpert()`` plays ``obstacles="fallback"`` without a deadline: in closed-loop scenario 3 (200
runs per α) and on 600 held-out episodes it dropped no payload where the hard game dropped 165, left 0.00 % of the
steps unanswered, and its results depend only on the seeds (``results/bench_realtime_default.md``).
:meth:`GNEExpert.realtime` adds ``deadline=REALTIME_DEADLINE`` (20 ms), which bounds each step's wall time, but how
well the expert then plays depends on the machine: on a fast one it changed nothing (``results/bench_realtime.md``);
on one whose steps took 2.1–2.8 times as long its late answers dropped the payload a few times, and its slowest
steps passed the budget by up to a millisecond (``results/bench_realtime_default.md``).
:meth:`GNEExpert.paper` is the paper's expert, the hard game: the reproduction, the datasets, the evaluations and
the env's game human use it (or their configured formulation).

**Adaptive responsibility** (``adapt=True``, robot only): the expert estimates the human's weights from its
observed accelerations (:mod:`experts.responsibility`) and plays the game with them instead of the nominal α, β
of the observation (``docs/adaptive.md``).

It follows the project's ``act(obs)`` protocol and plugs in everywhere:

* ``GNEExpert(players="robot")`` drives the robot of the Gymnasium env (``act(robot_obs)``);
* ``GNEExpert(players="human")`` is the game's human side (``act(human_obs)``), e.g. inside
  :class:`hrc_env.humans.PolicyHuman`;
* ``GNEExpert(players="both").policies()`` drives both agents of the PettingZoo env with one solve per step;
* :meth:`GNEExpert.label` labels any env state (``state()`` or ``situation()``) for DAgger.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import math
import time
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np

from experts.expert_stats import ExpertStats
from experts.game import GameSolution, ObstacleSlack, build_game, solve_game
from experts.game.model import check_count
from experts.game.rollout import consistent_plans
from experts.game.solve import prepare
from experts.mcp import MCPStatus, SolverConfig
from experts.responsibility import EstimatorConfig, ResponsibilityEstimator
from hrc_env.config import TaskConfig, check_range
from hrc_env.observation import Situation, decode_observation, decode_state

PLAYERS = {"human": (0,), "robot": (1,), "both": (0, 1)}
OBSTACLE_FORMULATIONS = ("hard", "soft", "fallback")
"""Values of ``GNEExpert(obstacles=...)`` (see the module docstring)."""
REALTIME_DEADLINE = 0.02
"""A real-time per-step budget [s], a fifth of the control period ``dt = 0.1`` (:meth:`GNEExpert.realtime`).

It is not the default (see the module docstring). ``results/bench_realtime.md`` measures each obstacle formulation
with and without it on scenario 3 and on held-out episodes: there every ``act()`` ended within the budget (the
solver stops before a stretch of work that would overrun its share, and the reserve covers what follows). On a
machine whose steps took two to three times as long (``results/bench_realtime_default.md``) the slowest steps
passed it by up to a millisecond. The budget must fit the machine: ``python scripts/bench_realtime.py`` measures a
machine's tail."""

ANYTIME_FEASIBILITY = 1e-4
"""The largest violation [m] of a scaled speed or hard obstacle row by the consistent plan of a late iterate that
still answers its step (``GNEExpert(anytime=True)``, :func:`experts.game.rollout.consistent_plan`): an obstacle
row ``(‖q − c‖² − r²)/(2r)`` of −1e-4 m is a penetration of about 0.1 mm."""

LATE_RESERVE = 0.3
"""The least share of ``GNEExpert(deadline=...)`` that a step's solves leave for the work after them: the packing
of the last result and, on a late step, the iterate's consistent plan (the *tail*), and a stall of the process on
top. The reserve is the larger of it and the longest tail of the late steps so far (:data:`TAIL_DECAY`). Both parts
are measured: on the machine of ``results/bench_realtime_default.md`` the tails of late steps took up to about 2 ms
and the scheduler took the CPU away for up to 4 ms at a time, a few times a minute (the page's stall probe,
:func:`experts.experiment.stalls.probe_stalls`); a share of 15 % covered the tail but not a stall in it."""

MIN_ATTEMPT = 0.05
"""The least share of the budget that a further attempt of a step (after its first solve) needs to start: below
it, its setup and packing alone take as long as what is left, and its result is its warm start (no iteration)."""

TAIL_DECAY = 0.9
"""Per late step, the factor on the remembered longest tail: the wall time from the point where the step's last
solve was to stop (its time limit, or its end if it stopped sooner) to the step's return. A late step's solve
then stops that much earlier. The tail is measured on this machine, as the solver measures its own stretches
(:data:`experts.mcp.solver.FIRST_STRETCH_DECAY`): the same work takes 2–3 times as long on a slow CPU as on a
fast one, so no fixed share fits both; it also grows with the obstacle count (the plan's clearance rows). It is
remembered per process, formulation and obstacle count, shared by every expert (a new episode's expert starts
with what the last one measured); the decay lets one preempted step go."""

_TAILS: dict[tuple[str, int], float] = {}
"""The longest tail [s] per obstacle formulation and obstacle count (see :data:`TAIL_DECAY`)."""

CONTINUATION = (1e-2, 1e-3)
"""The factors on the soft game's penalty slope ``λ_o`` of its last resort, a continuation in the penalty: a cold
solve with the milder slope ``factor·λ_o`` (a flatter merit, whose iterates may cut through an obstacle on the
way), then a solve with ``λ_o`` from its solution (Nocedal & Wright, *Numerical Optimization*, §17.2, the
penalty's update); the next factor if that fails. Both run with :data:`CONTINUATION_BUDGET`. On the closed-loop
steps where the warm and cold soft solves ran out of iterations, most such pairs converge: the milder game is
solved where the full one creeps."""

CONTINUATION_BUDGET = 3
"""The continuation's solves (:data:`CONTINUATION`) run with this many times the solver's iteration budget (900
for :data:`EXPERT_SOLVER`'s): they run only on a step whose other solves all failed, where the expert would
otherwise have no converged answer, and some of them converge only after 300–1000 iterations."""

MAX_HORIZON, MAX_SEGMENT_SAMPLES = 100, 100
"""Bounds of ``horizon`` and ``segment_samples``: the game's size grows with both (``N·(n_p + 1)`` rows per
obstacle), and beyond them one solve takes seconds, far more than a control period."""

EXPERT_SOLVER = SolverConfig(max_iter=300, infeasible_multiplier=math.inf)
"""The expert's solver configuration: the defaults with a closed-loop budget, as the paper's expert.

``max_iter=300`` (instead of 1000): converged closed-loop solves need at most a few hundred Newton iterations,
while a failing one (an infeasible game) would run the whole budget; the smaller one reaches the cold retry
and the previous-plan fallback sooner. ``warm_semismooth_iter=30``: a warm semismooth run that has not
converged in 30 iterations rarely does soon after, so it hands over to the interior point. The measurements
behind both are in ``docs/solver.md``. The solver's infeasibility test is off: the hard formulation is the
paper's expert and runs every solve to the end of its budget (about 1 solve in 1000 that the test stops would
have converged). ``obstacles="fallback"`` switches it on for its hard solves (:data:`INFEASIBILITY_TEST`).
"""

INFEASIBILITY_TEST = SolverConfig().infeasible_multiplier
"""The infeasibility threshold (``SolverConfig.infeasible_multiplier``) of the ``"fallback"`` formulation's hard
solves, where it is on unless the expert's solver sets a lower one: a hard solve that the test stops hands the
step to the soft game after a few dozen iterations instead of the whole budget (``docs/solver.md``)."""


class GNEExpert:
    """Receding-horizon non-normalized GNE controller.

    Args:
        players: ``"robot"``, ``"human"`` or ``"both"``: whose actions :meth:`act` returns and whose
            observation it reads (``"both"`` reads the robot's and returns a ``(2, 2)`` array).
        config: The task configuration (limits, dt, d, ε, cost weights, obstacle slots K).
        horizon: Prediction horizon N.
        segment_samples: ``n_p`` of the sampled obstacle constraints.
        alpha: Override of the band weight; ``None`` uses the α in the observation.
        beta: Override of the obstacle weight; ``None`` uses the β in the observation.
        solver: MCP solver configuration; ``None`` is :data:`EXPERT_SOLVER` (the solver defaults with a closed-loop
            iteration budget).
        inflate: Inflate each obstacle radius to ``√(r² + (h/2)²)`` with ``h = (d + ε)/n_p`` the spacing of the
            sampled payload points. If every sample clears the inflated disc, the whole segment clears the
            true one (the chord between two samples dips at most ``h/2``-sagitta), which is what the
            environment checks exactly. ``False`` solves the paper's sampled constraint as is.
        margin: Safety margin δ ≥ 0 [m] added to every obstacle radius the game sees (after the inflation).
            ``0`` is the paper's expert. A teacher with a margin leaves room for an imitator's errors: the
            plain expert's plans ride the obstacle boundary (the constraint is active), so any error of a
            learned copy penetrates it about half the time.
        obstacles: ``"hard"`` (the paper), ``"soft"`` or ``"fallback"`` (the default; see the module docstring).
        obstacle_slack: Weights of the soft game (``None``: :class:`~experts.game.slack.ObstacleSlack()`).
        deadline: Wall-time budget of a control step [s], in ``(0, dt]`` (e.g. :data:`REALTIME_DEADLINE`);
            ``None`` (the default): no deadline, and the results depend only on the seeds, not on the machine.
        anytime: Past the deadline, answer with the consistent plan of the solve's best iterate when it has one
            (:data:`ANYTIME_FEASIBILITY`) before falling back on the previous plan; ``False`` always falls back.
            So is a step of the soft game (``"soft"``, ``"fallback"``) whose solves all failed answered; for the
            hard game without a deadline it changes nothing.
        adapt: Estimate the human's responsibility (α, β) online from its observed accelerations
            (:mod:`experts.responsibility`) and play the game with the estimate, starting from the nominal
            weights of the observation; only for ``players="robot"``.
        estimator: Settings of that estimator (``None``: :class:`~experts.responsibility.EstimatorConfig()`).
    """

    def __init__(
        self,
        players: str = "both",
        config: TaskConfig | None = None,
        *,
        horizon: int = 10,
        segment_samples: int = 10,
        alpha: float | None = None,
        beta: float | None = None,
        solver: SolverConfig | None = None,
        inflate: bool = True,
        margin: float = 0.0,
        obstacles: str = "fallback",
        obstacle_slack: ObstacleSlack | None = None,
        deadline: float | None = None,
        anytime: bool = True,
        adapt: bool = False,
        estimator: EstimatorConfig | None = None,
    ) -> None:
        if players not in PLAYERS:
            raise ValueError(f"players must be one of {sorted(PLAYERS)}, got {players!r}")
        for name, value in (("alpha", alpha), ("beta", beta)):
            if value is not None:
                check_range(name, value, 0.0, 1.0)
        self.players = players
        self.config = config if config is not None else TaskConfig()
        if not isinstance(self.config, TaskConfig):
            raise TypeError(f"config must be a TaskConfig, got {type(config).__name__}")
        check_range("margin", margin, 0.0, self.config.workspace_bound, closed=True)
        self.margin = float(margin)
        self.horizon = check_count("horizon", horizon, 1, MAX_HORIZON)
        self.segment_samples = check_count("segment_samples", segment_samples, 1, MAX_SEGMENT_SAMPLES)
        self.alpha, self.beta = alpha, beta
        if solver is not None and not isinstance(solver, SolverConfig):
            raise TypeError(f"solver must be a SolverConfig, got {type(solver).__name__}")
        self.solver = solver if solver is not None else EXPERT_SOLVER
        self._hard_solver = self.solver
        self._continuation_solver = dataclasses.replace(
            self.solver, max_iter=CONTINUATION_BUDGET * self.solver.max_iter
        )
        if obstacles == "fallback":
            threshold = min(self.solver.infeasible_multiplier, INFEASIBILITY_TEST)
            self._hard_solver = dataclasses.replace(self.solver, infeasible_multiplier=threshold)
        self._options(obstacles, obstacle_slack, deadline, adapt, estimator)
        if not isinstance(anytime, bool):
            raise ValueError(f"anytime must be a bool (True or False), got {anytime!r}")
        self.anytime = anytime
        spacing = (self.config.payload_length + self.config.band_tolerance) / segment_samples
        self._half_spacing2 = (0.5 * spacing) ** 2 if inflate else 0.0
        # One structure per present-obstacle count M ≤ K: absent slots would only add dead rows to every Newton
        # system (scenario 2: n = 380 instead of 600, 2.5× faster warm solves). Each is built and compiled once
        # (cached in memory and, for the compiled kernels, on disk); an episode keeps its M, so its warm start
        # always matches.
        for count in range(self.config.max_obstacles + 1):
            for soft in self._formulations:
                build_game(horizon, count, segment_samples, soft)
        self.stats = ExpertStats()
        self._built: set[int] = set()  # the obstacle counts whose solvers this expert has built or fetched
        self._a_max = self.config.a_max_array[:, None]
        self.reset()

    def _options(
        self, obstacles: str, obstacle_slack: ObstacleSlack | None, deadline: float | None, adapt: bool,
        estimator: EstimatorConfig | None,
    ) -> None:  # fmt: skip
        """Validate and store the formulation, deadline and adaptation options of :meth:`__init__`."""
        players = self.players
        if obstacles not in OBSTACLE_FORMULATIONS:
            raise ValueError(f"obstacles must be one of {OBSTACLE_FORMULATIONS}, got {obstacles!r}")
        if obstacle_slack is not None and not isinstance(obstacle_slack, ObstacleSlack):
            raise TypeError(f"obstacle_slack must be an ObstacleSlack, got {type(obstacle_slack).__name__}")
        self.obstacles = obstacles
        self.obstacle_slack = obstacle_slack if obstacle_slack is not None else ObstacleSlack()
        if deadline is not None:
            check_range("deadline", deadline, 0.0, self.config.dt, closed=True)
            if deadline == 0:
                raise ValueError(f"deadline must be in (0, {self.config.dt}] seconds or None, got {deadline!r}")
        self.deadline = None if deadline is None else float(deadline)
        if not isinstance(adapt, bool):
            raise ValueError(f"adapt must be a bool (True or False), got {adapt!r}")
        if adapt and players != "robot":
            raise ValueError(f"adapt=True needs players='robot' (the human is the one estimated), got {players!r}")
        if estimator is not None and not isinstance(estimator, EstimatorConfig):
            raise TypeError(f"estimator must be an EstimatorConfig, got {type(estimator).__name__}")
        self.adapt = adapt
        self.estimator = ResponsibilityEstimator(estimator if estimator is not None else EstimatorConfig())

    @property
    def _formulations(self) -> tuple[bool, ...]:
        """The games this expert solves: ``False`` the hard one, ``True`` the soft one."""
        return {"hard": (False,), "soft": (True,), "fallback": (False, True)}[self.obstacles]

    @classmethod
    def paper(cls, players: str = "both", config: TaskConfig | None = None, **options: Any) -> GNEExpert:
        """The paper's expert: the hard obstacle game, without a deadline.

        ``GNEExpert.paper(players, config, **options)`` is ``GNEExpert(players, config, obstacles="hard",
        **options)``; ``options`` are the other keyword arguments of :class:`GNEExpert`.
        """
        return cls(players, config, obstacles="hard", **options)

    @classmethod
    def realtime(cls, players: str = "both", config: TaskConfig | None = None, **options: Any) -> GNEExpert:
        """The real-time expert: the default ``"fallback"`` game with the :data:`REALTIME_DEADLINE` budget, built.

        ``GNEExpert.realtime(players, config, **options)`` is ``GNEExpert(players, config,
        deadline=REALTIME_DEADLINE, **options).build()``: every solver is built before the first step, so no step
        pays for it. Its results depend on the machine's speed and load, not only on the seeds (the module
        docstring); measure the machine first (``python scripts/bench_realtime.py``).
        """
        return cls(players, config, **{"deadline": REALTIME_DEADLINE, **options}).build()

    def build(self) -> GNEExpert:
        """Build (and compile, or load from the disk cache) every solver this expert can use; returns ``self``.

        They are otherwise built on first use, inside a step: call it before a real-time loop or a timing. The
        caches are per process, shared by every expert with the same options. The responsibility estimator's
        sensitivity kernels (``adapt=True``) are still built at its first update.
        """
        for count in range(self.config.max_obstacles + 1):
            for soft in self._formulations:
                self._prepare(count, soft)
            self._built.add(count)
        return self

    def _prepare(self, count: int, soft: bool) -> None:
        """Build (or fetch from the caches) the solver of one obstacle count and formulation."""
        key = build_game(self.horizon, count, self.segment_samples, soft).key
        solver = self.solver if soft else self._hard_solver
        prepare(key, solver, second_order=self.obstacles == "fallback", fewer_slots=False)
        if soft:  # the continuation's solver (the same kernels, its own budget)
            prepare(key, self._continuation_solver, second_order=self.obstacles == "fallback", fewer_slots=False)

    # ------------------------------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Start a new episode: forget the warm start and the previous plan (statistics are kept)."""
        self.solution: GameSolution | None = None
        self._plan_offset = 0
        self._last: tuple[Situation, np.ndarray] | None = None
        self._played: GameSolution | None = None  # the converged solve of the previous step (for the estimator)
        self._late = False  # whether the previous step ran out of its deadline (its successor starts interior-first)
        self._stop = 0.0  # the perf_counter() at which the step's last solve was to stop (the tail's start)
        self._weights: tuple[float, float] | None = None  # the (α, β) the game is played with when adapting

    @property
    def responsibility_estimate(self) -> tuple[float, float] | None:
        """The ``(α̂, β̂)`` of the adaptive expert (``None`` before its first step or without ``adapt``).

        It plays the game with :attr:`~experts.responsibility.ResponsibilityEstimator.played`, which is this
        estimate unless ``EstimatorConfig.caution`` is positive.
        """
        return None if self._weights is None else self.estimator.estimate

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Normalized action(s) for an observation of the controlled player (the robot's for ``"both"``)."""
        agent = 0 if self.players == "human" else 1
        actions = self.act_situation(decode_observation(obs, agent, self.config.max_obstacles))
        return actions if self.players == "both" else actions[PLAYERS[self.players][0]]

    def label(self, state: np.ndarray | Situation) -> np.ndarray:
        """Both players' normalized actions ``(2, 2)`` for an env ``state()`` vector or a ``situation()``.

        For DAgger: the label comes from the true state, not from a policy's observation. It does not touch
        the warm start of the closed loop.
        """
        situation = state if isinstance(state, Situation) else decode_state(state, self.config.max_obstacles)
        solution = self._solve(situation, warm_start=None, soft=self.obstacles == "soft")
        return self._normalize(solution.accelerations[:, 0])

    def plan(self) -> np.ndarray:
        """The plan behind the last action: both players' normalized inputs ``(2, horizon, 2)`` from now on.

        Row ``[:, 0]`` is what :meth:`act_situation` just returned (after a fallback: the previous plan's next
        input, so the plan is that solution's remainder); the rows past the plan's end (after fallbacks) and the
        whole plan after an unrecovered step are NaN. For supervising a policy with the expert's intent beyond
        its first action (action chunking).
        """
        out = np.full((2, self.horizon, 2), np.nan)
        if self.solution is not None:
            rest = self.solution.accelerations[:, self._plan_offset :] / self._a_max[:, :, None]
            # the same projection onto the unit disc as the actions (_normalize), step by step
            out[:, : rest.shape[1]] = rest / np.maximum(np.sqrt((rest * rest).sum(axis=-1, keepdims=True)), 1.0)
        return out

    def policies(self) -> dict[str, Any]:
        """One ``act(obs)`` view per PettingZoo agent, sharing this expert's solve of each step."""
        return {"human": _AgentView(self, 0), "robot": _AgentView(self, 1)}

    # ------------------------------------------------------------------------------------------ solving
    def act_situation(self, situation: Situation) -> np.ndarray:
        """Both players' normalized actions ``(2, 2)`` from the physical situation (with warm start)."""
        situation = canonical(situation)
        if self._last is not None and _same(self._last[0], situation):
            return self._last[1]
        if self.deadline is not None and len(situation.obstacles) not in self._built:
            # building is setup, not control: the step's budget starts once its solvers exist
            for soft in self._formulations:
                self._prepare(len(situation.obstacles), soft)
            self._built.add(len(situation.obstacles))
        with _collection_deferred(self.deadline is not None):
            return self._step(situation)

    def _step(self, situation: Situation) -> np.ndarray:
        """One control step of :meth:`act_situation`: its solves, its answer and its statistics."""
        start = time.perf_counter()
        self.stats.steps += 1
        if self.adapt:
            self._estimate(situation)
        solution, late = self._answer(situation, start)
        self._late = late
        self._played = solution if solution.converged else None
        if solution.converged:
            self.solution, self._plan_offset = solution, 0
            accelerations = solution.accelerations[:, 0]
            if solution.soft:
                self.stats.soft_steps += 1
                self.stats.soft_violations += bool(solution.obstacle_slack.max(initial=0.0) > self.solver.tol)
        elif (late or solution.soft) and self.anytime and (plan := self._late_plan(solution)) is not None:
            # a plan of this step's game, unconverged but feasible: fresher than the previous plan's remainder (the
            # soft game's, when all its solves failed, is its least-violation plan from this state)
            self.stats.late_iterates += late
            self.stats.failed_iterates += not late
            self.solution, self._plan_offset = plan, 0
            accelerations = plan.accelerations[:, 0]
        elif self.solution is not None and self._plan_offset + 1 < self.horizon:
            self.stats.fallbacks += 1
            self._plan_offset += 1
            accelerations = self.solution.accelerations[:, self._plan_offset]
        elif late:
            # out of time with no plan: an unconverged iterate is no plan either, so stop both players as fast as
            # the acceleration limits allow (the next step solves again, from scratch)
            self.stats.braked += 1
            self.solution, self._plan_offset = None, 0
            accelerations = -situation.x0[:, 2:] / self.config.dt
        else:
            self.stats.unrecovered += 1
            self.solution, self._plan_offset = None, 0
            accelerations = np.nan_to_num(solution.accelerations[:, 0])
        actions = self._normalize(accelerations)
        self._last = (situation, actions)
        end = time.perf_counter()
        if late:
            tail = end - self._stop
            key = (self.obstacles, len(situation.obstacles))
            _TAILS[key] = max(TAIL_DECAY * _TAILS.get(key, 0.0), tail)
        self.stats.step_times.append(end - start)
        return actions

    def _estimate(self, situation: Situation) -> None:
        """Update the responsibility estimate with the human's acceleration since the previous step."""
        nominal = (situation.alpha if self.alpha is None else self.alpha, situation.beta if self.beta is None else
                   self.beta)  # fmt: skip
        if self._weights is None:
            self.estimator.reset(*nominal)
        elif self._last is not None and self._played is not None:
            measured = (situation.x0[0, 2:] - self._last[0].x0[0, 2:]) / self.config.dt
            self.estimator.update(measured, self._played)
        self._weights = self.estimator.played
        self.stats.estimates.append(self.estimator.estimate)

    def _answer(self, situation: Situation, start: float) -> tuple[GameSolution, bool]:
        """The step's solves in order until one converges or the deadline passes.

        Hard (or soft) warm start, then: ``"fallback"`` the soft game from the same warm start (directly, while
        the last plan needed slack), then a cold start of the step's last formulation and, if that is the soft
        game, its continuation (:data:`CONTINUATION`).

        Returns:
            The last solve, and whether the step ran out of its deadline.
        """
        warm = None
        if self.solution is not None and self.solution.structure.n_obstacles == len(situation.obstacles):
            warm = self.solution
        soft = self.obstacles == "soft"
        attempts: list[tuple[bool, str]] = [(soft, "warm")] if warm is not None else []
        if self.obstacles == "fallback":
            # while the last plan needed slack the hard game is most likely still infeasible: go soft directly
            stuck = warm is not None and warm.soft and bool(np.any(warm.obstacle_slack > self.solver.tol))
            attempts = [(True, "warm")] if stuck else [*attempts, (True, "warm")] if warm is not None else [
                (False, "cold")]  # fmt: skip
            soft = True
        attempts.append((soft, "cold"))
        if soft:
            attempts.append((True, "continuation"))
        # Every attempt runs with the time left; one that runs out of time ends the step (a slow solve is no
        # reason to change formulation). With a plan to fall back on only the warm attempts run: the cold
        # restarts (about 5 ms each, far longer in the tail) are left to the steps without one (an episode's
        # first, one after an unrecovered or braking step, or once the plan is used up).
        budget = self.deadline
        if budget is not None and warm is not None and self._plan_offset + 1 < self.horizon:
            attempts = [attempt for attempt in attempts if attempt[1] == "warm"]
        best: GameSolution | None = None  # the soft game's failed solve with the least residual
        spent = False  # whether an attempt was left out because the budget had nothing left for it
        for index, (use_soft, kind) in enumerate(attempts):
            if index and budget is not None and self._limit(len(situation.obstacles), start) < MIN_ATTEMPT * budget:
                spent = True
                break
            if kind == "warm":
                shifted = self._shifted(warm, use_soft)  # type: ignore[arg-type]  # warm attempts need a warm start
                solution = self._timed(situation, start, shifted, soft=use_soft, pivots=warm.pivots)  # type: ignore[union-attr]
            elif kind == "cold":
                self.stats.cold_restarts += bool(index)
                solution = self._timed(situation, start, None, soft=use_soft)
            else:
                self.stats.continuations += 1
                solution = self._continuation(situation, start, best)
            if solution.converged or solution.status is MCPStatus.TIME_LIMIT:
                break
            if solution.soft and kind != "continuation" and (best is None or solution.residual < best.residual):
                best = solution
        if solution.converged:
            return solution, False
        timed_out = solution.status is MCPStatus.TIME_LIMIT or time.perf_counter() - start >= (budget or math.inf)
        late = budget is not None and (spent or timed_out)
        self.stats.deadline_hits += late
        return (solution if late or best is None else best), late

    def _continuation(self, situation: Situation, start: float, best: GameSolution | None) -> GameSolution:
        """The soft game's continuation in its penalty (:data:`CONTINUATION`).

        Returns:
            Its converged solve; else its solve that ran out of time; else the failed solve of the full game (the
            continuation's or ``best``) with the least residual.
        """
        for factor in CONTINUATION:
            milder = dataclasses.replace(self.obstacle_slack, weight=factor * self.obstacle_slack.weight)
            with warnings.catch_warnings():  # its exactness does not matter: only its solution is used, as a start
                warnings.filterwarnings("ignore", "soft obstacle penalty near its exactness bound", RuntimeWarning)
                solution = self._timed(situation, start, None, soft=True, slack=milder,
                                       config=self._continuation_solver)  # fmt: skip
            if solution.converged:
                solution = self._timed(situation, start, solution.z, soft=True, config=self._continuation_solver)
                if solution.converged:
                    return solution
                if best is None or solution.residual < best.residual:
                    best = solution
            late = self.deadline is not None and time.perf_counter() - start >= self.deadline
            if solution.status is MCPStatus.TIME_LIMIT or late:
                return solution
        return solution if best is None else best

    def _timed(self, situation: Situation, start: float, warm_start: Any, **options: Any) -> GameSolution:
        """One solve of the step that started at ``start``, within what its deadline leaves (``None``: none)."""
        limit = None if self.deadline is None else max(self._limit(len(situation.obstacles), start), 1e-6)
        called = time.perf_counter()
        solution = self._solve(situation, warm_start, time_limit=limit, **options)
        # where the solve was to stop (or did): what follows it is the step's tail
        self._stop = called + (solution.solve_time if limit is None else min(solution.solve_time, limit))
        return solution

    def _limit(self, count: int, start: float) -> float:
        """What the deadline leaves a solve of the step that started at ``start`` [s] (``inf``: no deadline).

        Below :data:`MIN_ATTEMPT` of the budget no further attempt starts (its setup and packing alone would take
        what is left). The solver stops before an iteration that would overrun; its result is then packed and a
        late step rebuilds the iterate's plan: the longest such tail measured so far (:data:`TAIL_DECAY`), and at
        least :data:`LATE_RESERVE` of the budget, is kept in hand.
        """
        if self.deadline is None:
            return math.inf
        reserve = max(LATE_RESERVE * self.deadline, _TAILS.get((self.obstacles, count), 0.0))
        return self.deadline - (time.perf_counter() - start) - reserve

    def _late_plan(self, solution: GameSolution) -> GameSolution | None:
        """The plan that answers a late step (``None``: none, the previous plan is replayed).

        ``"fallback"`` reads a hard iterate through an obstacle as the soft game's: the step would have switched
        to that game had it had the time. A plan that pays for a penetration answers only if replaying the previous
        plan from the same state would penetrate at least as deep over the steps it covers: an unconverged iterate
        is no reason to enter an obstacle that the last converged plan keeps clear of. Both plans are rolled out
        together (:func:`~experts.game.rollout.consistent_plans`): this is the work a late step does after its
        solve, inside its budget.
        """
        slack = self.obstacle_slack if self.obstacles == "fallback" else None
        remainder = self._remainder(solution)
        sequences = solution.accelerations[None] if remainder is None else np.stack((solution.accelerations, remainder))
        plans = consistent_plans(solution, sequences, ANYTIME_FEASIBILITY, slack)
        plan = plans[0]
        if plan is None or not plan.soft or float(plan.obstacle_slack.max(initial=0.0)) <= ANYTIME_FEASIBILITY:
            return plan
        # the plan pays for a penetration: the previous plan's remainder, from the same state, may not
        replay = plans[-1] if remainder is not None else None
        if replay is not None:
            window = self.horizon - self._plan_offset - 1  # the steps the remainder covers
            if replay.obstacle_slack[:, :window].max(initial=0.0) < plan.obstacle_slack[:, :window].max(initial=0.0):
                return None
        return plan

    def _remainder(self, solution: GameSolution) -> np.ndarray | None:
        """The previous plan's remaining inputs ``(2, N, 2)``, zero past their end, to replay from this step.

        ``None`` if there is none to replay (no plan, used up, or of another obstacle count); only the remainder's
        steps are compared (:meth:`_late_plan`).
        """
        previous, offset = self.solution, self._plan_offset + 1
        if previous is None or offset >= self.horizon:
            return None
        if previous.structure.n_obstacles != solution.structure.n_obstacles:
            return None
        accelerations = np.zeros_like(solution.accelerations)
        accelerations[:, : self.horizon - offset] = previous.accelerations[:, offset:]
        return accelerations

    def _shifted(self, previous: GameSolution, soft: bool) -> np.ndarray:
        """The previous solution shifted one step, in the layout of the hard or soft structure."""
        z = previous.shifted()
        if previous.soft == soft:
            return z
        target = build_game(self.horizon, previous.structure.n_obstacles, self.segment_samples, soft)
        return target.embed(z, previous.structure)

    def _solve(
        self,
        situation: Situation,
        warm_start: Any,
        *,
        soft: bool = False,
        time_limit: float | None = None,
        pivots: Any = None,
        slack: ObstacleSlack | None = None,
        config: SolverConfig | None = None,
    ) -> GameSolution:
        alpha = situation.alpha if self.alpha is None else self.alpha
        beta = situation.beta if self.beta is None else self.beta
        if self._weights is not None:
            alpha, beta = self._weights
        weights = self.obstacle_slack if slack is None else slack
        obstacles = situation.obstacles.copy()
        obstacles[:, 2] = np.sqrt(obstacles[:, 2] ** 2 + self._half_spacing2) + self.margin
        solution = solve_game(
            situation.x0, situation.targets, obstacles, alpha, beta, config=self.config, horizon=self.horizon,
            segment_samples=self.segment_samples, warm_start=warm_start, max_obstacles=len(obstacles),
            solver=config or (self.solver if soft else self._hard_solver), obstacle_slack=weights if soft else None,
            time_limit=time_limit, second_order=None if self.obstacles == "fallback" else False, pivots=pivots,
            screen_obstacles=False,  # the full game: warm solves gain nothing from the screening (docs/solver.md)
            interior_first=self._late and warm_start is not None,  # after a deadline hit (the module docstring)
        )  # fmt: skip
        self.stats.record(solution, warm_start is not None)
        return solution

    def _normalize(self, accelerations: np.ndarray) -> np.ndarray:
        u = accelerations / self._a_max
        norms = np.maximum(np.sqrt((u * u).sum(axis=1, keepdims=True)), 1.0)
        return u / norms


class _AgentView:
    """``act(obs)`` of one PettingZoo agent, backed by a shared :class:`GNEExpert`."""

    def __init__(self, expert: GNEExpert, agent: int) -> None:
        self.expert, self.agent = expert, agent

    def reset(self) -> None:
        """Reset the shared expert (idempotent within a step: both views call it)."""
        self.expert.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """This agent's normalized action."""
        situation = decode_observation(obs, self.agent, self.expert.config.max_obstacles)
        return self.expert.act_situation(situation)[self.agent]


@contextlib.contextmanager
def _collection_deferred(defer: bool) -> Iterator[None]:
    """Keep Python's cyclic garbage collector from running inside the block (if ``defer`` and it is enabled).

    A collection starts at whatever allocation crosses its threshold, and in a process that holds the game's
    solvers (about 10⁵ tracked objects) one of the oldest generation scans them all: longer than a real-time
    step's budget (``gc.callbacks`` times them). A step with a deadline defers it to the first allocation after the
    step; nothing is left uncollected.
    """
    paused = defer and gc.isenabled()
    if paused:
        gc.disable()
    try:
        yield
    finally:
        if paused:
            gc.enable()


def canonical(situation: Situation) -> Situation:
    """The situation with its obstacles in one fixed order: by centre x, then centre y, then radius.

    Each agent's observation lists the obstacles nearest first (:mod:`hrc_env.observation`), so the order differs
    between the two agents of a step and changes along an episode as the observer moves. The game's slots are
    ordered, and its solution warm-starts the next step slot by slot: in the observation's order a re-ranking would
    hand each obstacle another's multipliers and slacks, and the two agents' views of one step would not be the
    same step (:func:`_same`). The key is rounded to 1 mm, far coarser than the float32 rounding of the
    observation, so a step's obstacles keep their order however they are observed.
    """
    obstacles = situation.obstacles
    if len(obstacles) < 2:
        return situation
    key = np.round(obstacles, 3)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))
    if np.array_equal(order, np.arange(len(order))):
        return situation
    return dataclasses.replace(situation, obstacles=obstacles[order])


def _same(a: Situation, b: Situation, tol: float = 1e-4) -> bool:
    """Whether two decoded situations are the same step (observations are float32, so not bit-equal)."""
    return (
        a.obstacles.shape == b.obstacles.shape
        and abs(a.time_left - b.time_left) < 1e-6
        and abs(a.alpha - b.alpha) < 1e-6
        and abs(a.beta - b.beta) < 1e-6
        and bool(np.all(np.abs(a.x0 - b.x0) < tol))
        and bool(np.all(np.abs(a.targets - b.targets) < tol))
        and bool(np.all(np.abs(a.obstacles - b.obstacles) < tol))
    )
