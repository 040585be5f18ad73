"""Learning curves of RL runs: read the ``log.csv`` of each seed, summarise across seeds, draw one figure.

Both trainers log one row per update (:mod:`training.rl.ppo`) or per fixed number of steps
(:mod:`training.rl.sb3_baselines`) with a ``steps`` column and the outcome rates of the episodes that ended in
between (``episode_goal_reached``, ``episode_safe``, ...); PPO runs also log a deterministic evaluation
(``eval_*``). :func:`curve` puts the seeds of one method on a common step grid (linear interpolation) and
returns the mean with the min–max range, which :func:`plot_curves` draws.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """A ``log.csv`` as columns of floats (empty cells are NaN)."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise ValueError(f"{path}: no rows")
    return {key: np.array([float(r[key]) if r[key] not in ("", None) else math.nan for r in rows]) for key in rows[0]}


def curve(logs: Sequence[Mapping[str, np.ndarray]], key: str, points: int = 100) -> dict[str, np.ndarray]:
    """``steps``, ``mean``, ``low`` and ``high`` of column ``key`` across runs, on a common grid of steps.

    Rows where ``key`` is NaN (e.g. updates without an evaluation) are left out before interpolating; the grid
    spans the steps every run reached.
    """
    series = []
    for log in logs:
        if key not in log:
            continue
        ok = np.isfinite(log[key])
        if ok.sum() >= 2:
            series.append((log["steps"][ok], log[key][ok]))
    if not series:
        raise ValueError(f"no run logs {key!r} at two points or more")
    top = min(s[-1] for s, _ in series)
    grid = np.linspace(max(s[0] for s, _ in series), top, points)
    values = np.array([np.interp(grid, s, v) for s, v in series])
    return {"steps": grid, "mean": values.mean(0), "low": values.min(0), "high": values.max(0)}


def plot_curves(
    runs: Mapping[str, Sequence[Mapping[str, np.ndarray]]], keys: Sequence[tuple[str, str]], path: str | Path
) -> Path:
    """One panel per ``(column, title)`` of ``keys``, one line (mean, min–max band) per method of ``runs``.

    Each method keeps its colour in every panel, also in the panels where another method has no such column (the
    SB3 runs log no deterministic evaluation); the legend lists every method.
    """
    fig = Figure(figsize=(4.6 * len(keys), 3.8), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    colours = {name: f"C{i % 10}" for i, name in enumerate(runs)}
    for ax, (key, title) in zip(axes, keys, strict=True):
        for name, logs in runs.items():
            try:
                c = curve(logs, key)
            except ValueError:
                continue
            ax.plot(c["steps"] / 1e6, c["mean"], color=colours[name], label=f"{name} ({len(logs)} seeds)")
            ax.fill_between(c["steps"] / 1e6, c["low"], c["high"], color=colours[name], alpha=0.2)
        ax.set_xlabel("environment steps [millions]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color=colours[name], label=f"{name} ({len(logs)} seeds)") for name, logs in runs.items()]
    axes[0].legend(handles=handles, fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
