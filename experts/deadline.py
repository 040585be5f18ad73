"""The real-time budget of the expert's control step (``GNEExpert(deadline=...)``) and its late answers.

**Deadline** (``deadline=``): every step returns within the wall-time budget. The solver stops before any stretch
of work that would overrun, the budget of a solve counts its setup, the work after the last solve is kept in hand
as measured on this machine with room for a stall of the process (:data:`LATE_RESERVE`, :data:`TAIL_DECAY`), no
attempt starts once less than :data:`MIN_ATTEMPT` is left beyond that reserve, and Python's garbage collector waits
until the step has returned. A solve that runs out of time ends the step's attempts and counts a deadline hit. The
step is then answered, in this order of preference, by:

1. the plan of the solve's best iterate, if it has one (``anytime=True``, the default): its accelerations, clipped
   to the limits, rolled out from the measured state, with the least band (and soft obstacle) slack
   (:func:`experts.game.rollout.consistent_plans`, with the previous plan's remainder in the same pass), if that
   keeps both players within their speed limits and, in the hard game, the payload clear of the obstacles (every
   row within :data:`ANYTIME_FEASIBILITY`; ``"fallback"`` reads a hard iterate through an obstacle as the soft
   game's, whose plan pays for it), and, if it pays for a penetration, if replaying the previous plan from the
   same state would penetrate at least as deep (:func:`late_plan`; not with ``late_filter=True``, the
   default, whose filter guards the applied action). It becomes the step's plan and warm start, and
   :attr:`~experts.expert_stats.ExpertStats.late_iterates` counts it. Its multipliers and stationarity are not
   asked for: only the plan is applied, and every finite iterate of the soft game has one;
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
cascade of replayed plans ended in drops (``results/bench_realtime.md``). So do the soft game's warm solves and,
for :data:`LEAD_SKIP` steps, those after a step whose semismooth lead failed: such leads mostly fail again, and
each failure costs several milliseconds of the budget.

None of the three answers is the game's answer to the measured state, so a late step's answer then passes the
safety filter (``late_filter=True``, the default; :class:`LateFilter`, :mod:`experts.safety`): each controlled
player's action is replaced by the nearest one that keeps the predicted payload clear of the obstacles and its
length within half the drop distance, and :attr:`~experts.expert_stats.ExpertStats.late_filtered` counts the
steps it changed.

Solvers are built on first use (an obstacle count's first step builds them before its clock starts);
:meth:`experts.expert.GNEExpert.build` builds them all beforehand. An episode's first step has no plan to
warm-start from, and a cold solve of a game with obstacles can take longer than the budget:
:meth:`experts.expert.GNEExpert.prime` solves it before the loop
starts, without the budget, as a receding-horizon controller starts from a converged first plan.

This module holds the budget's parts: :class:`StepBudget`, the clock of one step (what each solve may use, whether
a further attempt may start, the tail it measures), :func:`late_plan`, the answer of a late step from its
iterate, :class:`LateFilter`, its safety filter, and :func:`collection_deferred`, which keeps the garbage
collector out of the step.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import math
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from experts.game.rollout import consistent_plans
from experts.safety import PASSED, SafetyFilter, SafetyFilterConfig
from hrc_env.config import TaskConfig
from hrc_env.observation import encode_observations

if TYPE_CHECKING:
    from experts.game import GameSolution, ObstacleSlack
    from hrc_env.observation import Situation

REALTIME_DEADLINE = 0.02
"""The expert's default per-step budget [s] (``GNEExpert(deadline=...)``), a fifth of the control period ``dt = 0.1``.

``deadline=None`` runs without one (see :mod:`experts.expert`). ``results/bench_realtime.md`` measures each
obstacle formulation with and without it on scenario 3 and on held-out episodes: there every ``act()`` ended
within the budget (the solver stops before a stretch of work that would overrun its share, and the reserve covers
what follows), and so on a machine whose steps took about twice as long (``results/bench_realtime_default.md``),
where the slowest step of the real-time expert took 18.6 ms (the hard game's 22.0 ms). The budget must fit the
machine: ``python scripts/bench_realtime.py`` measures a machine's tail and its scheduler's stalls."""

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

LEAD_SKIP = 3
"""Steps after one whose warm semismooth lead failed during which a deadline step's warm solves start with the
interior point (``solve_game(interior_first=True)``); warm solves of the soft game always do.

A warm solve runs semismooth Newton first, for up to ``warm_semismooth_iter`` (30) iterations, and hands over to
the interior point if it has not converged: a failed lead costs all 30, several milliseconds on a slow machine.
In closed-loop scenario 3 a lead that follows a failed one mostly fails too, and most of the soft game's leads
fail; started with the interior point, those solves leave more of the budget to converge in
(``results/bench_realtime_default.md``). Without a deadline the order is the solver's, and the results depend only
on the seeds."""

_TAILS: dict[tuple[str, int], float] = {}
"""The longest tail [s] per obstacle formulation and obstacle count (see :data:`TAIL_DECAY`)."""


class StepBudget:
    """The clock of one control step with a deadline: what its solves may use and the tail it leaves.

    Args:
        deadline: The step's budget [s] (``None``: none, and every method answers as if time were unlimited).
        key: The obstacle formulation and count of the step, under which its tail is remembered (:data:`_TAILS`).
        start: The ``time.perf_counter()`` at which the step started (``None``: now).
    """

    def __init__(self, deadline: float | None, key: tuple[str, int], start: float | None = None) -> None:
        self.deadline, self.key = deadline, key
        self.start = time.perf_counter() if start is None else start
        self.stop = self.start  # where the step's last solve was to stop (or did): the tail's start

    def limit(self) -> float:
        """What the deadline leaves a solve of the step [s] (``inf``: no deadline).

        The solver stops before an iteration that would overrun; its result is then packed and a late step
        rebuilds the iterate's plan: the longest such tail measured so far (:data:`TAIL_DECAY`), and at least
        :data:`LATE_RESERVE` of the budget, is kept in hand.
        """
        if self.deadline is None:
            return math.inf
        reserve = max(LATE_RESERVE * self.deadline, _TAILS.get(self.key, 0.0))
        return self.deadline - (time.perf_counter() - self.start) - reserve

    def solve_limit(self) -> float | None:
        """The ``time_limit`` of the step's next solve (``None``: none; at least 1 µs)."""
        return None if self.deadline is None else max(self.limit(), 1e-6)

    def allows_attempt(self) -> bool:
        """Whether a further attempt of the step may start.

        It may if at least :data:`MIN_ATTEMPT` of the budget is left beyond the reserve; with less, its setup and
        packing alone would take what is left.
        """
        return self.deadline is None or self.limit() >= MIN_ATTEMPT * self.deadline

    def passed(self) -> bool:
        """Whether the deadline has passed."""
        return self.deadline is not None and time.perf_counter() - self.start >= self.deadline

    def solved(self, called: float, solve_time: float, limit: float | None) -> None:
        """Note a solve called at ``called`` that took ``solve_time`` [s] with ``limit``: what follows is the tail."""
        self.stop = called + (solve_time if limit is None else min(solve_time, limit))

    def close(self, late: bool) -> float:
        """End the step; a late step's tail updates the remembered longest one. Returns the step's wall time [s]."""
        end = time.perf_counter()
        if late and self.deadline is not None:
            _TAILS[self.key] = max(TAIL_DECAY * _TAILS.get(self.key, 0.0), end - self.stop)
        return end - self.start


def late_plan(
    solution: GameSolution, rest: np.ndarray | None, window: int, slack: ObstacleSlack | None
) -> GameSolution | None:
    """The plan that answers a late step from its solve's iterate (``None``: none, the previous plan is replayed).

    With ``slack`` (``"fallback"``) a hard iterate through an obstacle is read as the soft game's: the step would
    have switched to that game had it had the time. A plan that pays for a penetration answers only if replaying
    the previous plan from the same state would penetrate at least as deep over the ``window`` steps it covers: an
    unconverged iterate is no reason to enter an obstacle that the last converged plan keeps clear of. Both plans
    are rolled out together (:func:`~experts.game.rollout.consistent_plans`): this is the work a late step does
    after its solve, inside its budget.

    Args:
        solution: The step's last solve (unconverged).
        rest: The previous plan's remaining inputs ``(2, N, 2)``, zero past their end (:func:`remainder`);
            ``None``: none to replay.
        window: How many of ``rest``'s steps are the previous plan's.
        slack: The soft game's weights to read a hard iterate with (``None``: a hard iterate through an obstacle
            has no plan).
    """
    sequences = solution.accelerations[None] if rest is None else np.stack((solution.accelerations, rest))
    plans = consistent_plans(solution, sequences, ANYTIME_FEASIBILITY, slack)
    plan = plans[0]
    if plan is None or not plan.soft or float(plan.obstacle_slack.max(initial=0.0)) <= ANYTIME_FEASIBILITY:
        return plan
    # the plan pays for a penetration: the previous plan's remainder, from the same state, may not
    replay = plans[-1] if rest is not None else None
    if replay is not None and (
        replay.obstacle_slack[:, :window].max(initial=0.0) < plan.obstacle_slack[:, :window].max(initial=0.0)
    ):
        return None
    return plan


def remainder(previous: GameSolution | None, offset: int, solution: GameSolution) -> np.ndarray | None:
    """The remaining inputs ``(2, N, 2)`` of ``previous`` from its step ``offset`` on, zero past their end.

    ``None`` if there is none to replay (no plan, used up, or of another obstacle count than ``solution``'s).
    """
    horizon = solution.structure.horizon
    if previous is None or offset >= horizon:
        return None
    if previous.structure.n_obstacles != solution.structure.n_obstacles:
        return None
    accelerations = np.zeros_like(solution.accelerations)
    accelerations[:, : horizon - offset] = previous.accelerations[:, offset:]
    return accelerations


class LateFilter:
    """The safety filter of a late step's answer (:mod:`experts.safety`).

    Each controlled player's action is replaced by the nearest one that keeps the predicted payload clear of the
    obstacles and its length within the band. A late step is answered by an unconverged iterate's plan, the
    previous plan or braking: none of them is the game's answer to the measured state, and a chain of such steps
    can let the payload's length drift until it drops. The filter reads only the player's own observation, rebuilt
    from the situation (:func:`hrc_env.observation.encode_observations`), and answers in microseconds, inside the
    step's reserve (:data:`LATE_RESERVE`).

    Args:
        config: The task the observations are encoded for.
        players: The controlled players (0 human, 1 robot).
        settings: The filter's settings (``None``: :class:`~experts.safety.SafetyFilterConfig()`); its ``agent`` is
            set per player.
    """

    def __init__(self, config: TaskConfig, players: tuple[int, ...], settings: SafetyFilterConfig | None = None):
        base = settings if settings is not None else SafetyFilterConfig()
        self.config = config
        self.filters = {agent: SafetyFilter(None, dataclasses.replace(base, agent=agent), config) for agent in players}

    def __call__(self, situation: Situation, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        """The filtered normalized actions ``(2, 2)`` of both players, and whether the filter changed one.

        The rows of players that are not controlled are returned as given.
        """
        x0 = situation.x0
        human, robot = x0[0, :2], x0[1, :2]
        error = float(np.hypot(*(human - robot))) - self.config.payload_length
        observations = encode_observations(
            tuple(x0.ravel().tolist()), tuple(situation.targets.ravel().tolist()),
            [tuple(o) for o in situation.obstacles.tolist()], self.config.max_obstacles, error,
            (situation.alpha, situation.beta, situation.time_left),
        )  # fmt: skip
        out, changed = actions, False
        for agent, shield in self.filters.items():
            action = shield.filter(observations[agent], actions[agent])
            if shield.last_status != PASSED:
                if not changed:
                    out, changed = actions.copy(), True
                out[agent] = action
        return out, changed


@contextlib.contextmanager
def collection_deferred(defer: bool) -> Iterator[None]:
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
