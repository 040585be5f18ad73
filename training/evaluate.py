"""``hrc evaluate``: closed-loop evaluation of learned policies side by side with the expert, on the same seeds.

Every controller (the expert and each policy) drives the robot of ``hrc_env/PayloadCarry-v0`` on the same
held-out episodes: a seed range that must not overlap the seeds a policy was trained on (checked against its
metadata, and stated in the output). The table reports, per controller: the success rate (the payload is
neither dropped nor driven into an obstacle) with its 95 % Wilson interval, the collision, drop and
goal-reached rates, the mean and max distance error, the robot effort and the time per action (the policy's
forward pass through its numpy ``act``, or the expert's solve).

``--safety-filter`` also runs every controller (the expert included) through
:class:`experts.safety.SafetyFilter`, under the name ``NAME+filter``: a different controller, reported next to the
unfiltered one.

``--baseline`` adds :class:`experts.baselines.FormationRobot` (keeps the payload length, knows nothing about
obstacles): the control that shows what the filter does on its own.

``--scenario3`` also runs the paper's scenario-3 Monte-Carlo table (``docs/formulation.md`` §4: the noisy
virtual-target human, one row per α) with each policy in place of the expert.

Episodes run through :func:`experts.experiment.runner.run_jobs`: parallel, resumable (one file per shard in the output
directory), and the same whatever the worker count.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from experts.baselines import FormationRobot
from experts.experiment.runner import Job, ResultStore, RunnerConfig, run_jobs
from experts.experiment.stats import mcnemar_exact, wilson_interval
from experts.experiment.version import machine_label, source_digest
from experts.safety import SafetyFilter, SafetyFilterConfig
from hrc_env.config import check_range
from training.dataset import shared_runner
from training.episodes import REPLAYED, EpisodeDistribution
from training.outcomes import has_final_state, outcome_counts, outcome_markdown

EXPERT = "expert"
BASELINE = "formation"
"""The controller string of :class:`experts.baselines.FormationRobot`, the non-game baseline (``--baseline``)."""
DEFAULT_EVAL_SEED = 1_000_000
"""First seed of the default held-out range (training data uses small seeds; DAgger uses 5·10⁶ and up)."""

SCENARIO3_ALPHAS = (0.05, 0.1, 0.3, 0.5)


@dataclass(frozen=True)
class EvaluateConfig:
    """What ``hrc evaluate`` runs: the controllers, the held-out seeds and the optional scenario-3 table.

    The expert always runs; every controller drives the robot on the same episodes.
    """

    policy: tuple[str, ...] = ()
    """Policies as ``[NAME=]PATH`` (a ``.pt`` checkpoint or a ``.ts``/``.npz``/``.onnx`` export)."""
    obstacle_margin: tuple[float, ...] = ()
    """Run every ``.pt`` policy once per obstacle margin δ [m] in this list, each in [0, 1] (empty: the
    checkpoint's own)."""
    teacher_margin: tuple[float, ...] = ()
    """Also run the expert with each of these obstacle margins [m] next to it."""
    teacher_obstacles: tuple[str, ...] = ()
    """Also run the expert with each of these obstacle formulations (``soft``, ``fallback``), as ``expert@NAME``."""
    safety_filter: bool = False
    """Also run every controller behind the safety filter, reported as ``NAME+filter``."""
    baseline: bool = False
    """Also run the non-game :class:`~experts.baselines.FormationRobot` baseline."""
    episodes: int = 100
    """Held-out episodes per controller, in [1, 10⁷]."""
    seed: int = DEFAULT_EVAL_SEED
    """First held-out seed, in [0, inf); it must not overlap a policy's training seeds."""
    out: str = "results/evaluate"
    """Output folder: ``summary.json``, ``summary.md``, ``episodes.csv`` and the resumable job store."""
    scenario3: bool = False
    """Also run the paper's scenario-3 Monte-Carlo table with every controller."""
    scenario3_runs: int = 200
    """Runs per α of the scenario-3 table, in [1, 10⁶]."""
    scenario3_seed: int = 2_000_000
    """First seed of the scenario-3 runs, in [0, inf)."""
    scenario3_beta: float | None = None
    """β of the scenario-3 runs in (0, 1); ``None`` means β = α."""

    def __post_init__(self) -> None:
        for name, low, high in (("episodes", 1, 10**7), ("scenario3_runs", 1, 10**6), ("seed", 0, 2**62),
                                ("scenario3_seed", 0, 2**62)):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        for value in self.obstacle_margin:
            check_range("obstacle_margin", value, 0.0, 1.0, closed=True)
        for value in self.teacher_margin:
            check_range("teacher_margin", value, 0.0, 1.0, closed=True)
        for value in self.teacher_obstacles:
            if value not in ("soft", "fallback"):
                raise ValueError(f"teacher_obstacles must be drawn from ('soft', 'fallback'), got {value!r}")
        if self.scenario3_beta is not None:
            check_range("scenario3_beta", self.scenario3_beta, 0.0, 1.0)
        for item in self.policy:
            name, sep, path = item.partition("=")
            if sep and not name:
                raise ValueError(f"policy: expected [NAME=]PATH, got {item!r}")
            if not Path(path if sep else item).is_file():
                raise FileNotFoundError(f"policy: no file at {path if sep else item}")

    @property
    def seeds(self) -> range:
        """The held-out seeds."""
        return range(self.seed, self.seed + self.episodes)


@lru_cache(maxsize=16)
def _controller(path: str, margin: float | None = None) -> Any:
    """The deployed policy of ``path`` (with obstacle margin ``margin``), loaded once per process, one thread."""
    import torch

    from training.deploy import load_controller

    torch.set_num_threads(1)
    return load_controller(path, obstacle_margin=margin)


def expert_controller(margin: float) -> str:
    """The controller string of the expert with obstacle margin ``margin`` [m], whatever the distribution's."""
    return f"{EXPERT}:{float(margin)!r}"


def _expert_margin(controller: str) -> float | None:
    """The obstacle margin of an expert controller string, ``None`` for a policy path."""
    if controller == EXPERT or controller.startswith(EXPERT + "@"):
        return 0.0
    if controller.startswith(EXPERT + ":"):
        return float(controller.partition(":")[2])
    return None


def evaluate_shard(
    controller: str,
    distribution: EpisodeDistribution,
    seeds: range,
    margin: float | None = None,
    safety: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Per-episode rows of one controller on ``seeds``.

    ``controller`` is ``"expert"`` (the distribution's expert), ``"expert:δ"`` (the expert with obstacle margin
    δ, e.g. a margined teacher), ``"expert@soft"`` / ``"expert@fallback"`` (the expert with that obstacle
    formulation, :class:`experts.expert.GNEExpert` ``obstacles``), ``"formation"`` (the non-game baseline) or a
    policy path (run with obstacle margin ``margin``); ``safety`` holds :class:`~experts.safety.SafetyFilterConfig`
    fields to filter its actions with.
    """
    teacher = _expert_margin(controller)
    if controller.startswith(EXPERT + "@"):  # the distribution's expert with another obstacle formulation
        distribution = dataclasses.replace(distribution, expert_obstacles=controller.partition("@")[2])
    elif teacher is not None and controller != EXPERT:
        distribution = dataclasses.replace(distribution, expert_margin=teacher)
    runner = shared_runner(distribution)
    if teacher is not None:
        robot = None
    elif controller == BASELINE:
        robot = FormationRobot(distribution.config)
    else:
        robot = _controller(controller, margin)
    shield = None if safety is None else SafetyFilter(None, SafetyFilterConfig(**safety), distribution.config)
    rows = []
    for seed in seeds:
        spec = distribution.draw(seed)
        record = runner.run(spec, robot, label=False, safety=shield)
        rows.append(
            {
                "seed": seed,
                "human": spec.human,
                "alpha": spec.alpha,
                "beta": spec.beta,
                "n_obstacles": spec.scenario.n_obstacles,
                **record.metrics,
                "act_time_sum": float(record.act_time.sum()),
                "act_time_max": float(record.act_time.max()),
                "fallback_steps": int(np.isin(record.solver_status, REPLAYED).sum()) if robot is None else 0,
                "filter_projected": shield.stats.projected if shield else 0,
                "filter_infeasible": shield.stats.infeasible if shield else 0,
            }
        )
    return rows


def check_held_out(meta: dict[str, Any], seeds: range, where: str) -> None:
    """Raise ``ValueError`` if ``seeds`` overlaps a training seed range of a policy's metadata."""
    for start, stop in meta.get("train_seeds", []):
        if seeds.start < stop and start < seeds.stop:
            raise ValueError(
                f"{where}: evaluation seeds [{seeds.start}, {seeds.stop}) overlap its training seeds "
                f"[{start}, {stop}); choose a disjoint --seed"
            )


def run_controllers(
    controllers: dict[str, str],
    distribution: EpisodeDistribution,
    seeds: range,
    store_dir: str | Path,
    *,
    episodes_per_shard: int = 10,
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    tag: str = "eval",
    margins: dict[str, float] | None = None,
    safety: dict[str, dict[str, Any]] | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """Per-episode rows of every controller (name → ``"expert"`` or a policy path) on the same ``seeds``.

    ``margins`` maps controller names to the obstacle margin their policy runs with (default: its own),
    ``safety`` names to the safety-filter settings their actions are filtered with (default: none).
    """
    margins, safety = margins or {}, safety or {}
    for name, path in controllers.items():
        if _expert_margin(path) is None and path != BASELINE:
            from training.deploy import load_controller

            check_held_out(
                load_controller(path, obstacle_margin=margins.get(name)).meta, seeds, f"policy {name!r} ({path})"
            )
    blocks = [seeds[i : i + episodes_per_shard] for i in range(0, len(seeds), episodes_per_shard)]
    keys = {
        name: f"{tag}_{_slug(name)}_{_fingerprint(path, distribution, margins.get(name), safety.get(name))}"
        for name, path in controllers.items()
    }
    jobs = [
        Job(
            f"{keys[name]}_{b:05d}",
            {
                "controller": path,
                "distribution": distribution,
                "seeds": block,
                "margin": margins.get(name),
                "safety": safety.get(name),
            },
        )
        for name, path in controllers.items()
        for b, block in enumerate(blocks)
    ]
    results = run_jobs(
        evaluate_shard,
        jobs,
        ResultStore(store_dir),
        backend=backend,
        workers=workers,
        address=address,
        progress=f"closed-loop {tag}" if progress else False,
    )
    return {name: [row for b in range(len(blocks)) for row in results[f"{keys[name]}_{b:05d}"]] for name in controllers}


def _fingerprint(
    controller: str, distribution: EpisodeDistribution, margin: float | None, safety: dict[str, Any] | None = None
) -> str:
    """8 hex digits of what a stored shard depends on, so a store is never reused for another setting.

    That is the controller string *and the bytes of its checkpoint* (a policy retrained into the same path is
    another controller), the episode distribution, the margin, the filter settings and the sources of the
    packages (a store written by other code is not resumed).
    """
    path = Path(controller)
    content = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    parts: list[Any] = [controller, distribution.to_dict(), margin, safety, content, source_digest(ROLLOUT_SOURCES)]
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


ROLLOUT_SOURCES = (
    "hrc_env",
    "experts",
    "training/__init__.py",
    "training/pretrained",
    "training/episodes.py",
    "training/dataset.py",
    "training/architecture.py",
    "training/policy.py",
    "training/set_policy.py",
    "training/deploy",
    "training/evaluate.py",
    "training/outcomes.py",
)
"""The sources an evaluated episode runs through (packages or files, for
:func:`experts.experiment.version.source_digest`); the training code (BC, DAgger, data loading) is left
out, so editing it does not make every stored episode (the expert's included) be recomputed."""


def _slug(name: str) -> str:
    """A controller name as it appears in a job key (``+`` and ``@`` are not safe in every file system tool)."""
    return name.replace("+", "_plus_").replace("@", "_at_")


def summarize(rows: list[dict[str, Any]]) -> dict[str, float]:
    """The table row of one controller."""
    n = len(rows)
    success = int(sum(r["success"] for r in rows))
    low, high = wilson_interval(success, n)
    col = {key: np.array([r[key] for r in rows], dtype=float) for key in rows[0] if not isinstance(rows[0][key], str)}
    steps = col["steps"].sum()
    return {
        "episodes": n,
        "success": success / n,
        "success_low": low,
        "success_high": high,
        "collision": float(col["collided"].mean()),
        "drop": float(col["dropped"].mean()),
        "reached_goal": float(col["reached_goal"].mean()),
        "mean_distance_error": float(col["mean_distance_error"].mean()),
        "mean_max_distance_error": float(col["max_distance_error"].mean()),
        "max_distance_error": float(col["max_distance_error"].max()),
        "robot_effort": float(col["robot_effort"].mean()),
        "robot_effort_std": float(col["robot_effort"].std()),
        "time_per_action": float(col["act_time_sum"].sum() / steps) if steps else math.nan,
        "time_per_action_max": float(col["act_time_max"].max()),
    }


def markdown_table(summary: dict[str, dict[str, float]]) -> str:
    """The main evaluation table (one row per controller)."""
    lines = [
        "| controller | episodes | success [%] (95 % CI) | collision [%] | drop [%] | goal reached [%] | "
        "mean dist. err. [m] | mean max dist. err. [m] | max dist. err. [m] | robot effort [m/s²] | time/action [µs] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        lines.append(
            f"| {name} | {s['episodes']} | {100 * s['success']:.1f} ({100 * s['success_low']:.1f}–"
            f"{100 * s['success_high']:.1f}) | {100 * s['collision']:.1f} | {100 * s['drop']:.1f} | "
            f"{100 * s['reached_goal']:.1f} | {s['mean_distance_error']:.4f} | {s['mean_max_distance_error']:.4f} | "
            f"{s['max_distance_error']:.3f} | {s['robot_effort']:.3f} | {1e6 * s['time_per_action']:.1f} |"
        )
    return "\n".join(lines)


def scenario3_table(summary: dict[tuple[str, float], dict[str, float]]) -> str:
    """Scenario 3's Monte-Carlo table in the paper's form, one row per (controller, α).

    Success is the paper's (collision-free); the drop column is there because a run that drops the payload
    early ends before it can reach the obstacle and so counts as collision-free.
    """
    lines = [
        "| controller | α | runs | success [%] (95 % CI) | drop [%] | mean dist. err. [m] | mean max dist. err. [m] | "
        "mean robot effort [m/s²] | std robot effort [m/s²] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (name, alpha), s in summary.items():
        lines.append(
            f"| {name} | {alpha:g} | {s['episodes']} | {100 * s['collision_free']:.1f} ({100 * s['cf_low']:.1f}–"
            f"{100 * s['cf_high']:.1f}) | {100 * s['drop']:.1f} | {s['mean_distance_error']:.3f} | "
            f"{s['mean_max_distance_error']:.3f} | "
            f"{s['robot_effort']:.3f} | {s['robot_effort_std']:.3f} |"
        )
    return "\n".join(lines)


def run_scenario3(
    controllers: dict[str, str],
    runs: int,
    seed: int,
    out: Path,
    *,
    beta: float | None,
    expert_margin: float = 0.0,
    margins: dict[str, float] | None = None,
    safety: dict[str, dict[str, Any]] | None = None,
    **backend: Any,
) -> dict[tuple[str, float], dict[str, float]]:
    """Scenario 3 (paper obstacle, noisy virtual-target human) for every α of the paper; success = collision-free.

    ``expert_margin`` is the ``"expert"`` controller's obstacle margin, ``margins`` the policies' and ``safety``
    the filters (as in :func:`run_controllers`).
    """
    summary = {}
    for alpha in SCENARIO3_ALPHAS:
        distribution = EpisodeDistribution(
            paper_scenario=3,
            alpha_set=(alpha,),
            beta_set=(beta,) if beta else (),
            humans=(("virtual_target", 1.0),),
            expert_margin=expert_margin,
        )
        rows = run_controllers(
            controllers,
            distribution,
            range(seed, seed + runs),
            out / "jobs",
            tag=f"s3a{alpha:g}",
            margins=margins,
            safety=safety,
            **backend,
        )
        for name, r in rows.items():
            s = summarize(r)
            free = int(sum(row["collision_free"] for row in r))
            s["collision_free"] = free / len(r)
            s["cf_low"], s["cf_high"] = wilson_interval(free, len(r))
            summary[(name, alpha)] = s
    return summary


def _write_rows(path: Path, rows: dict[str, list[dict[str, Any]]]) -> None:
    flat = [{"controller": name, **row} for name, r in rows.items() for row in r]
    with open(path, "w", newline="") as handle:
        # the union of the columns: rows stored by an older version may lack the newer ones
        fields = list(dict.fromkeys(key for row in flat for key in row))
        writer = csv.DictWriter(handle, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(flat)


def _parse_policies(items: tuple[str, ...]) -> dict[str, str]:
    controllers = {EXPERT: EXPERT}
    for i, item in enumerate(items):
        name, sep, path = item.partition("=")
        name, path = (name, path) if sep else (f"policy{i}" if len(items) > 1 else "policy", item)
        controllers[name] = str(Path(path).resolve())
    return controllers


def _with_margins(controllers: dict[str, str], values: tuple[float, ...]) -> tuple[dict[str, str], dict[str, float]]:
    """Every policy once per obstacle margin in ``values`` (named ``NAME_mδ``); no values: as given."""
    if not values:
        return controllers, {}
    out, margins = {EXPERT: EXPERT}, {}
    for name, path in controllers.items():
        if path == EXPERT:
            continue
        if Path(path).suffix != ".pt":
            raise ValueError(
                f"obstacle_margin needs .pt checkpoints (a TorchScript export has its margin built in): {path}"
            )
        for value in values:
            out[f"{name}_m{value:g}"] = path
            margins[f"{name}_m{value:g}"] = float(value)
    return out, margins


def paired_with_expert(
    rows: list[dict[str, Any]], expert_rows: list[dict[str, Any]]
) -> dict[str, dict[str, float | int]]:
    """Exact McNemar tests of a controller against the expert on the seeds both ran (success, goal reached).

    Returns:
        ``{"success" | "reached_goal": {"only_it", "only_expert", "p_value", "episodes"}}``.
    """
    mine = {int(r["seed"]): r for r in rows}
    theirs = {int(r["seed"]): r for r in expert_rows}
    seeds = sorted(mine.keys() & theirs.keys())
    out: dict[str, dict[str, float | int]] = {}
    for key in ("success", "reached_goal"):
        test = mcnemar_exact([bool(mine[s][key]) for s in seeds], [bool(theirs[s][key]) for s in seeds])
        out[key] = {
            "only_it": test.only_first,
            "only_expert": test.only_second,
            "p_value": test.p_value,
            "episodes": len(seeds),
        }
    return out


def _with_filter(controllers: dict[str, str], shield: SafetyFilterConfig | None) -> dict[str, dict[str, Any]]:
    """Add ``NAME+filter`` for every controller when there is a filter; its filter settings by name."""
    if shield is None:
        return {}
    settings = shield.to_dict()
    for name in list(controllers):
        controllers[f"{name}+filter"] = controllers[name]
    return {f"{name}+filter": settings for name in controllers if not name.endswith("+filter")}


def evaluate(
    config: EvaluateConfig,
    distribution: EpisodeDistribution,
    shield: SafetyFilterConfig | None = None,
    runner: RunnerConfig | None = None,
) -> dict[str, Any]:
    """Run ``hrc evaluate``: every controller on the same held-out episodes, tables, paired tests.

    Args:
        config: The controllers and seeds.
        distribution: The held-out episodes.
        shield: The safety filter of the ``+filter`` controllers (used when ``config.safety_filter``;
            ``None``: the defaults).
        runner: Where the episodes run.

    Returns:
        The summary (also written to ``<out>/summary.json``, with ``summary.md`` and ``episodes.csv``).
    """
    runner = runner or RunnerConfig()
    out = Path(config.out)
    controllers, margins = _with_margins(_parse_policies(config.policy), config.obstacle_margin)
    for value in config.teacher_margin:
        controllers[f"{EXPERT}_m{value!r}"] = expert_controller(value)
    for formulation in config.teacher_obstacles:
        controllers[f"{EXPERT}@{formulation}"] = f"{EXPERT}@{formulation}"
    if config.baseline:
        controllers[BASELINE] = BASELINE
    safety = _with_filter(controllers, (shield or SafetyFilterConfig()) if config.safety_filter else None)
    margins.update({name: margins[name[: -len("+filter")]] for name in safety if name[: -len("+filter")] in margins})
    backend = runner.kwargs()
    seeds = config.seeds
    out.mkdir(parents=True, exist_ok=True)
    rows = run_controllers(controllers, distribution, seeds, out / "jobs", margins=margins, safety=safety, **backend)
    _write_rows(out / "episodes.csv", rows)
    summary = {name: summarize(r) for name, r in rows.items()}
    # time/action depends on the CPU (and so does, in the last bits, every closed loop): name where it ran
    machine = "the Ray cluster's workers" if runner.backend == "ray" else machine_label()
    text = f"Held-out seeds {seeds.start}..{seeds.stop - 1} ({len(seeds)} episodes per controller), on {machine}.\n\n"
    text += markdown_table(summary) + "\n"
    paired = {name: paired_with_expert(rows[name], rows[EXPERT]) for name in summary if name != EXPERT}
    text += _comparison(summary, paired)
    result: dict[str, Any] = {
        "seeds": [seeds.start, seeds.stop],
        "distribution": distribution.to_dict(),
        "summary": summary,
        "paired_with_expert": paired,
        "machine": machine,
    }
    if all(has_final_state(r) for r in rows.values()):  # rows of an older job store may lack the final state
        text += "\n\nHow the episodes ended, by human model (`training.outcomes`):\n\n" + outcome_markdown(rows)
        result["outcomes"] = {name: outcome_counts(r, "human") for name, r in rows.items()}
    if config.scenario3:
        s3 = run_scenario3(
            controllers, config.scenario3_runs, config.scenario3_seed, out, beta=config.scenario3_beta,
            expert_margin=distribution.expert_margin, margins=margins, safety=safety, **backend,
        )  # fmt: skip
        last = config.scenario3_seed + config.scenario3_runs - 1
        text += f"\n\nScenario 3 (seeds {config.scenario3_seed}..{last}):\n\n" + scenario3_table(s3) + "\n"
        result["scenario3"] = [{"controller": n, "alpha": a, **s} for (n, a), s in s3.items()]
    (out / "summary.json").write_text(json.dumps(result, indent=2, default=str))
    (out / "summary.md").write_text(text + "\n")
    print(text)
    return result


def _comparison(summary: dict[str, dict[str, float]], paired: dict[str, dict[str, dict[str, Any]]]) -> str:
    """One sentence per controller against the expert: ratios and the paired tests."""
    expert, text = summary[EXPERT], ""
    for name, s in summary.items():
        if name == EXPERT:
            continue
        ratio = s["success"] / expert["success"] if expert["success"] > 0 else math.nan
        goal = s["reached_goal"] / expert["reached_goal"] if expert["reached_goal"] > 0 else math.nan
        err = s["mean_distance_error"] / expert["mean_distance_error"]
        speed = expert["time_per_action"] / s["time_per_action"]
        ps, pg = paired[name]["success"], paired[name]["reached_goal"]
        text += (
            f"\n{name}: success {100 * ratio:.1f} % of the expert's (only it / only the expert "
            f"{ps['only_it']} / {ps['only_expert']}, p = {ps['p_value']:.3f}); goal reached {100 * goal:.1f} % "
            f"({pg['only_it']} / {pg['only_expert']}, p = {pg['p_value']:.3f}); mean distance error "
            f"{err:.2f}× the expert's; {speed:.0f}× faster per action."
        )
    return text + "\n(p: exact McNemar test on the same episodes.)"
