"""Figures of the scenario-3 Monte Carlo: sample trajectories with the nominal human, and metrics against α."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from hrc_env.metrics import Trajectory
from hrc_env.rendering import OBSTACLE_COLOR


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def scenario3_samples(
    samples: Mapping[float, Sequence[Trajectory]], nominal: Mapping[float, Trajectory], path: str | Path
) -> Path:
    """One panel per α: sample runs (human solid, robot dashed) and the noise-free run in black.

    A run that ends before the others (a dropped payload) is marked with a red cross at its last position.
    """
    alphas = list(samples)
    fig = Figure(figsize=(4.2 * len(alphas), 4.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(alphas), sharex=True, sharey=True, squeeze=False)[0]
    for ax, alpha in zip(axes, alphas, strict=True):
        runs = samples[alpha]
        for cx, cy, r in runs[0].obstacles:
            ax.add_patch(Circle((cx, cy), r, color=OBSTACLE_COLOR, alpha=0.8))
        for i, run in enumerate(runs):
            p = run.positions
            ax.plot(p[:, 0, 0], p[:, 0, 1], "-", color=f"C{i % 10}", lw=0.9, alpha=0.8)
            ax.plot(p[:, 1, 0], p[:, 1, 1], "--", color=f"C{i % 10}", lw=0.9, alpha=0.8)
            if run.steps < max(r.steps for r in runs) and np.abs(run.distance_errors[-1]) > 0.25:
                ax.plot(*p[-1].T, "rx", ms=6, mew=1.5)
        if alpha in nominal:
            p = nominal[alpha].positions
            ax.plot(p[:, 0, 0], p[:, 0, 1], "k-", lw=2.2, label="nominal human (no noise)")
            ax.plot(p[:, 1, 0], p[:, 1, 1], "k--", lw=1.6, label="robot vs nominal human")
        ax.plot(*runs[0].positions[0].T, "ko", ms=4)
        ax.plot(*runs[0].targets.T, "kx", ms=8, mew=2)
        ax.set(title=f"α = {alpha:g}: {len(runs)} runs", xlabel="x [m]", aspect="equal")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [m]")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle("Scenario 3: Monte-Carlo sample trajectories (human solid, robot dashed; × = payload dropped)")
    return _save(fig, path)


PANELS = (
    ("success", "success [%]", 100.0),
    ("mean_distance_error", "mean distance [m]", 1.0),
    ("max_distance_error", "mean max distance [m]", 1.0),
    ("robot_effort", "mean effort [m/s²]", 1.0),
    ("robot_effort_std", "std effort [m/s²]", 1.0),
)


def metrics_against_alpha(
    alphas: Sequence[float],
    summaries: Sequence[Mapping[str, Any]],
    paper: Mapping[str, Sequence[float]] | None,
    path: str | Path,
) -> Path:
    """The paper's five metrics against α with their intervals, and the paper's values if given."""
    fig = Figure(figsize=(16, 3.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(PANELS))
    x = np.asarray(alphas, dtype=float)
    for ax, (key, label, scale) in zip(axes, PANELS, strict=True):
        value = scale * np.array([s[key]["value"] for s in summaries])
        low = scale * np.array([s[key]["low"] for s in summaries])
        high = scale * np.array([s[key]["high"] for s in summaries])
        ax.errorbar(x, value, yerr=[value - low, high - value], fmt="o-", capsize=4, label="ours (95 % CI)")
        if key == "success":
            kept = 100.0 * np.array([s["kept"]["value"] for s in summaries])
            ax.plot(x, kept, "s:", color="C2", label="ours: payload kept")
        if key == "robot_effort_std":
            pooled = [s["effort_std_pooled"] for s in summaries]
            ax.plot(x, pooled, "s:", color="C3", label="ours: per-step std of ‖a_R‖")
        if paper is not None and key in paper:
            ax.plot(x, paper[key], "k^--", label="paper")
        if key == "robot_effort_std":
            ax.legend(fontsize=7, loc="best")
        ax.set(xlabel="α", title=label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Scenario 3: metrics against α ({summaries[0]['runs']} runs per α)")
    return _save(fig, path)
