"""The expert's real-time behaviour on the held-out episodes, per obstacle formulation, deadline and late answer.

The scenario-3 benchmark (:func:`experts.reproduction.formulations.realtime`) has one human, the noisy
virtual-target follower, in one scenario. This one runs the episodes every controller of the library is judged
on (:mod:`training.evaluate`: random scenarios with 0–3 obstacles, half of them beside the game human, half
beside the virtual-target human), with the expert driving the robot as it does there: ``GNEExpert("both", ...)``,
whose one solve per step also gives the game human its action. Every episode runs serially in this process, so
the step times are those of one core (start it on an otherwise idle machine).

For each ``(obstacles, deadline, anytime)`` setting a row pools every ``act()`` of the episodes:

* ``steps``, the control steps, and ``step_median``, ``step_p99``, ``step_max`` [s], the wall time of one, all its
  solves together (with a deadline, of the steps after each episode's first, which the expert solves before the
  loop: :meth:`experts.expert.GNEExpert.prime`);
* ``unanswered``, the share of steps with no answer from the step's own game (the previous plan replayed, the
  players braked, or a failed iterate applied);
* ``deadline_hits`` and ``late_iterates`` (the steps the plan of an unconverged iterate answered: late steps, and
  soft-game steps whose solves all failed);
* ``drops``, ``collisions``, ``success`` and ``goal`` (counts of episodes).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from training.episodes import EpisodeDistribution, EpisodeRunner

HELD_OUT = EpisodeDistribution(obstacles=(0, 3))
"""The held-out distribution of ``hrc evaluate --obstacles 0 3`` (its seeds start at ``DEFAULT_EVAL_SEED``)."""

Setting = tuple[str, float | None, bool]
"""``(obstacles, deadline, anytime)``: the expert's obstacle formulation, its deadline [s] (``None``: none) and
whether a late step takes the plan of its iterate (:class:`experts.expert.GNEExpert`)."""


def realtime_heldout(
    settings: Sequence[Setting], seeds: Sequence[int], distribution: EpisodeDistribution = HELD_OUT
) -> list[dict[str, Any]]:
    """One row per setting on the episodes of ``seeds`` (see the module docstring).

    Raises:
        ValueError: no seeds, or a setting the expert rejects (its message names the field).
    """
    from experts.expert import GNEExpert

    if not len(seeds):
        raise ValueError("seeds must hold at least one held-out seed")
    out = []
    for obstacles, deadline, anytime in settings:
        # the expert is built (and compiled) before the clock runs, as a real-time loop would
        expert = GNEExpert("both", config=distribution.config, margin=distribution.expert_margin,
                           obstacles=obstacles, deadline=deadline, anytime=anytime).build()  # fmt: skip
        runner = EpisodeRunner(dataclasses.replace(distribution, expert_obstacles=obstacles), expert=expert)
        times: list[float] = []  # a primed first step (with a deadline) is not timed, but counted in ``steps``
        count = 0
        counts = dict.fromkeys(("unanswered", "deadline_hits", "late_iterates", "drops", "collisions", "success",
                                "goal"), 0)  # fmt: skip
        try:
            for seed in seeds:
                record = runner.run(distribution.draw(seed), None, label=False)
                stats, metrics = expert.stats, record.metrics  # the runner clears the stats for every episode
                times += stats.step_times
                count += stats.steps
                counts["unanswered"] += stats.fallbacks + stats.unrecovered + stats.braked
                counts["deadline_hits"] += stats.deadline_hits
                counts["late_iterates"] += stats.late_iterates + stats.failed_iterates
                counts["drops"] += int(metrics["dropped"])
                counts["collisions"] += int(metrics["collided"])
                counts["success"] += int(metrics["success"])
                counts["goal"] += int(metrics["reached_goal"])
        finally:
            runner.close()
        steps = np.asarray(times)
        out.append({
            "obstacles": obstacles, "deadline": deadline, "anytime": anytime, "episodes": len(seeds),
            "steps": count, "step_median": float(np.median(steps)),
            "step_p99": float(np.percentile(steps, 99)), "step_max": float(steps.max()),
            **counts, "unanswered": counts["unanswered"] / count,
        })  # fmt: skip
    return out


def realtime_heldout_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The table of :func:`realtime_heldout`."""
    head = ("obstacles", "deadline", "late answer", "episodes", "steps", "act() median / p99 / max [ms]",
            "unanswered steps", "deadline hits", "answered by an iterate", "drops", "collisions", "success",
            "goal")  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        deadline = "none" if r["deadline"] is None else f"{1e3 * r['deadline']:g} ms"
        late = "–" if r["deadline"] is None else "iterate" if r["anytime"] else "plan"
        n = r["episodes"]
        cells = (r["obstacles"], deadline, late, str(n), str(r["steps"]),
                 f"{1e3 * r['step_median']:.2f} / {1e3 * r['step_p99']:.1f} / {1e3 * r['step_max']:.1f}",
                 f"{100 * r['unanswered']:.2f} %", str(r["deadline_hits"]), str(r["late_iterates"]),
                 str(r["drops"]), str(r["collisions"]), f"{r['success']} / {n}", f"{r['goal']} / {n}")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
