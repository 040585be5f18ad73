"""``hrc reproduce``: regenerate the paper's scenarios 1–3 and its Monte-Carlo table, with intervals and tests.

Parts (``--parts``, default ``1 2 3``; ``all`` adds the studies beyond the paper):

* ``1``, ``2``: both players play the game, one run per α; paper-style figure and a per-α table (scenario 2
  adds the α = 0.05 against α = 0.5 figure).
* ``3``: scenario 3 Monte Carlo, ``--runs`` per α; one CSV row per run with its seed, the paper's five
  metrics with 95 % intervals beside the paper's numbers, solver statistics, two figures.
* ``significance``: ``--significance-runs`` per α (the first ``--runs`` are the table's runs, reused) and the
  Cochran–Armitage trend test and Holm-corrected pairwise Fisher tests of the success rate.
* ``responsibility``: β fixed while α varies, and α fixed while β varies (``--fixed``).
* ``sensitivity``: the human noise std scaled by ``--noise-scales``.
* ``soft``: scenario 3 with the hard, the soft and the fallback obstacle formulations side by side
  (:mod:`experts.reproduction.formulations`), ``--runs`` per α and formulation.
* ``adaptive``: the robot that estimates the human's responsibility online (:mod:`experts.reproduction.adaptive`).

Every episode is a job of :func:`experts.experiment.runner.run_jobs` stored in ``<out>/store`` as soon as it
finishes, so an interrupted reproduction resumes where it stopped; ``manifest.json`` records the code version, the
settings and the wall time of each part.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from experts.experiment.runner import BACKENDS, Job, ResultStore, run_jobs
from experts.experiment.stats import cochran_armitage, pairwise_proportion_tests
from experts.experiment.version import code_version
from experts.expert import OBSTACLE_FORMULATIONS
from experts.reproduction import adaptive, figures, formulations
from experts.reproduction.montecarlo import (
    Condition,
    episode_config,
    run_cooperative,
    run_row,
    run_scenario3,
    scenario3_jobs,
    summarize,
    trajectory_metrics,
    write_csv,
)
from hrc_env.config import TaskConfig, check_range
from hrc_env.plotting import plot_runs

PARTS = ("1", "2", "3", "significance", "responsibility", "sensitivity", "soft", "adaptive")
"""The parts of a reproduction, in the order they run; ``"all"`` in :attr:`ReproduceConfig.parts` means all."""
Part = Literal["1", "2", "3", "significance", "responsibility", "sensitivity", "soft", "adaptive", "all"]
"""A part name of :data:`PARTS`, or ``"all"``."""
PAPER_ALPHAS = (0.05, 0.1, 0.3, 0.5)
PAPER_TABLE = {
    "success": (75.0, 73.0, 71.5, 59.5),
    "mean_distance_error": (0.049, 0.050, 0.061, 0.097),
    "max_distance_error": (0.122, 0.119, 0.195, 0.382),
    "robot_effort": (3.761, 3.766, 3.977, 4.072),
    "robot_effort_std": (3.72, 3.711, 3.86, 3.91),
}
"""The paper's Monte-Carlo table (scenario 3, 200 runs per α in ``PAPER_ALPHAS``), docs/formulation.md §4."""
AUTHORS_CODE = {"kept": (83.0, 83.0, 82.5, 80.0), "collision_free": (46.0, 44.0, 37.0, 29.5),
                "robot_effort": (3.73, 3.64, 3.39, 3.29)}  # fmt: skip
"""The authors' published per-run results (β = 0.05, 200 runs per α), docs/formulation.md §4."""


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of one reproduction (``hrc reproduce``), validated.

    Attributes:
        runs: Monte-Carlo runs per α of the scenario-3 table.
        alphas: Band weights α, each in (0, 1).
        beta: Obstacle weight β for every run; ``None`` means β = α (the paper).
        workers: Worker processes (``None``: one per core).
        out: Output folder; finished runs go to ``<out>/store``.
        seed: Base seed of every Monte-Carlo run.
        parts: Which parts to run, from :data:`PARTS` (``all``: every part), in that order.
        significance_runs: Runs per α of the significance study (≥ ``runs``).
        study_runs: Runs per condition of the responsibility and sensitivity studies.
        fixed: The weight held fixed in the responsibility study, in (0, 1).
        noise_scales: Noise std factors of the sensitivity study, each > 0.
        max_steps: Step budget per episode (``None``: the full 10 s).
        samples: Sample trajectories per α in the scenario-3 figure.
        confidence: Confidence level of every interval.
        backend: Runner backend, one of :data:`experts.experiment.runner.BACKENDS`.
        address: Address of an existing Ray cluster for ``backend="ray"`` (``None``: a local Ray).
        progress: Show progress bars.
    """

    runs: int = 200
    alphas: tuple[float, ...] = PAPER_ALPHAS
    beta: float | None = None
    workers: int | None = None
    out: str = "results/paper"
    seed: int = 0
    parts: tuple[Part, ...] = ("1", "2", "3")
    significance_runs: int = 1000
    study_runs: int = 200
    fixed: float = 0.05
    noise_scales: tuple[float, ...] = (0.5, 2.0)
    max_steps: int | None = None
    samples: int = 8
    confidence: float = 0.95
    backend: Literal["serial", "process", "ray"] = "process"
    address: str | None = None
    progress: bool = True
    task: TaskConfig = field(default_factory=episode_config)

    def __post_init__(self) -> None:
        for name in ("runs", "significance_runs", "study_runs", "samples"):
            _check_count(name, getattr(self, name))
        for name in ("workers", "max_steps"):
            if getattr(self, name) is not None:
                _check_count(name, getattr(self, name))
        if not self.alphas or len(set(self.alphas)) != len(self.alphas):
            raise ValueError(f"alphas must be distinct values in (0, 1), got {self.alphas!r}")
        for alpha in self.alphas:
            check_range("alphas", alpha, 0.0, 1.0)
        if self.beta is not None:
            check_range("beta", self.beta, 0.0, 1.0)
        check_range("fixed", self.fixed, 0.0, 1.0)
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be an integer in [0, inf), got {self.seed!r}")
        object.__setattr__(self, "parts", _parts(self.parts))
        if self.significance_runs < self.runs:
            raise ValueError(f"significance_runs must be in [runs={self.runs}, inf), got {self.significance_runs}")
        for scale in self.noise_scales:
            check_range("noise_scales", scale, 0.0, 1e3)
        check_range("confidence", self.confidence, 0.0, 1.0)
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")

    def condition(self, alpha: float, beta: float | None = None, noise_scale: float = 1.0) -> Condition:
        """The scenario-3 condition at ``alpha`` (β: the argument, else ``self.beta``, else α)."""
        beta = beta if beta is not None else (self.beta if self.beta is not None else alpha)
        return Condition(alpha, beta, noise_scale)


def _parts(parts: tuple[str, ...]) -> tuple[str, ...]:
    """The parts to run in :data:`PARTS` order (``all``: every part), validated."""
    if unknown := set(parts) - {*PARTS, "all"}:
        raise ValueError(f"parts must be drawn from {(*PARTS, 'all')}, got {sorted(unknown)}")
    if not parts:
        raise ValueError(f"parts must name at least one of {(*PARTS, 'all')}")
    return PARTS if "all" in parts else tuple(dict.fromkeys(parts))


def _check_count(name: str, value: Any) -> None:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} must be an integer in [1, inf), got {value!r}")


# ---------------------------------------------------------------------------------------------- running
class Reproduction:
    """Runs the parts of a :class:`ReproduceConfig` and writes their outputs."""

    def __init__(self, config: ReproduceConfig) -> None:
        self.config = config
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.store = ResultStore(self.out / "store")
        self.manifest: dict[str, Any] = {"config": _jsonable(asdict(config)), "code": code_version(), "parts": {}}
        previous = self.out / "manifest.json"
        if previous.exists():  # keep the record of parts run by earlier invocations into the same folder
            self.manifest["parts"] = json.loads(previous.read_text()).get("parts", {})

    def run(self, jobs: list[Job], task: Any, label: str) -> tuple[dict[str, Any], dict[str, float]]:
        """Run ``jobs`` (resuming) and time them: ``(results, {"wall_time", "computed", "total"})``."""
        cfg = self.config
        todo = sum(not self.store.done(job.key) for job in jobs)
        start = time.perf_counter()
        results = run_jobs(task, jobs, self.store, backend=cfg.backend, workers=cfg.workers, address=cfg.address,
                           progress=label if cfg.progress else False)  # fmt: skip
        timing = {"wall_time": time.perf_counter() - start, "computed": todo, "total": len(jobs)}
        return results, timing

    def scenario3(self, conditions: Sequence[Condition], runs: int, label: str) -> tuple[list[dict], dict[str, float]]:
        """Rows (recomputed from the stored trajectories) of ``runs`` per condition, and the timing."""
        cfg = self.config
        jobs = scenario3_jobs(conditions, runs, cfg.seed, cfg.task, cfg.max_steps)
        results, timing = self.run(jobs, run_scenario3, label)
        return [run_row(results[job.key], cfg.task) for job in jobs], timing

    def summaries(self, rows: list[dict], conditions: Sequence[Condition]) -> list[dict[str, Any]]:
        """One :func:`~experts.reproduction.montecarlo.summarize` per condition, in order."""
        out = []
        for condition in conditions:
            mine = [r for r in rows if Condition(r["alpha"], r["beta"], r["noise_scale"]) == condition]
            out.append(summarize(mine, self.config.confidence, self.config.seed))
        return out

    def part(self, name: str) -> None:
        """Run one part and record its timing in the manifest."""
        start = time.perf_counter()
        timing = getattr(self, f"part_{name}" if name[0].isalpha() else f"part_scenario{name}")()
        record: dict[str, Any] = {"wall_time": time.perf_counter() - start, **(timing or {})}
        if (first := self.full_computation(name)) is not None and first["computed"] > record.get("computed", 0):
            record["full_computation"] = first  # a resumed part keeps the timing of the run that computed it
        self.manifest["parts"][name] = {**record, "config": self.manifest["config"], "code": self.manifest["code"]}
        (self.out / "manifest.json").write_text(json.dumps(self.manifest, indent=2))

    def full_computation(self, name: str) -> dict[str, Any] | None:
        """The timing of the earlier invocation that computed part ``name``, if the manifest has one."""
        previous = self.manifest["parts"].get(name)
        if previous is None:
            return None
        keys = ("wall_time", "computed", "total")
        return previous.get("full_computation") or {k: previous.get(k, 0) for k in keys}

    # ------------------------------------------------------------------------------------------ parts
    def cooperative_jobs(self, scenario: int, obstacles: str = "hard") -> list[Job]:
        """One :func:`~experts.reproduction.montecarlo.run_cooperative` job per α (hard keys carry no suffix)."""
        cfg = self.config
        jobs = []
        for alpha in cfg.alphas:
            beta = cfg.beta if cfg.beta is not None else alpha
            kwargs = {"scenario": scenario, "alpha": alpha, "beta": beta, "config": cfg.task,
                      "max_steps": cfg.max_steps, "obstacles": obstacles}  # fmt: skip
            suffix = "" if obstacles == "hard" else f"_{obstacles}"
            jobs.append(Job(f"s{scenario}_a{alpha:g}_b{beta:g}_steps{cfg.max_steps}{suffix}", kwargs))
        return jobs

    def _cooperative(self, scenario: int) -> dict[str, float]:
        cfg = self.config
        jobs = self.cooperative_jobs(scenario)
        results, timing = self.run(jobs, run_cooperative, f"scenario {scenario}")
        runs = [results[job.key] for job in jobs]
        title = f"Scenario {scenario}: both players play the game" + (" (obstacle)" if scenario == 2 else "")
        plot_runs([r["trajectory"] for r in runs], title=title, path=self.out / f"scenario{scenario}.png")
        if scenario == 2 and {0.05, 0.5} <= set(cfg.alphas):
            pair = [r["trajectory"] for r in runs if r["alpha"] in (0.05, 0.5)]
            plot_runs(pair, title="Scenario 2: leader-follower (α = 0.05) vs normalized (α = 0.5)",
                      path=self.out / "scenario2_alpha0.05_vs_0.5.png")  # fmt: skip
        rows = [cooperative_row(r, cfg.task) for r in runs]
        write_csv(self.out / f"scenario{scenario}_table.csv", rows)
        (self.out / f"scenario{scenario}_table.md").write_text(cooperative_markdown(scenario, rows))
        return timing

    def part_scenario1(self) -> dict[str, float]:
        """Scenario 1 (no obstacle, both play the game)."""
        return self._cooperative(1)

    def part_scenario2(self) -> dict[str, float]:
        """Scenario 2 (one obstacle, both play the game)."""
        return self._cooperative(2)

    def part_scenario3(self) -> dict[str, float]:
        """Scenario 3 Monte Carlo: table, CSV, figures."""
        cfg = self.config
        conditions = [cfg.condition(a) for a in cfg.alphas]
        rows, timing = self.scenario3(conditions, cfg.runs, "scenario 3")
        summaries = self.summaries(rows, conditions)
        write_csv(self.out / "scenario3_runs.csv", rows)
        flat = [flatten(c, s) for c, s in zip(conditions, summaries, strict=True)]
        write_csv(self.out / "scenario3_summary.csv", flat)
        first = self.full_computation("3")
        shown = first if first is not None and first["computed"] > timing["computed"] else timing
        (self.out / "scenario3_table.md").write_text(scenario3_markdown(cfg, conditions, summaries, shown))
        nominal, _ = self.run(scenario3_jobs([cfg.condition(a, noise_scale=0.0) for a in cfg.alphas], 1, cfg.seed,
                                             cfg.task, cfg.max_steps), run_scenario3, "nominal")  # fmt: skip
        samples = {c.alpha: [self.store.load(j.key)["trajectory"] for j in
                             scenario3_jobs([c], min(cfg.samples, cfg.runs), cfg.seed, cfg.task, cfg.max_steps)]
                   for c in conditions}  # fmt: skip
        nominal_runs = {r["condition"].alpha: r["trajectory"] for r in nominal.values()}
        figures.scenario3_samples(samples, nominal_runs, self.out / "scenario3_samples.png")
        paper = PAPER_TABLE if tuple(cfg.alphas) == PAPER_ALPHAS else None
        figures.metrics_against_alpha(cfg.alphas, summaries, paper, self.out / "scenario3_metrics.png")
        return timing

    def part_significance(self) -> dict[str, float]:
        """The success-rate trend at ``significance_runs`` per α, and at the table's ``runs``."""
        cfg = self.config
        conditions = [cfg.condition(a) for a in cfg.alphas]
        rows, timing = self.scenario3(conditions, cfg.significance_runs, "significance")
        write_csv(self.out / "significance_runs.csv", rows)
        first = [r for r in rows if r["run"] < cfg.runs]
        text = significance_markdown(cfg, conditions, rows, first)
        (self.out / "significance.md").write_text(text)
        return timing

    def part_responsibility(self) -> dict[str, float]:
        """β fixed while α varies, and α fixed while β varies."""
        cfg = self.config
        lines = {
            f"β = {cfg.fixed:g} fixed, α varies": [Condition(a, cfg.fixed) for a in cfg.alphas],
            f"α = {cfg.fixed:g} fixed, β varies": [Condition(cfg.fixed, b) for b in cfg.alphas],
        }
        every = list(dict.fromkeys(c for line in lines.values() for c in line))
        rows, timing = self.scenario3(every, cfg.study_runs, "responsibility")
        write_csv(self.out / "responsibility_runs.csv", rows)
        text = study_markdown("Separate responsibility: band weight α and obstacle weight β", cfg, rows, lines)
        (self.out / "responsibility.md").write_text(text)
        return timing

    def part_sensitivity(self) -> dict[str, float]:
        """The noise std scaled by each ``noise_scales`` (and 1), β = α."""
        cfg = self.config
        scales = tuple(dict.fromkeys((*cfg.noise_scales, 1.0)))
        lines = {f"noise × {s:g}": [cfg.condition(a, noise_scale=s) for a in cfg.alphas] for s in sorted(scales)}
        every = [c for line in lines.values() for c in line]
        rows, timing = self.scenario3(every, cfg.study_runs, "sensitivity")
        write_csv(self.out / "sensitivity_runs.csv", rows)
        (self.out / "sensitivity.md").write_text(study_markdown("Sensitivity to the human noise", cfg, rows, lines))
        return timing

    def part_soft(self) -> dict[str, float]:
        """Hard, soft and fallback obstacle formulations side by side (paired at each α)."""
        cfg = self.config
        conditions = formulations.conditions(cfg.alphas, cfg.beta)
        rows, timing = self.scenario3(conditions, cfg.runs, "soft")
        write_csv(self.out / "soft_runs.csv", rows)
        cooperative = []
        for scenario in (1, 2):
            for obstacles in OBSTACLE_FORMULATIONS:
                jobs = self.cooperative_jobs(scenario, obstacles)
                results, _ = self.run(jobs, run_cooperative, f"scenario {scenario} {obstacles}")
                cooperative += [{"scenario": scenario, "obstacles": obstacles,
                                 **cooperative_row(results[job.key], cfg.task)} for job in jobs]  # fmt: skip
        write_csv(self.out / "soft_cooperative.csv", cooperative)
        text = formulations.markdown(rows, conditions, cfg.runs, cfg.confidence, cfg.seed)
        (self.out / "soft.md").write_text(text + "\n" + formulations.cooperative_markdown(cooperative))
        return timing

    def part_adaptive(self) -> dict[str, float]:
        """The adaptive robot in scenario 3 beside the fixed one, and against cooperative and switching humans."""
        return adaptive.part(self)


# ---------------------------------------------------------------------------------------------- tables
def cooperative_row(result: dict[str, Any], config: TaskConfig) -> dict[str, Any]:
    """The per-α row of scenarios 1 and 2, recomputed from the trajectory."""
    m = trajectory_metrics(result["trajectory"], config)
    keys = ("human_path_length", "robot_path_length", "human_effort", "robot_effort", "final_time", "reached_goal",
            "mean_distance_error", "max_distance_error", "final_distance_error", "min_clearance", "collision_free",
            "dropped")  # fmt: skip
    solver = {f"solver_{k}": result["solver"][f"solver_{k}"] for k in ("steps", "failures", "fallbacks", "unrecovered")}
    return {"alpha": result["alpha"], "beta": result["beta"], **{k: m[k] for k in keys}, **solver}


def cooperative_markdown(scenario: int, rows: list[dict[str, Any]]) -> str:
    """Markdown table of scenario 1 or 2."""
    head = ("α", "β", "path H [m]", "path R [m]", "effort H [m/s²]", "effort R [m/s²]", "final time [s]", "goal",
            "mean |Δd| [m]", "max |Δd| [m]", "final |Δd| [m]", "min clearance [m]", "solver fail/fallback")  # fmt: skip
    lines = [f"### Scenario {scenario}\n", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"{r['alpha']:g}", f"{r['beta']:g}", *(f"{r[k]:.2f}" for k in ("human_path_length",
                 "robot_path_length", "human_effort", "robot_effort", "final_time")),
                 "yes" if r["reached_goal"] else "no",
                 *(f"{r[k]:.3f}" for k in ("mean_distance_error", "max_distance_error", "final_distance_error",
                                           "min_clearance")),
                 f"{r['solver_failures']:.0f}/{r['solver_fallbacks']:.0f}"]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _cell(entry: dict[str, float], percent: bool = False, digits: int = 3) -> str:
    k, d = (100.0, 1) if percent else (1.0, digits)
    return f"{k * entry['value']:.{d}f} [{k * entry['low']:.{d}f}, {k * entry['high']:.{d}f}]"


ROWS = (
    ("success", "success [%] (no penetration, no drop)", True),
    ("collision_free", "no penetration [%]", True),
    ("kept", "payload kept [%]", True),
    ("mean_distance_error", "mean distance [m]", False),
    ("max_distance_error", "mean max distance [m]", False),
    ("robot_effort", "mean effort [m/s²]", False),
    ("robot_effort_std", "std effort over runs [m/s²]", False),
)


def scenario3_markdown(
    cfg: ReproduceConfig, conditions: Sequence[Condition], summaries: Sequence[dict], timing: dict[str, float]
) -> str:
    """The scenario-3 table: ours with intervals beside the paper's and the authors' code's numbers."""
    paper = tuple(cfg.alphas) == PAPER_ALPHAS
    head = ["metric", "source", *(f"α = {c.alpha:g} (β = {c.beta:g})" for c in conditions)]
    lines = [f"### Scenario 3: {cfg.runs} runs per α, {100 * cfg.confidence:g} % intervals, seed {cfg.seed}\n",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip
    for key, label, percent in ROWS:
        lines.append(f"| {label} | ours | " + " | ".join(_cell(s[key], percent) for s in summaries) + " |")
        if paper and key in PAPER_TABLE:
            lines.append("| | paper | " + " | ".join(f"{v:g}" for v in PAPER_TABLE[key]) + " |")
        if paper and key in AUTHORS_CODE:
            lines.append("| | authors' code (β = 0.05) | " + " | ".join(f"{v:g}" for v in AUTHORS_CODE[key]) + " |")
    pooled = " | ".join(f"{s['effort_std_pooled']:.3f}" for s in summaries)
    lines.append(f"| per-step std of ‖a_R‖ (pooled) [m/s²] | ours | {pooled} |")
    lines += ["", solver_markdown(conditions, summaries), "",
              f"Wall time: {timing['wall_time']:.0f} s for {timing['computed']} of {timing['total']} runs computed "
              f"now ({cfg.workers or 'all'} workers)."]  # fmt: skip
    return "\n".join(lines) + "\n"


def solver_markdown(conditions: Sequence[Condition], summaries: Sequence[dict]) -> str:
    """Solver failures and fallbacks per condition."""
    head = ("condition", "runs", "steps", "failed solves", "failure rate", "cold restarts", "fallbacks",
            "runs with a fallback", "unrecovered", "drops")  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c, s in zip(conditions, summaries, strict=True):
        v = s["solver"]
        cells = (c.name, s["runs"], v["steps"], v["failures"], f"{100 * v['failure_rate']:.1f} %", v["cold_restarts"],
                 v["fallbacks"], v["runs_with_fallback"], v["unrecovered"], s["dropped"]["count"])  # fmt: skip
        lines.append("| " + " | ".join(str(x) for x in cells) + " |")
    return "\n".join(lines)


def _trend(rows: list[dict], conditions: Sequence[Condition], key: str, score: str) -> str:
    counts = [sum(r[key] for r in rows if Condition(r["alpha"], r["beta"], r["noise_scale"]) == c) for c in conditions]
    totals = [sum(Condition(r["alpha"], r["beta"], r["noise_scale"]) == c for r in rows) for c in conditions]
    try:
        test = cochran_armitage([int(x) for x in counts], totals, [getattr(c, score) for c in conditions])
    except ValueError as error:
        return f"not testable ({error})"
    return f"z = {test.statistic:+.2f}, p = {test.p_value:.3g}, slope {100 * test.slope:+.1f} pp per unit {score}"


def significance_markdown(
    cfg: ReproduceConfig, conditions: Sequence[Condition], rows: list[dict], first: list[dict]
) -> str:
    """Cochran–Armitage trends and Holm-corrected pairwise Fisher tests of the rates."""
    n = cfg.significance_runs
    lines = [f"### Significance: {n} runs per α (seed {cfg.seed})\n", "| α | success | kept | no penetration |",
             "|---|---|---|---|"]  # fmt: skip
    for c, s in zip(conditions, summarize_by(rows, conditions, cfg), strict=True):
        lines.append(f"| {c.alpha:g} | {_cell(s['success'], True)} | {_cell(s['kept'], True)} | "
                     f"{_cell(s['collision_free'], True)} |")  # fmt: skip
    lines += ["", "Cochran–Armitage trend test (scores = α, two-sided):", ""]
    for key in ("success", "kept", "collision_free"):
        lines.append(f"- {key}, {n} runs: {_trend(rows, conditions, key, 'alpha')}")
        lines.append(f"- {key}, first {cfg.runs} runs: {_trend(first, conditions, key, 'alpha')}")
    small = [c for c in conditions if c.alpha <= 0.3]
    if len(small) >= 2:
        lines.append(f"- success, α ≤ 0.3 only, {n} runs: {_trend(rows, small, 'success', 'alpha')}")
    if tuple(cfg.alphas) == PAPER_ALPHAS:
        paper = [round(2 * v) for v in PAPER_TABLE["success"]]  # percent of 200 runs -> counts
        for label, k in (("all four α", 4), ("α ≤ 0.3", 3)):
            test = cochran_armitage(paper[:k], [200] * k, PAPER_ALPHAS[:k])
            lines.append(f"- the paper's own counts {paper[:k]}/200, {label}: z = {test.statistic:+.2f}, "
                         f"p = {test.p_value:.3g}")  # fmt: skip
    lines += ["", f"Pairwise Fisher exact tests of the success rate, Holm-adjusted, {n} runs:", "",
              "| pair | difference [pp] | p | p (Holm) |", "|---|---|---|---|"]  # fmt: skip
    counts = [int(sum(r["success"] for r in rows if r["alpha"] == c.alpha)) for c in conditions]
    totals = [sum(r["alpha"] == c.alpha for r in rows) for c in conditions]
    for t in pairwise_proportion_tests(counts, totals):
        lines.append(f"| α {conditions[t.first].alpha:g} vs {conditions[t.second].alpha:g} | "
                     f"{100 * t.difference:+.1f} | {t.p_value:.3g} | {t.p_adjusted:.3g} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def summarize_by(rows: list[dict], conditions: Sequence[Condition], cfg: ReproduceConfig) -> list[dict[str, Any]]:
    """One summary per condition."""
    return [summarize([r for r in rows if Condition(r["alpha"], r["beta"], r["noise_scale"]) == c],
                      cfg.confidence, cfg.seed) for c in conditions]  # fmt: skip


def study_markdown(title: str, cfg: ReproduceConfig, rows: list[dict], lines_of: dict[str, list[Condition]]) -> str:
    """One table per line of conditions, with the success trend along the line."""
    out = [f"### {title} ({cfg.study_runs} runs per condition, seed {cfg.seed})\n"]
    for name, conditions in lines_of.items():
        varying = "beta" if len({c.alpha for c in conditions}) == 1 else "alpha"
        out += [f"#### {name}\n", "| α | β | noise × | success [%] | kept [%] | no penetration [%] | mean distance [m] "
                "| mean max distance [m] | mean effort [m/s²] | failed solves |", "|" + "---|" * 10]  # fmt: skip
        for c, s in zip(conditions, summarize_by(rows, conditions, cfg), strict=True):
            cells = [f"{c.alpha:g}", f"{c.beta:g}", f"{c.noise_scale:g}", _cell(s["success"], True),
                     _cell(s["kept"], True), _cell(s["collision_free"], True), _cell(s["mean_distance_error"]),
                     _cell(s["max_distance_error"]), _cell(s["robot_effort"]),
                     f"{100 * s['solver']['failure_rate']:.1f} %"]  # fmt: skip
            out.append("| " + " | ".join(cells) + " |")
        out += ["", f"Success trend along {varying}: {_trend(rows, conditions, 'success', varying)}", ""]
    return "\n".join(out)


def flatten(condition: Condition, summary: dict[str, Any]) -> dict[str, Any]:
    """A summary as one flat CSV row."""
    row: dict[str, Any] = asdict(condition)
    for key, value in summary.items():
        if isinstance(value, dict):
            row |= {f"{key}_{k}" if k != "value" else key: v for k, v in value.items()}
        else:
            row[key] = value
    return row


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value if isinstance(value, (int, float, str, bool, type(None))) else repr(value)


# ---------------------------------------------------------------------------------------------- CLI
def reproduce(config: ReproduceConfig) -> dict[str, Any]:
    """Run the parts of ``config`` in order; returns the manifest (also written to ``<out>/manifest.json``)."""
    reproduction = Reproduction(config)
    for part in config.parts:
        reproduction.part(part)
        print(f"part {part}: {reproduction.manifest['parts'][part]['wall_time']:.1f} s -> {config.out}")
    return reproduction.manifest
