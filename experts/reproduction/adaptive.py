"""Beyond the paper: the robot infers the human's responsibility online (``hrc reproduce --parts adaptive``).

Three studies of :class:`experts.expert.GNEExpert` with ``adapt=True`` (:mod:`experts.responsibility`):

* **Scenario 3** at every nominal α: the adaptive expert beside the fixed one on the same runs (the fixed runs are
  part 3's, reused from the store).
* **A cooperative human**: the game's own human side at a true α, the robot told a wrong nominal α. The estimate
  should converge to the true α, and the human's share of the effort should stay that of the game played with the
  true α fixed (no needless takeover).
* **A human who switches** mid-episode from cooperative (true α) to ignoring the band and the obstacles (the
  noise-free virtual-target human): how fast the estimate follows.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experts.experiment.runner import Job
from experts.expert import GNEExpert
from experts.reproduction.montecarlo import Condition, run_row, run_scenario3, scenario3_jobs, summarize, write_csv
from experts.responsibility import EstimatorConfig
from hrc_env.config import TaskConfig
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import HumanModel, PolicyHuman, SwitchingHuman, VirtualTargetHuman

COOPERATIVE_STD = 0.05
"""The estimator's ``measurement_std`` [m/s²] against the noise-free game human (it has no acceleration noise)."""
STUDY = ((2, 0.05, 0.5, None), (2, 0.3, 0.05, None), (1, 0.1, 0.5, None), (2, 0.5, 0.5, 0.5))
"""The cooperative and switching runs: ``(scenario, true α, nominal α, switch fraction or None)``."""


def conditions(alphas: Sequence[float], beta: float | None) -> list[Condition]:
    """The fixed and the adaptive expert at every nominal α (β: the given one, else α)."""
    return [Condition(a, a if beta is None else beta, 1.0, adapt=adapt) for a in alphas for adapt in (False, True)]


def cooperative_jobs(config: TaskConfig, max_steps: int | None) -> list[Job]:
    """One :func:`run_cooperative_estimate` job per entry of :data:`STUDY`."""
    jobs = []
    for scenario, true, nominal, switch in STUDY:
        kwargs = {"scenario": scenario, "true_alpha": true, "nominal": nominal, "switch": switch,
                  "config": config, "max_steps": max_steps}  # fmt: skip
        jobs.append(Job(f"adaptive_s{scenario}_true{true:g}_nom{nominal:g}_sw{switch}_steps{max_steps}", kwargs))
    return jobs


def _human(true_alpha: float, config: TaskConfig, switch: float | None) -> HumanModel:
    cooperative = PolicyHuman(GNEExpert.paper("human", config, alpha=true_alpha, beta=true_alpha))
    if switch is None:
        return cooperative
    return SwitchingHuman(cooperative, VirtualTargetHuman(noise_std=0.0), switch)


def _episode(robot: GNEExpert, human: HumanModel, scenario: int, nominal: float, config: TaskConfig,
             max_steps: int | None) -> PayloadCarryRobotEnv:  # fmt: skip
    env = PayloadCarryRobotEnv(scenario=scenario, config=config, human=human, alpha=nominal, beta=nominal,
                               max_cycles=max_steps)  # fmt: skip
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(robot.act(obs))
        done = terminated or truncated
    return env


def run_cooperative_estimate(
    scenario: int, true_alpha: float, nominal: float, switch: float | None, config: TaskConfig,
    max_steps: int | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The adaptive robot with a game human at ``true_alpha`` (told ``nominal``), and the fixed-true reference.

    Returns:
        ``estimates (T, 2)``, the adaptive run's ``trajectory`` and ``step_times``, the reference run (the robot
        plays the game at the true α, fixed) ``reference`` trajectory and ``reference_step_times``, and the
        full episode's ``episode_steps``.
    """
    adaptive = GNEExpert.paper("robot", config, adapt=True, estimator=EstimatorConfig(measurement_std=COOPERATIVE_STD))
    env = _episode(adaptive, _human(true_alpha, config, switch), scenario, nominal, config, max_steps)
    fixed = GNEExpert.paper("robot", config, alpha=true_alpha, beta=true_alpha)
    reference = _episode(fixed, _human(true_alpha, config, switch), scenario, nominal, config, max_steps)
    return {
        "scenario": scenario, "true_alpha": true_alpha, "nominal": nominal, "switch": switch,
        "estimates": np.asarray(adaptive.stats.estimates), "trajectory": env.core.trajectory("adaptive"),
        "step_times": np.asarray(adaptive.stats.step_times), "reference": reference.core.trajectory("true α fixed"),
        "reference_step_times": np.asarray(fixed.stats.step_times),
        "episode_steps": round(config.episode_length / config.dt),
    }  # fmt: skip


def effort_share(trajectory: Any) -> float:
    """The human's share of the two players' time-averaged acceleration norms."""
    norms = trajectory.acceleration_norms.mean(axis=0)
    return float(norms[0] / max(norms.sum(), 1e-12))


def halving_step(estimates: np.ndarray, start: int, level: float) -> int | None:
    """Steps after ``start`` until ``α̂ ≤ level`` first holds (``None``: never)."""
    below = np.flatnonzero(estimates[start:, 0] <= level)
    return int(below[0]) if below.size else None


def settling_step(estimates: np.ndarray, target: float, tolerance: float = 0.05) -> int | None:
    """The first step from which ``|α̂ − target| ≤ tolerance`` holds to the end (``None``: never)."""
    inside = np.abs(estimates[:, 0] - target) <= tolerance
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return int(outside[-1] + 1) if outside.size else 0


# ---------------------------------------------------------------------------------------------- tables
def _pct(entry: dict[str, float]) -> str:
    return f"{100 * entry['value']:.1f} [{100 * entry['low']:.1f}, {100 * entry['high']:.1f}]"


def scenario3_markdown(
    rows: Sequence[dict[str, Any]], conds: Sequence[Condition], finals: dict[str, float], runs: int, seed: int,
    confidence: float,
) -> str:  # fmt: skip
    """Fixed against adaptive per nominal α; ``finals`` maps a condition name to its mean final estimate."""
    head = ("nominal α = β", "robot", "success [%]", "drops", "mean max distance [m]", "mean effort [m/s²]",
            "final α̂ = β̂ (mean)", "CPU time per run [s]")  # fmt: skip
    lines = [f"### Scenario 3 with an adaptive robot ({runs} runs per cell, {100 * confidence:g} % intervals, "
             f"seed {seed})\n", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip
    for c in conds:
        mine = [r for r in rows if (r["alpha"], r["beta"], bool(r.get("adapt", False))) == (c.alpha, c.beta, c.adapt)]
        s = summarize(mine, confidence, seed)
        m = s["max_distance_error"]
        final = f"{finals[c.name]:.3f}" if c.adapt else "–"
        cells = (f"{c.alpha:g}", "adaptive" if c.adapt else "fixed", _pct(s["success"]), str(s["dropped"]["count"]),
                 f"{m['value']:.3f} [{m['low']:.3f}, {m['high']:.3f}]", f"{s['robot_effort']['value']:.3f}", final,
                 f"{s['cpu_time'] / s['runs']:.2f}")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def cooperative_markdown(results: Sequence[dict[str, Any]]) -> str:
    """The convergence, effort-share and cost table of the cooperative and switching runs."""
    head = ("scenario", "human", "true α", "told α", "α̂ at 1 s / 3 s / end", "follows",
            "human effort share, adaptive / true α fixed", "step time median, adaptive / fixed [ms]")  # fmt: skip
    lines = ["### A cooperative human, and one who switches\n", "| " + " | ".join(head) + " |",
             "|" + "---|" * len(head)]  # fmt: skip
    for r in results:
        est = r["estimates"]
        at = [f"{est[min(k, len(est) - 1), 0]:.3f}" for k in (10, 30, len(est) - 1)]
        if r["switch"] is None:
            settle = settling_step(est, r["true_alpha"])
            follows = "never" if settle is None else f"within 0.05 from {settle * 0.1:.1f} s on"
            human = "game"
        else:
            switch = round(r["switch"] * r["episode_steps"])
            half = halving_step(est, switch, r["true_alpha"] / 2)
            follows = "never" if half is None else f"α̂ ≤ {r['true_alpha'] / 2:g} {half * 0.1:.1f} s after the switch"
            human = f"game, then ignores all from {switch * 0.1:g} s"
        cells = (str(r["scenario"]), human, f"{r['true_alpha']:g}", f"{r['nominal']:g}", " / ".join(at), follows,
                 f"{effort_share(r['trajectory']):.3f} / {effort_share(r['reference']):.3f}",
                 f"{1e3 * np.median(r['step_times']):.2f} / "
                 f"{1e3 * np.median(r['reference_step_times']):.2f}")  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "α̂ is the estimate the robot plays with (α̂ = β̂); the step times include the estimator's "
        "sensitivity solve, and the human's own solve is not counted (it is the environment).",
    ]
    return "\n".join(lines) + "\n"


def estimate_figure(results: Sequence[dict[str, Any]], path: Path) -> None:
    """α̂ against time for every cooperative and switching run, with the true α dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    for r in results:
        est = r["estimates"][:, 0]
        label = f"scenario {r['scenario']}, true {r['true_alpha']:g}, told {r['nominal']:g}"
        label += "" if r["switch"] is None else f", switches at {r['switch']:g}·T_f"
        (line,) = ax.plot(0.1 * np.arange(len(est)), est, label=label)
        ax.axhline(r["true_alpha"], color=line.get_color(), linestyle="--", linewidth=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("estimated α = β")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def part(reproduction: Any) -> dict[str, float]:
    """The ``adaptive`` part of a :class:`experts.reproduction.reproduce.Reproduction`: runs, tables, figure."""
    cfg = reproduction.config
    conds = conditions(cfg.alphas, cfg.beta)
    jobs = scenario3_jobs(conds, cfg.runs, cfg.seed, cfg.task, cfg.max_steps)
    results, timing = reproduction.run(jobs, run_scenario3, "adaptive")
    rows = [run_row(results[job.key], cfg.task) for job in jobs]
    write_csv(reproduction.out / "adaptive_runs.csv", rows)
    finals: dict[str, list[float]] = {}
    for job in jobs:
        estimates = results[job.key].get("estimates")
        if estimates is not None and len(estimates):
            finals.setdefault(job.kwargs["condition"].name, []).append(float(estimates[-1, 0]))
    means = {name: float(np.mean(values)) for name, values in finals.items()}
    text = scenario3_markdown(rows, conds, means, cfg.runs, cfg.seed, cfg.confidence)
    study = cooperative_jobs(cfg.task, cfg.max_steps)
    studies, _ = reproduction.run(study, run_cooperative_estimate, "adaptive cooperative")
    ordered = [studies[job.key] for job in study]
    estimate_figure(ordered, reproduction.out / "adaptive_estimates.png")
    (reproduction.out / "adaptive.md").write_text(text + "\n" + cooperative_markdown(ordered))
    return timing
