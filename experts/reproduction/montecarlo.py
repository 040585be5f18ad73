"""Closed-loop episodes of the paper scenarios as runner jobs, and their Monte-Carlo summary with intervals.

An *episode task* is a module-level function of picklable arguments (:func:`run_scenario3`,
:func:`run_cooperative`), so :func:`experts.experiment.runner.run_jobs` can run it in parallel, store each finished
run at once and resume an interrupted study. Its result holds the trajectory, so every metric can be
recomputed from what was stored (:func:`run_row` does exactly that).

Seeds: run ``i`` of condition ``(α, β, noise)`` resets the environment with
``SeedSequence(seed, spawn_key=(round(α·10⁴), i))``. The seed depends on the α *value*, not its position in
``--alphas``, so reordering or extending the α list never changes a stored run; it does not depend on β or the
noise scale, so the β and noise studies see the same human noise draws as the main table (common random
numbers: their comparisons at one α are paired). Different α get independent draws, which is what the
Cochran–Armitage trend test assumes.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experts.experiment.runner import Job
from experts.experiment.stats import bootstrap_interval, sample_std, t_interval, wilson_interval
from experts.expert import OBSTACLE_FORMULATIONS, GNEExpert
from hrc_env import payload_carry_v0
from hrc_env.config import HUMAN, TaskConfig, check_range
from hrc_env.envs.robot import PayloadCarryRobotEnv
from hrc_env.humans import VirtualTargetHuman
from hrc_env.metrics import Trajectory, episode_metrics
from hrc_env.rollout import rollout_parallel

SOLVER_COUNTS = ("steps", "solves", "failures", "cold_restarts", "fallbacks", "unrecovered", "soft_steps",
                 "soft_violations", "deadline_hits")  # fmt: skip
"""Integer solver statistics of :class:`experts.expert_stats.ExpertStats` that add up across runs."""


def episode_config(base: TaskConfig | None = None) -> TaskConfig:
    """The reproduction's task configuration: penetration does not end a run, a drop does.

    The paper's "success" is "the payload never penetrates the obstacle during the run", so a run goes on
    after a penetration (its distance and effort metrics then cover the whole run, as the paper's do). A
    dropped payload ends the task physically, so a drop terminates the run and counts as a failure.
    """
    base = base if base is not None else TaskConfig()
    fields = {name: getattr(base, name) for name in base.__dataclass_fields__}
    return TaskConfig(**{**fields, "terminate_on_collision": False, "terminate_on_drop": True})


@dataclass(frozen=True)
class Condition:
    """One Monte-Carlo cell of scenario 3.

    Attributes:
        alpha: Band weight α in (0, 1).
        beta: Obstacle weight β in (0, 1).
        noise_scale: Human acceleration-noise std relative to the paper's ``a_max/5`` (0 is noise-free).
        obstacles: The expert's obstacle formulation, one of :data:`experts.expert.OBSTACLE_FORMULATIONS`
            (``"hard"``: the paper's).
        deadline: The expert's per-step wall-time budget [s] (``None``: none, the results depend only on the seed;
            with one they also depend on the machine's speed and load).
        adapt: The robot estimates the human's responsibility online (:mod:`experts.responsibility`), starting
            from the nominal ``alpha`` and ``beta``.
        anytime: Past the deadline, the expert answers with the plan of its iterate before replaying its previous plan
            (``GNEExpert(anytime=...)``); without a deadline it changes nothing.
    """

    alpha: float
    beta: float
    noise_scale: float = 1.0
    obstacles: str = "hard"
    deadline: float | None = None
    adapt: bool = False
    anytime: bool = True

    def __post_init__(self) -> None:
        check_range("alpha", self.alpha, 0.0, 1.0)
        check_range("beta", self.beta, 0.0, 1.0)
        if not np.isfinite(self.noise_scale) or self.noise_scale < 0:
            raise ValueError(f"noise_scale must be in [0, inf), got {self.noise_scale!r}")
        if self.obstacles not in OBSTACLE_FORMULATIONS:
            raise ValueError(f"obstacles must be one of {OBSTACLE_FORMULATIONS}, got {self.obstacles!r}")
        if self.deadline is not None:
            check_range("deadline", self.deadline, 0.0, 1.0)
        if not isinstance(self.anytime, bool):
            raise ValueError(f"anytime must be a bool (True or False), got {self.anytime!r}")

    @property
    def name(self) -> str:
        """A file-name-safe key, e.g. ``a0.05_b0.05_n1`` (``..._soft``, ``..._dl0.02`` for the other options)."""
        suffix = "" if self.obstacles == "hard" else f"_{self.obstacles}"
        suffix += "" if self.deadline is None else f"_dl{self.deadline:g}"
        suffix += "_adapt" if self.adapt else ""
        suffix += "" if self.anytime else "_replay"
        return f"a{self.alpha:g}_b{self.beta:g}_n{self.noise_scale:g}{suffix}"


def run_seed(base_seed: int, alpha: float, run: int) -> int:
    """The environment seed of run ``run`` at ``alpha`` (see the module docstring)."""
    if int(base_seed) != base_seed or base_seed < 0:
        raise ValueError(f"seed must be an integer in [0, inf), got {base_seed!r}")
    if int(run) != run or run < 0:
        raise ValueError(f"run must be an integer in [0, inf), got {run!r}")
    sequence = np.random.SeedSequence(int(base_seed), spawn_key=(round(alpha * 1e4), int(run)))
    return int(sequence.generate_state(1, np.uint32)[0])


def scenario3_jobs(
    conditions: Iterable[Condition], runs: int, seed: int, config: TaskConfig, max_steps: int | None = None
) -> list[Job]:
    """One :class:`~experts.experiment.runner.Job` of :func:`run_scenario3` per condition and run index."""
    if int(runs) != runs or runs < 1:
        raise ValueError(f"runs must be an integer in [1, inf), got {runs!r}")
    jobs = []
    for condition in dict.fromkeys(conditions):  # ordered and without duplicates
        for run in range(runs):
            episode_seed = run_seed(seed, condition.alpha, run)
            kwargs = {"condition": condition, "run": run, "seed": episode_seed, "config": config,
                      "max_steps": max_steps}  # fmt: skip
            jobs.append(Job(f"s3_{condition.name}_seed{seed}_r{run:05d}", kwargs))
    return jobs


def _solver(expert: GNEExpert) -> dict[str, float]:
    return {f"solver_{k}": float(v) for k, v in expert.stats.summary().items()}


def run_scenario3(
    condition: Condition, run: int, seed: int, config: TaskConfig, max_steps: int | None = None
) -> dict[str, Any]:
    """One scenario-3 episode: the virtual-target human with noise, the robot plays the game.

    Returns:
        ``condition``, ``run``, ``seed``, the ``trajectory``, the expert's ``solver`` summary, the wall time of
        every ``act()`` (``step_times`` [s]) and the episode ``wall_time`` and ``cpu_time`` (of this process,
        unaffected by other load on the machine) [s]. With a deadline the expert's first step is solved before
        the loop (:meth:`~experts.expert.GNEExpert.prime`), so ``step_times`` holds the steps after it.
    """
    start, cpu = time.perf_counter(), time.process_time()
    sigma = condition.noise_scale * config.a_max[HUMAN] / 5.0
    env = PayloadCarryRobotEnv(
        scenario=3, config=config, human=VirtualTargetHuman(noise_std=sigma),
        alpha=condition.alpha, beta=condition.beta, max_cycles=max_steps,
    )  # fmt: skip
    expert = GNEExpert(
        "robot", config=config, obstacles=condition.obstacles, deadline=condition.deadline, adapt=condition.adapt,
        anytime=condition.anytime,
    )  # fmt: skip
    obs, _ = env.reset(seed=seed)
    if condition.deadline is not None:
        expert.prime(obs)  # a real-time expert starts from a converged first plan, solved before the loop
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(expert.act(obs))
        done = terminated or truncated
    return {
        "condition": condition, "run": run, "seed": seed, "trajectory": env.core.trajectory(f"run {run}"),
        "solver": _solver(expert), "step_times": np.asarray(expert.stats.step_times),
        "estimates": np.asarray(expert.stats.estimates, dtype=float).reshape(-1, 2),
        "wall_time": time.perf_counter() - start, "cpu_time": time.process_time() - cpu,
    }  # fmt: skip


def run_cooperative(
    scenario: int, alpha: float, beta: float, config: TaskConfig, max_steps: int | None = None, obstacles: str = "hard"
) -> dict[str, Any]:
    """One scenario-1 or -2 episode: both players play the game (one shared solve per step).

    ``obstacles`` is the expert's obstacle formulation (:data:`experts.expert.OBSTACLE_FORMULATIONS`).
    """
    start = time.perf_counter()
    env = payload_carry_v0.parallel_env(scenario=scenario, config=config, alpha=alpha, beta=beta, max_cycles=max_steps)
    expert = GNEExpert("both", config=config, obstacles=obstacles, deadline=None)
    trajectory, _ = rollout_parallel(env, expert.policies(), seed=0, label=f"α = {alpha:g}")
    return {
        "scenario": scenario, "alpha": alpha, "beta": beta, "trajectory": trajectory,
        "solver": _solver(expert), "wall_time": time.perf_counter() - start,
    }  # fmt: skip


def trajectory_metrics(trajectory: Trajectory, config: TaskConfig) -> dict[str, float]:
    """Every per-run number of the reproduction, from the trajectory alone.

    :func:`hrc_env.metrics.episode_metrics` plus ``success`` (no penetration and no drop), ``kept`` (no drop),
    ``robot_effort_ms`` (time-averaged ``‖a_2‖²``, for the pooled per-step spread of the effort) and the
    distance error at the last state ``final_distance_error`` [m] and the deepest penetration of an obstacle
    ``penetration_depth`` (0 without one) [m].
    """
    metrics = episode_metrics(trajectory, config.goal_tolerance, config.drop_distance)
    norms = trajectory.acceleration_norms[:, 1]
    metrics["success"] = float(metrics["collision_free"] and not metrics["dropped"])
    metrics["kept"] = 1.0 - metrics["dropped"]
    metrics["robot_effort_ms"] = float((norms * norms).mean()) if norms.size else 0.0
    metrics["final_distance_error"] = float(abs(trajectory.distance_errors[-1]))
    clearances = trajectory.clearances
    metrics["penetration_depth"] = float(max(0.0, -clearances.min())) if clearances.size else 0.0
    return metrics


def run_row(result: dict[str, Any], config: TaskConfig) -> dict[str, Any]:
    """The CSV row of one stored scenario-3 result: identification, recomputed metrics, solver counts."""
    condition: Condition = result["condition"]
    row: dict[str, Any] = {"alpha": condition.alpha, "beta": condition.beta, "noise_scale": condition.noise_scale,
                           "run": result["run"], "seed": result["seed"]}  # fmt: skip
    row |= trajectory_metrics(result["trajectory"], config)
    row["obstacles"] = condition.obstacles
    row["adapt"] = condition.adapt
    # counts absent from results stored before they were recorded are 0 (those runs are hard, without deadline)
    row |= {k: result["solver"].get(k, 0.0) for k in (f"solver_{c}" for c in SOLVER_COUNTS)}
    row["solver_solve_time_median"] = result["solver"]["solver_solve_time_median"]
    for key in ("solver_step_time_median", "solver_step_time_p99", "solver_step_time_max"):  # absent in older results
        row[key] = result["solver"].get(key, float("nan"))
    row["wall_time"] = result["wall_time"]
    row["cpu_time"] = result.get("cpu_time", float("nan"))  # absent in results stored before it was recorded
    return row


def _mean(values: np.ndarray, confidence: float) -> dict[str, float]:
    low, high = t_interval(values, confidence)
    return {"value": float(values.mean()), "low": low, "high": high}


def _rate(flags: np.ndarray, confidence: float) -> dict[str, float]:
    low, high = wilson_interval(int(flags.sum()), flags.size, confidence)
    return {"value": float(flags.mean()), "low": low, "high": high, "count": int(flags.sum())}


def summarize(rows: Sequence[dict[str, Any]], confidence: float = 0.95, seed: int = 0) -> dict[str, Any]:
    """The paper's five metrics of one condition with intervals, plus drop and solver statistics.

    Rates get Wilson intervals, means t intervals, the standard deviation of the effort a seeded percentile
    bootstrap. ``effort_std_pooled`` is the spread of ``‖a_2(k)‖`` over all steps of all runs (no
    interval): the paper's "std effort" is close to its mean effort, which fits this per-step spread far
    better than the spread of per-run averages that its text defines.

    Args:
        rows: :func:`run_row` rows of one condition.
        confidence: Two-sided confidence level.
        seed: Seed of the bootstrap.
    """
    if not rows:
        raise ValueError("rows must hold at least one run")

    def column(name: str) -> np.ndarray:
        return np.array([float(r[name]) for r in rows])

    effort, steps = column("robot_effort"), column("steps")
    low, high = bootstrap_interval(effort, sample_std, confidence=confidence, seed=seed)
    pooled_mean = (effort * steps).sum() / steps.sum()
    pooled_ms = (column("robot_effort_ms") * steps).sum() / steps.sum()
    summary: dict[str, Any] = {
        "runs": len(rows),
        "success": _rate(column("success"), confidence),
        "collision_free": _rate(column("collision_free"), confidence),
        "kept": _rate(column("kept"), confidence),
        "dropped": _rate(column("dropped"), confidence),
        "mean_distance_error": _mean(column("mean_distance_error"), confidence),
        "max_distance_error": _mean(column("max_distance_error"), confidence),
        "robot_effort": _mean(effort, confidence),
        "robot_effort_std": {"value": float(sample_std(effort)), "low": low, "high": high},
        "effort_std_pooled": float(np.sqrt(max(pooled_ms - pooled_mean**2, 0.0))),
        "final_time": float(column("final_time").mean()),
        "wall_time": float(column("wall_time").sum()),
        "cpu_time": float(column("cpu_time").sum()),
    }
    counts: dict[str, float] = {c: int(column(f"solver_{c}").sum()) for c in SOLVER_COUNTS}
    counts["runs_with_fallback"] = int((column("solver_fallbacks") > 0).sum())
    counts["failure_rate"] = counts["failures"] / max(counts["solves"], 1)
    summary["solver"] = counts
    return summary


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write rows with the keys of the first row as header."""
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
