"""The receding-horizon GNE expert (``docs/formulation.md`` §3): solve from the measured state, apply the first input.

Every step the expert rebuilds the physical situation from an observation (or the env state), with its obstacles
in one fixed order (:func:`experts.situations.canonical`; each agent's observation lists them nearest first), solves the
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

**Deadline** (``deadline=``): every step returns within the wall-time budget; a step that runs out of time is
answered by the plan of its iterate, the previous plan, or braking, through the safety filter, and warm solves
whose semismooth lead is likely to fail start with the interior point (:mod:`experts.deadline`). :meth:`GNEExpert.prime`
solves an episode's first step before a real-time loop starts, without the budget.

**Defaults.** ``GNEExpert()`` plays ``obstacles="fallback"`` with ``deadline=REALTIME_DEADLINE`` (20 ms, a fifth
of the control period), its late answers through the safety filter. In closed-loop scenario 3 (200 runs per α)
and on 600 held-out episodes it left 0.00 % of the steps unanswered and dropped no payload, where the hard game
without a budget dropped 165 in scenario 3, and its slowest step took 15.2–18.6 ms
(``results/bench_realtime_default.md``). With a budget the expert stops where the clock says, so its results depend
on the machine's speed and load as well as on the seeds; with ``deadline=None`` they depend only on the seeds.
:meth:`GNEExpert.realtime` is the default expert with every solver built before its first step, and
:meth:`GNEExpert.prime` solves an episode's first step before the loop starts. :meth:`GNEExpert.paper` is the
paper's expert, the hard game without a budget: the reproduction, the datasets, the evaluations and the env's game
human run it (or their configured formulation) without a budget.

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

import dataclasses
import math
import time
import warnings
from typing import Any

import numpy as np

from experts.deadline import (
    LEAD_SKIP,
    REALTIME_DEADLINE,
    LateFilter,
    StepBudget,
    collection_deferred,
    late_plan,
    remainder,
)
from experts.expert_stats import ExpertStats
from experts.game import GameSolution, ObstacleSlack, build_game, solve_game
from experts.game.model import check_count
from experts.game.solve import prepare
from experts.mcp import MCPStatus, SolverConfig
from experts.responsibility import EstimatorConfig, ResponsibilityEstimator
from experts.situations import canonical, same_step
from hrc_env.config import TaskConfig, check_range
from hrc_env.observation import Situation, decode_observation, decode_state

PLAYERS = {"human": (0,), "robot": (1,), "both": (0, 1)}
OBSTACLE_FORMULATIONS = ("hard", "soft", "fallback")
"""Values of ``GNEExpert(obstacles=...)`` (see the module docstring)."""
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
        deadline: Wall-time budget of a control step [s], in ``(0, dt]``; the default :data:`REALTIME_DEADLINE` is
            20 ms. ``None``: no deadline, and the results depend only on the seeds, not on the machine.
        anytime: Past the deadline, answer with the consistent plan of the solve's best iterate when it has one
            (:data:`experts.deadline.ANYTIME_FEASIBILITY`) before falling back on the previous plan; ``False``
            always falls back. So is a step of the soft game (``"soft"``, ``"fallback"``) whose solves all failed
            answered; for the hard game without a deadline it changes nothing.
        late_filter: Pass the answer of a step that ran out of its deadline through the safety filter
            (:class:`experts.deadline.LateFilter`); ``False`` applies it as it is. Without a deadline no step is late.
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
        deadline: float | None = REALTIME_DEADLINE,
        anytime: bool = True,
        late_filter: bool = True,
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
        if not isinstance(late_filter, bool):
            raise ValueError(f"late_filter must be a bool (True or False), got {late_filter!r}")
        self._late_filter = LateFilter(self.config, PLAYERS[players]) if late_filter else None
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
        """The paper's expert: the hard obstacle game, without a deadline (its results depend only on the seeds).

        ``GNEExpert.paper(players, config, **options)`` is ``GNEExpert(players, config, obstacles="hard",
        deadline=None, **options)``; ``options`` are the other keyword arguments of :class:`GNEExpert`.
        """
        return cls(players, config, **{"obstacles": "hard", "deadline": None, **options})

    @classmethod
    def realtime(cls, players: str = "both", config: TaskConfig | None = None, **options: Any) -> GNEExpert:
        """The default expert (``"fallback"``, the :data:`REALTIME_DEADLINE` budget) with every solver built.

        ``GNEExpert.realtime(players, config, **options)`` is ``GNEExpert(players, config, **options).build()``:
        every solver is built (or fetched from the caches) before the first step, so no step pays for it. Its
        results depend on the machine's speed and load, not only on the seeds (the module docstring);
        ``python scripts/bench_realtime.py`` measures the machine.
        """
        return cls(players, config, **options).build()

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
        self._lead_skip = 0  # steps left whose warm solves start interior-first (experts.deadline.LEAD_SKIP)
        self._lead_failed = False  # whether a warm semismooth lead of this step failed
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
        return self._own(self.act_situation(self._decode(obs)))

    def prime(self, obs: np.ndarray) -> np.ndarray:
        """Solve the step of ``obs`` without the deadline, before a real-time loop starts; its action(s) as :meth:`act`.

        A receding-horizon controller starts from a converged solve of its first problem, found while the system
        waits at rest: a cold solve of a game with obstacles can take longer than a real-time budget, and an
        episode started from an unconverged iterate's plan warm-starts every next step from it. ``act(obs)``
        with the same observation then returns this answer at once (it is that step's, :meth:`act_situation`),
        and the next steps warm-start from its plan. The solve counts in :attr:`stats` like any step's, but its
        wall time goes to ``stats.prime_times``, not ``step_times`` (the steps a loop waits for). Without a
        deadline it is :meth:`act`.
        """
        return self._own(self.prime_situation(self._decode(obs)))

    def prime_situation(self, situation: Situation) -> np.ndarray:
        """:meth:`prime` from the physical situation: both players' normalized actions ``(2, 2)``."""
        deadline, timed = self.deadline, len(self.stats.step_times)
        self.deadline = None
        try:
            actions = self.act_situation(situation)
        finally:
            self.deadline = deadline
        if len(self.stats.step_times) > timed:  # a new step (not the answer of this situation already given)
            self.stats.prime_times.append(self.stats.step_times.pop())
        return actions

    def _decode(self, obs: np.ndarray) -> Situation:
        """The situation of an observation of the controlled player (the robot's for ``"both"``)."""
        return decode_observation(obs, 0 if self.players == "human" else 1, self.config.max_obstacles)

    def _own(self, actions: np.ndarray) -> np.ndarray:
        """The actions of the controlled player(s) from both players' ``(2, 2)``."""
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
        input, so the plan is that solution's remainder; a late step's filtered answer may differ from it); the
        rows past the plan's end (after fallbacks) and the whole plan after an unrecovered step are NaN. For
        supervising a policy with the expert's intent beyond its first action (action chunking).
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
        if self._last is not None and same_step(self._last[0], situation):
            return self._last[1]
        if self.deadline is not None and len(situation.obstacles) not in self._built:
            # building is setup, not control: the step's budget starts once its solvers exist
            for soft in self._formulations:
                self._prepare(len(situation.obstacles), soft)
            self._built.add(len(situation.obstacles))
        with collection_deferred(self.deadline is not None):
            return self._step(situation)

    def _step(self, situation: Situation) -> np.ndarray:
        """One control step of :meth:`act_situation`: its solves, its answer and its statistics."""
        budget = StepBudget(self.deadline, (self.obstacles, len(situation.obstacles)))
        self.stats.steps += 1
        if self.adapt:
            self._estimate(situation)
        self._lead_failed = False
        solution, late = self._answer(situation, budget)
        self._late = late
        self._lead_skip = LEAD_SKIP if self._lead_failed else max(self._lead_skip - 1, 0)
        self._played = solution if solution.converged else None
        if solution.converged:
            self.solution, self._plan_offset = solution, 0
            accelerations = solution.accelerations[:, 0]
            if solution.soft:
                self.stats.soft_steps += 1
                self.stats.soft_violations += bool(solution.obstacle_slack.max(initial=0.0) > self.solver.tol)
        elif (late or solution.soft) and self.anytime and (plan := self._late_plan(solution, late)) is not None:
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
        if late and self._late_filter is not None:
            actions, changed = self._late_filter(situation, actions)
            self.stats.late_filtered += changed
        self._last = (situation, actions)
        self.stats.step_times.append(budget.close(late))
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

    def _answer(self, situation: Situation, budget: StepBudget) -> tuple[GameSolution, bool]:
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
        if self.deadline is not None and warm is not None and self._plan_offset + 1 < self.horizon:
            attempts = [attempt for attempt in attempts if attempt[1] == "warm"]
        best: GameSolution | None = None  # the soft game's failed solve with the least residual
        spent = False  # whether an attempt was left out because the budget had nothing left for it
        for index, (use_soft, kind) in enumerate(attempts):
            if index and not budget.allows_attempt():
                spent = True
                break
            if kind == "warm":
                shifted = self._shifted(warm, use_soft)  # type: ignore[arg-type]  # warm attempts need a warm start
                solution = self._timed(situation, budget, shifted, soft=use_soft, pivots=warm.pivots)  # type: ignore[union-attr]
            elif kind == "cold":
                self.stats.cold_restarts += bool(index)
                solution = self._timed(situation, budget, None, soft=use_soft)
            else:
                self.stats.continuations += 1
                solution = self._continuation(situation, budget, best)
            if solution.converged or solution.status is MCPStatus.TIME_LIMIT:
                break
            if solution.soft and kind != "continuation" and (best is None or solution.residual < best.residual):
                best = solution
        if solution.converged:
            return solution, False
        late = self.deadline is not None and (spent or solution.status is MCPStatus.TIME_LIMIT or budget.passed())
        self.stats.deadline_hits += late
        return (solution if late or best is None else best), late

    def _continuation(self, situation: Situation, budget: StepBudget, best: GameSolution | None) -> GameSolution:
        """The soft game's continuation in its penalty (:data:`CONTINUATION`).

        Returns:
            Its converged solve; else its solve that ran out of time; else the failed solve of the full game (the
            continuation's or ``best``) with the least residual.
        """
        for factor in CONTINUATION:
            milder = dataclasses.replace(self.obstacle_slack, weight=factor * self.obstacle_slack.weight)
            with warnings.catch_warnings():  # its exactness does not matter: only its solution is used, as a start
                warnings.filterwarnings("ignore", "soft obstacle penalty near its exactness bound", RuntimeWarning)
                solution = self._timed(situation, budget, None, soft=True, slack=milder,
                                       config=self._continuation_solver)  # fmt: skip
            if solution.converged:
                solution = self._timed(situation, budget, solution.z, soft=True, config=self._continuation_solver)
                if solution.converged:
                    return solution
                if best is None or solution.residual < best.residual:
                    best = solution
            if solution.status is MCPStatus.TIME_LIMIT or budget.passed():
                return solution
        return solution if best is None else best

    def _timed(self, situation: Situation, budget: StepBudget, warm_start: Any, **options: Any) -> GameSolution:
        """One solve of the step, within what its budget leaves."""
        limit = budget.solve_limit()
        called = time.perf_counter()
        solution = self._solve(situation, warm_start, time_limit=limit, **options)
        budget.solved(called, solution.solve_time, limit)
        return solution

    def _late_plan(self, solution: GameSolution, late: bool) -> GameSolution | None:
        """The plan that answers a step from ``solution``, its last solve (:func:`experts.deadline.late_plan`).

        A late step whose answer passes the safety filter is not compared with replaying the previous plan: the
        filter keeps the applied action clear of the obstacles, and the fresher plan answers.
        """
        offset = self._plan_offset + 1
        rest = None if late and self._late_filter is not None else remainder(self.solution, offset, solution)
        slack = self.obstacle_slack if self.obstacles == "fallback" else None
        return late_plan(solution, rest, self.horizon - offset, slack)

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
        solver = config or (self.solver if soft else self._hard_solver)
        # with a deadline, a warm solve whose semismooth lead is likely to fail starts with the interior point: after
        # a deadline hit, in the soft game, and for LEAD_SKIP steps after a failed lead (experts.deadline.LEAD_SKIP)
        timed = self.deadline is not None and warm_start is not None
        interior = timed and (self._late or soft or self._lead_skip > 0)
        solution = solve_game(
            situation.x0, situation.targets, obstacles, alpha, beta, config=self.config, horizon=self.horizon,
            segment_samples=self.segment_samples, warm_start=warm_start, max_obstacles=len(obstacles),
            solver=solver, obstacle_slack=weights if soft else None,
            time_limit=time_limit, second_order=None if self.obstacles == "fallback" else False, pivots=pivots,
            screen_obstacles=False,  # the full game: warm solves gain nothing from the screening (docs/solver.md)
            interior_first=interior,
        )  # fmt: skip
        self.stats.record(solution, warm_start is not None)
        self.stats.interior_first += interior
        # a warm lead that has not converged hands over after its cap: a warm solve past it ran the interior point
        self._lead_failed |= timed and not interior and solution.iterations > solver.warm_semismooth_iter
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
