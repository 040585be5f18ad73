"""Beyond the paper: the hard and the soft obstacle constraint side by side in scenario 3 (``--parts soft``).

The expert plays the paper's hard game, the soft game of :mod:`experts.game.slack` at every step, or the hard game
with the soft one as the fallback of a failed step (:data:`experts.expert.OBSTACLE_FORMULATIONS`). Each
formulation sees the same human noise at a given α (the run seeds do not depend on the formulation), so the
comparison at one α is paired. The table reports what the choice of default rests on: success, drops,
penetrations and their depth, the distance error, the robot's effort, and the steps the expert could not answer
(a failed step replays the previous plan).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from experts.experiment.stats import wilson_interval
from experts.expert import OBSTACLE_FORMULATIONS
from experts.reproduction.montecarlo import Condition, run_row, run_scenario3, run_seed, summarize
from hrc_env.config import TaskConfig


def conditions(alphas: Sequence[float], beta: float | None) -> list[Condition]:
    """Every formulation at every α (β: the given one, else α)."""
    return [Condition(a, a if beta is None else beta, 1.0, f) for a in alphas for f in OBSTACLE_FORMULATIONS]


def _matches(row: dict[str, Any], condition: Condition) -> bool:
    return (row["alpha"], row["beta"], row["noise_scale"], row["obstacles"]) == (
        condition.alpha, condition.beta, condition.noise_scale, condition.obstacles,
    )  # fmt: skip


def rows_of(rows: Sequence[dict[str, Any]], condition: Condition) -> list[dict[str, Any]]:
    """The CSV rows of one condition."""
    return [r for r in rows if _matches(r, condition)]


def summary(rows: Sequence[dict[str, Any]], confidence: float, seed: int) -> dict[str, Any]:
    """:func:`~experts.reproduction.montecarlo.summarize` plus penetration depth and unanswered steps."""
    out = summarize(rows, confidence, seed)
    depth = np.array([float(r["penetration_depth"]) for r in rows])
    steps = sum(float(r["solver_steps"]) for r in rows)
    unanswered = sum(float(r["solver_fallbacks"]) + float(r["solver_unrecovered"]) for r in rows)
    low, high = wilson_interval(int(unanswered), int(steps), confidence)
    out["penetration_depth_max"] = float(depth.max(initial=0.0))
    out["penetration_depth_mean"] = float(depth[depth > 0].mean()) if np.any(depth > 0) else 0.0
    out["unanswered"] = {"value": unanswered / max(steps, 1.0), "low": low, "high": high, "count": int(unanswered)}
    out["soft_violation_steps"] = int(sum(float(r["solver_soft_violations"]) for r in rows))
    out["step_time_median"] = float(np.median([float(r["solver_step_time_median"]) for r in rows]))
    out["step_time_p99"] = float(max(float(r["solver_step_time_p99"]) for r in rows))
    out["step_time_max"] = float(max(float(r["solver_step_time_max"]) for r in rows))
    return out


def _pct(entry: dict[str, float]) -> str:
    return f"{100 * entry['value']:.1f} [{100 * entry['low']:.1f}, {100 * entry['high']:.1f}]"


def markdown(
    rows: Sequence[dict[str, Any]], conds: Sequence[Condition], runs: int, confidence: float, seed: int
) -> str:
    """The side-by-side table, one line per α and formulation."""
    head = ("α", "β", "obstacles", "success [%]", "drops", "runs with a penetration", "mean / max depth [m]",
            "mean max distance [m]", "mean effort [m/s²]", "unanswered steps [%]", "steps with slack",
            "step time median / p99 / max [ms]")  # fmt: skip
    lines = [f"### Hard and soft obstacle constraints, scenario 3 ({runs} runs per cell, "
             f"{100 * confidence:g} % intervals, seed {seed})\n",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip
    for c in conds:
        s = summary(rows_of(rows, c), confidence, seed)
        m = s["max_distance_error"]
        cells = (f"{c.alpha:g}", f"{c.beta:g}", c.obstacles, _pct(s["success"]), str(s["dropped"]["count"]),
                 str(s["runs"] - s["collision_free"]["count"]),
                 f"{s['penetration_depth_mean']:.3f} / {s['penetration_depth_max']:.3f}",
                 f"{m['value']:.3f} [{m['low']:.3f}, {m['high']:.3f}]", f"{s['robot_effort']['value']:.3f}",
                 f"{_pct(s['unanswered'])} ({s['unanswered']['count']})", str(s["soft_violation_steps"]),
                 f"{1e3 * s['step_time_median']:.1f} / {1e3 * s['step_time_p99']:.0f} / "
                 f"{1e3 * s['step_time_max']:.0f}")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "*Unanswered*: steps whose solves all failed, so the expert replayed its previous plan (or, with no "
        "plan, applied the failed iterate). *Steps with slack*: soft-game answers with a positive obstacle "
        "slack (the hard game had no nearby solution). The mean depth is over the runs with a penetration. "
        "*Step time*: wall time of one `act()` (all its solves): the median of the runs' medians, the largest of "
        "the runs' 99th percentiles and the largest step, with as many episodes in parallel as workers.",
    ]
    return "\n".join(lines) + "\n"


def cooperative_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Scenarios 1 and 2 (both players play the game) under each formulation."""
    head = ("scenario", "α", "obstacles", "goal", "final time [s]", "min clearance [m]", "max |Δd| [m]",
            "failed solves / fallbacks")  # fmt: skip
    lines = ["### Scenarios 1 and 2 under each formulation\n", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = (str(r["scenario"]), f"{r['alpha']:g}", r["obstacles"], "yes" if r["reached_goal"] else "no",
                 f"{r['final_time']:.1f}", f"{r['min_clearance']:.3f}", f"{r['max_distance_error']:.3f}",
                 f"{r['solver_failures']:.0f} / {r['solver_fallbacks']:.0f}")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- real-time benchmark
def realtime(
    conditions: Sequence[Condition], runs: int, seed: int, config: TaskConfig, max_steps: int | None = None
) -> list[dict[str, Any]]:
    """Closed-loop scenario 3, serially in this process (nothing else of ours running): one row per condition.

    Each row pools every ``act()`` of its ``runs`` episodes: ``step_median``, ``step_p99`` and ``step_max`` [s],
    ``unanswered`` (the share of steps that replayed a plan, braked or applied a failed iterate), ``deadline_hits``,
    ``late_iterates`` (steps answered by the plan of an unconverged iterate: deadline hits, and soft-game steps
    whose solves all failed), ``drops`` and ``success`` (counts of runs).
    The episodes are those of the reproduction (same seeds).
    """
    out = []
    for condition in conditions:
        times, results, braked, iterates, count = [], [], 0.0, 0.0, 0
        for run in range(runs):
            result = run_scenario3(condition, run, run_seed(seed, condition.alpha, run), config, max_steps)
            times.append(result["step_times"])  # a primed first step (with a deadline) is not timed
            results.append(run_row(result, config))
            count += int(result["solver"]["solver_steps"])
            braked += result["solver"]["solver_braked"]
            iterates += result["solver"]["solver_late_iterates"] + result["solver"]["solver_failed_iterates"]
        steps = np.concatenate(times)
        unanswered = braked + sum(r["solver_fallbacks"] + r["solver_unrecovered"] for r in results)
        out.append({
            "alpha": condition.alpha, "obstacles": condition.obstacles, "deadline": condition.deadline,
            "anytime": condition.anytime, "late_iterates": int(iterates), "runs": runs,
            "steps": count, "step_median": float(np.median(steps)),
            "step_p99": float(np.percentile(steps, 99)), "step_max": float(steps.max()),
            "unanswered": float(unanswered / count), "deadline_hits": int(sum(r["solver_deadline_hits"]
                                                                                     for r in results)),
            "drops": int(sum(r["dropped"] for r in results)), "success": int(sum(r["success"] for r in results)),
        })  # fmt: skip
    return out


def realtime_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The real-time table of :func:`realtime`."""
    head = ("α", "obstacles", "deadline", "late answer", "runs", "steps", "act() median / p99 / max [ms]",
            "unanswered steps", "deadline hits", "answered by an iterate", "drops", "success")  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        deadline = "none" if r["deadline"] is None else f"{1e3 * r['deadline']:g} ms"
        late = "–" if r["deadline"] is None else "iterate" if r["anytime"] else "plan"
        cells = (f"{r['alpha']:g}", r["obstacles"], deadline, late, str(r["runs"]), str(r["steps"]),
                 f"{1e3 * r['step_median']:.2f} / {1e3 * r['step_p99']:.1f} / {1e3 * r['step_max']:.1f}",
                 f"{100 * r['unanswered']:.2f} %", str(r["deadline_hits"]), str(r["late_iterates"]), str(r["drops"]),
                 f"{r['success']} / {r['runs']}")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
