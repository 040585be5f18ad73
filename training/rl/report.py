"""The RL table: an evaluation's controllers grouped by method, each seed one controller.

``hrc evaluate --policy ppo_s0=... ppo_s1=... --out DIR`` writes ``DIR/summary.json``; :func:`method_rows` groups
its controllers ``<method>_s<seed>`` by method and reports, per method, the mean over seeds with the range of the
seeds (the interval a three-seed study can honestly give), and :func:`markdown` renders them. Controllers without
a seed suffix (the expert, the cloned networks) are rows of their own.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

SEED_SUFFIX = re.compile(r"^(?P<method>.+)_s(?P<seed>\d+)(?P<variant>\+filter)?$")
"""A controller named ``<method>_s<seed>``, or ``<method>_s<seed>+filter`` (of method ``<method>+filter``)."""

COLUMNS = (
    ("success", "success [%]", 100.0, 1),
    ("reached_goal", "goal [%]", 100.0, 1),
    ("mean_distance_error", "mean distance error [m]", 1.0, 4),
)
"""(summary key, column title, scale, decimals) of the table."""


def load_summary(path: str | Path) -> dict[str, Any]:
    """The ``summary.json`` an ``hrc evaluate --out`` wrote (or a copy of it)."""
    data = json.loads(Path(path).read_text())
    if "summary" not in data:
        raise ValueError(f"{path} is not an evaluation summary (no 'summary' key)")
    return data


EXTRA_EVALUATIONS: dict[str, tuple[str, ...] | None] = {
    "partner/evaluation.json": ("h2_from_b300",),
    "partner/seeds.json": None,
    "soup/shipped.json": ("soup",),
    "scratch/evaluation.json": None,
}
"""Later evaluations (paths relative to the results folder) whose controllers join the table, with the names that
join (``None``: all but the expert): runs added after ``evaluation.json``, on its seeds and distribution. The
shipped run's seed 0 is in both partner evaluations; the table takes it from its three seeds."""


def merged(results: str | Path) -> dict[str, Any]:
    """``evaluation.json`` plus the filtered controllers and those of :data:`EXTRA_EVALUATIONS`.

    The ``+filter`` controllers come from ``evaluation_filter.json`` (if present), a second ``hrc evaluate
    --safety-filter`` run on the same seeds and distribution (checked), usually of a subset of the controllers;
    every extra evaluation is checked the same way, and adds all its controllers but the expert.
    """
    results = Path(results)
    data = load_summary(results / "evaluation.json")
    extras = [("evaluation_filter.json", lambda name: name.endswith("+filter"))]
    extras += [(path, _taking(names)) for path, names in EXTRA_EVALUATIONS.items()]
    for path, keep in extras:
        if not (results / path).exists():
            continue
        extra = load_summary(results / path)
        if (extra["seeds"], extra["distribution"]) != (data["seeds"], data["distribution"]):
            raise ValueError(f"{path} is not on the seeds and distribution of evaluation.json")
        for key in ("summary", "paired_with_expert"):
            data[key] = {**data[key], **{k: v for k, v in extra[key].items() if keep(k)}}
    return data


def _taking(names: tuple[str, ...] | None) -> Callable[[str], bool]:
    """Which controllers of an extra evaluation join: ``names``, or all but the expert."""
    return (lambda name: name != "expert") if names is None else (lambda name: name in names)


def group(names: list[str]) -> dict[str, list[str]]:
    """Controller names by method, in first-seen order (a name without ``_s<seed>`` is its own method)."""
    groups: dict[str, list[str]] = {}
    for name in names:
        match = SEED_SUFFIX.match(name)
        method = match["method"] + (match["variant"] or "") if match else name
        groups.setdefault(method, []).append(name)
    return groups


def method_rows(summary: dict[str, dict[str, float]]) -> list[dict[str, Any]]:
    """One row per method: for each column the mean over its seeds, the seeds' min and max, and the seed count.

    The time per action is the median of the seeds' (all seeds of a method share the architecture).
    """
    rows = []
    for method, names in group(list(summary)).items():
        row: dict[str, Any] = {"method": method, "seeds": len(names), "controllers": names}
        for key, _, scale, _ in COLUMNS:
            values = [scale * summary[n][key] for n in names]
            row[key] = (sum(values) / len(values), min(values), max(values))
        times = sorted(summary[n]["time_per_action"] for n in names)
        row["time_per_action"] = times[len(times) // 2]
        rows.append(row)
    return rows


def format_cell(value: tuple[float, float, float], decimals: int, seeds: int) -> str:
    """``mean`` for one seed, ``mean (min–max)`` for several."""
    mean, low, high = value
    if seeds == 1:
        return f"{mean:.{decimals}f}"
    return f"{mean:.{decimals}f} ({low:.{decimals}f}–{high:.{decimals}f})"


def format_time(seconds: float) -> str:
    """A time per action in µs or ms."""
    return f"{1e3 * seconds:.2f} ms" if seconds >= 1e-3 else f"{1e6 * seconds:.1f} µs"


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table, each row labelled by :func:`label`."""
    head = ["method", "seeds", *(title for _, title, _, _ in COLUMNS), "time per action"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [label(row["method"]), str(row["seeds"])]
        cells += [format_cell(row[key], dec, row["seeds"]) for key, _, _, dec in COLUMNS]
        cells.append(format_time(row["time_per_action"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def wall_time(log: dict[str, Any]) -> float:
    """The training wall time of a ``log.csv`` (columns of :func:`training.rl.curves.read_log`) [s].

    SB3 runs log the elapsed time (``wall``); the PPO trainer logs each update's steps per second (``fps``), whose
    steps add up to the same.
    """
    if "wall" in log:
        return float(log["wall"][-1])
    steps = np.diff(np.concatenate([[0.0], log["steps"]]))
    return float(np.sum(steps / log["fps"]))


def training_rows(runs: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per method: the env steps of a run, the median wall time over seeds and the steps per second it implies."""
    rows = []
    for method, logs in runs.items():
        walls = sorted(wall_time(log) for log in logs)
        steps = float(np.median([log["steps"][-1] for log in logs]))
        wall = walls[len(walls) // 2]
        rows.append({"method": method, "seeds": len(logs), "steps": steps, "wall": wall, "steps_per_s": steps / wall})
    return rows


def training_markdown(rows: list[dict[str, Any]]) -> str:
    """The training-cost table."""
    head = "| method | seeds | env steps per run | wall time per run (median) | env steps/s |"
    lines = [head, "|---|---|---|---|---|"]
    for row in rows:
        cells = [label(row["method"]), str(row["seeds"]), f"{row['steps'] / 1e6:.2f} M", f"{row['wall'] / 60:.1f} min"]
        lines.append("| " + " | ".join([*cells, f"{row['steps_per_s']:,.0f}"]) + " |")
    return "\n".join(lines)


LABELS = {
    "expert": "GNE expert",
    "bc_mixed": "BC, MLP (bc_mixed)",
    "bc_set": "BC, set encoder (bc_set)",
    "ppo": "CleanRL-style PPO (`hrc ppo`)",
    "ppo_long": "CleanRL-style PPO, 12 M steps, bonus 300, learned_v2 partner, noise annealed",
    "ppo_approach": "CleanRL-style PPO, as above, final approaches in a quarter of the updates",
    "sb3_ppo": "SB3 PPO",
    "sb3_sac": "SB3 SAC",
    "bc_ppo": "BC → PPO fine-tuning",
    "marl": "MARL, parameter-sharing SB3 PPO",
    "h2": "BC → PPO, learned_v2 partner, bonus 300",
    "soup": "BC → PPO soup: seed 0 and 3 continuations, weights averaged (soup4)",
    "h2_from_bcset": "BC → PPO, learned_v2 partner, bonus 300, seed 0",
    "h2_from_b300": "BC → PPO, bonus 300, then learned_v2 partner",
}
"""Method → its label in the tables (``<method>+filter`` is labelled ``<label> + filter``)."""


def label(method: str) -> str:
    """The table label of a method."""
    base = method.removesuffix("+filter")
    return LABELS.get(base, base) + (" + filter" if method.endswith("+filter") else "")


def ordered(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows in :data:`LABELS` order, each ``+filter`` row after its bare one, unknown methods last."""
    return sorted(rows, key=lambda row: rank(row["method"]))


def rank(method: str) -> tuple[int, bool]:
    """The sort key of a method (or of a controller ``<method>_s<seed>``) in the tables."""
    match = SEED_SUFFIX.match(method)
    if match:
        method = match["method"] + (match["variant"] or "")
    base, keys = method.removesuffix("+filter"), list(LABELS)
    return (keys.index(base) if base in keys else len(keys), method.endswith("+filter"))


def paired_markdown(paired: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Each controller against the expert on the same episodes: only it / only the expert, exact McNemar p."""
    lines = ["| controller | success: only it / only the expert (p) | goal: only it / only the expert (p) |",
             "|---|---|---|"]  # fmt: skip
    for name, tests in paired.items():
        cells = [
            f"{t['only_it']} / {t['only_expert']} ({t['p_value']:.2g})"
            for t in (tests["success"], tests["reached_goal"])
        ]
        lines.append(f"| {name} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


def read_runs(results: str | Path) -> dict[str, list[dict[str, Any]]]:
    """The collected logs ``<results>/<method>/seed<k>.csv`` by method (methods in :data:`LABELS` order)."""
    from training.rl.curves import read_log

    results = Path(results)
    runs = {}
    for method in LABELS:
        files = sorted((results / method).glob("seed*.csv"))
        if files:
            runs[method] = [read_log(f) for f in files]
    return runs


def page(results: str | Path) -> str:
    """The tables of ``<results>/README.md``, from the files next to it.

    Reads ``evaluation.json`` (an ``hrc evaluate`` summary) and ``evaluation_filter.json`` (:func:`merged`), the
    collected logs and, if present, ``evaluation_slots.json`` (:func:`slots_section`) and ``responsibility.json``
    (:func:`training.rl.responsibility.responsibility_rows`).
    """
    from training.rl import responsibility

    results = Path(results)
    evaluation = merged(results)
    low, high = evaluation["seeds"]
    parts = [
        f"## Closed loop on held-out seeds {low}–{high - 1}",
        f"{high - low} episodes per controller, {evaluation['distribution']['obstacles'][0]}–"
        f"{evaluation['distribution']['obstacles'][1]} obstacles, the same episodes for every controller. Each "
        "RL method: the mean over its seeds, with the range of the seeds in brackets.",
        markdown(ordered(method_rows(evaluation["summary"]))),
        "### Paired with the expert (exact McNemar test)",
        paired_markdown(dict(sorted(evaluation["paired_with_expert"].items(), key=lambda item: rank(item[0])))),
        "## Training cost",
        "Wall time on one core of a shared 2-core machine (other runs alongside).",
        training_markdown(training_rows(read_runs(results))),
    ]
    if (results / "evaluation_slots.json").exists():
        parts += slots_section(load_summary(results / "evaluation_slots.json"))
    if (results / "responsibility.json").exists():
        rows = json.loads((results / "responsibility.json").read_text())
        parts += ["## Responsibility: paper scenario 2, both players learned", responsibility.markdown(rows)]
    return "\n\n".join(parts) + "\n"


def slots_section(evaluation: dict[str, Any]) -> list[str]:
    """The evaluation on a task with more obstacle slots than in training (``hrc evaluate --max-obstacles``)."""
    low, high = evaluation["seeds"]
    distribution = evaluation["distribution"]
    few, many = distribution["obstacles"]
    slots = re.search(r"max_obstacles=(\d+)", distribution["config"])  # the TaskConfig's repr
    if slots is None:
        raise ValueError("the slots evaluation does not record its task's max_obstacles")
    return [
        "## More obstacles than in training",
        f"Held-out seeds {low}–{high - 1}, {high - low} episodes per controller, {few}–{many} obstacles on a task "
        f"with {slots[1]} obstacle slots (the set-encoder networks were trained with at most 3).",
        markdown(ordered(method_rows(evaluation["summary"]))),
    ]


GENERATED = "<!-- generated by python -m training.rl.report; edits below this line are overwritten -->"
"""The line of ``results/rl/README.md`` after which :func:`write_page` writes :func:`page`."""


def write_page(results: str | Path) -> Path:
    """Rewrite the generated part of ``<results>/README.md`` (the hand-written text above it stays)."""
    path = Path(results) / "README.md"
    head = path.read_text().split(GENERATED)[0] if path.exists() else "# RL results\n\n"
    path.write_text(head.rstrip("\n") + "\n\n" + GENERATED + "\n\n" + page(results))
    return path


if __name__ == "__main__":
    import sys

    print(write_page(sys.argv[1] if len(sys.argv) > 1 else "results/rl"))
