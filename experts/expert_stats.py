"""The statistics of a :class:`experts.expert.GNEExpert`: every solve, every step, and how each step was answered.

One :class:`ExpertStats` per expert (``GNEExpert.stats``), cumulative until :meth:`ExpertStats.clear`; the
episode runners clear it per episode and sum its counts (:mod:`experts.reproduction.montecarlo`,
:class:`experts.game_human.GameHuman`). :meth:`ExpertStats.summary` is the row the logs and tables print.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from experts.game import GameSolution
from experts.mcp import MCPStatus


@dataclass
class ExpertStats:
    """Per-step solver statistics of a :class:`GNEExpert` (cumulative until :meth:`clear`).

    Attributes:
        solve_times: Wall time of every solve, retries included [s].
        iterations: Newton iterations of every solve.
        residuals: Natural-residual ∞-norm of every solve.
        warm: Whether each solve was warm-started.
        steps: Control steps (calls that computed a new action).
        failures: Solves that did not converge (warm or cold).
        cold_restarts: Steps whose warm solve failed and that retried from a re-initialised guess.
        fallbacks: Steps that applied the previous plan's next input.
        unrecovered: Steps with no converged solve and no previous plan (the last iterate was applied).
        soft_steps: Steps answered by a converged soft-game solve (``obstacles="soft"`` or ``"fallback"``).
        soft_violations: Of those, steps whose plan has a positive obstacle slack (the hard game had no nearby
            solution; the plan is the least-violation one).
        deadline_hits: Steps whose solves ran out of the deadline.
        late_iterates: Of those, steps answered by the solve's feasible best iterate (``anytime=True``).
        braked: Of those, steps without a previous plan: both players were given the braking input.
        infeasible: Solves stopped by the solver's infeasibility test (status ``INFEASIBLE``; among ``failures``).
        failed_iterates: Steps whose solves all failed before any deadline, answered by the plan of the soft
            game's best iterate (``obstacles="soft"`` or ``"fallback"``, ``anytime=True``), as a late step is.
        continuations: Steps that ran the soft game's continuation (:data:`CONTINUATION`), after every other solve
            of the step failed.
        late_filtered: Late steps (``deadline_hits``) whose answer the safety filter changed for at least one
            controlled player (:class:`experts.deadline.LateFilter`).
        interior_first: Warm solves of a deadline step that started with the interior point instead of the
            semismooth lead (:data:`experts.deadline.LEAD_SKIP`).
        step_times: Wall time of every control step, all its solves together [s].
        prime_times: Wall time of every step solved by :meth:`GNEExpert.prime` before a real-time loop [s]
            (counted in ``steps``, not in ``step_times``).
        penalty_ratios: :attr:`~experts.game.solve.GameSolution.penalty_ratio` of every converged soft solve.
        estimates: The ``(α̂, β̂)`` each step played with (``adapt=True``; empty otherwise).
    """

    solve_times: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    residuals: list[float] = field(default_factory=list)
    warm: list[bool] = field(default_factory=list)
    steps: int = 0
    failures: int = 0
    cold_restarts: int = 0
    fallbacks: int = 0
    unrecovered: int = 0
    soft_steps: int = 0
    soft_violations: int = 0
    deadline_hits: int = 0
    late_iterates: int = 0
    braked: int = 0
    infeasible: int = 0
    continuations: int = 0
    failed_iterates: int = 0
    late_filtered: int = 0
    interior_first: int = 0
    step_times: list[float] = field(default_factory=list)
    prime_times: list[float] = field(default_factory=list)
    penalty_ratios: list[float] = field(default_factory=list)
    estimates: list[tuple[float, float]] = field(default_factory=list)

    def record(self, solution: GameSolution, warm: bool) -> None:
        """Append one solve."""
        self.solve_times.append(solution.solve_time)
        self.iterations.append(solution.iterations)
        self.residuals.append(solution.residual)
        self.warm.append(warm)
        self.failures += not solution.converged
        self.infeasible += solution.status is MCPStatus.INFEASIBLE
        if solution.soft and solution.converged:
            self.penalty_ratios.append(solution.penalty_ratio)

    def clear(self) -> None:
        """Forget everything."""
        self.__init__()  # type: ignore[misc]

    def summary(self) -> dict[str, float]:
        """Medians, tails and counts, for logs and tables."""
        times = np.asarray(self.solve_times) if self.solve_times else np.zeros(1)
        steps = np.asarray(self.step_times) if self.step_times else np.zeros(1)
        return {
            "steps": self.steps,
            "solves": len(self.solve_times),
            "failures": self.failures,
            "cold_restarts": self.cold_restarts,
            "fallbacks": self.fallbacks,
            "unrecovered": self.unrecovered,
            "soft_steps": self.soft_steps,
            "soft_violations": self.soft_violations,
            "deadline_hits": self.deadline_hits,
            "late_iterates": self.late_iterates,
            "braked": self.braked,
            "continuations": self.continuations,
            "failed_iterates": self.failed_iterates,
            "late_filtered": self.late_filtered,
            "interior_first": self.interior_first,
            "step_time_median": float(np.median(steps)),
            "step_time_p99": float(np.percentile(steps, 99)),
            "step_time_max": float(steps.max()),
            "penalty_ratio_max": float(max(self.penalty_ratios, default=0.0)),
            "solve_time_median": float(np.median(times)),
            "solve_time_p95": float(np.percentile(times, 95)),
            "solve_time_max": float(times.max()),
            "iterations_median": float(np.median(self.iterations)) if self.iterations else 0.0,
        }
