"""Paper-style figures: trajectories of both players, speed, acceleration and payload distance against time."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from hrc_env.metrics import Trajectory
from hrc_env.rendering import OBSTACLE_COLOR


def plot_runs(
    runs: Sequence[Trajectory],
    *,
    title: str = "",
    band_tolerance: float | None = 0.05,
    path: str | Path | None = None,
) -> Figure:
    """The paper's figure for one scenario: one colour per run, human solid, robot dashed.

    Left: the paths in the plane with obstacles, start and target markers and the payload drawn every second.
    Right, against time: both players' speeds, acceleration magnitudes, and the payload distance with the
    band ``d ± ε``.

    Args:
        runs: Trajectories to overlay (their ``label`` is the legend entry, e.g. ``"α = 0.05"``).
        title: Figure title.
        band_tolerance: ε for the band lines in the distance panel (``None`` hides them).
        path: If given, the figure is saved there (PNG by suffix) and the parent folder created.
    """
    if not runs:
        raise ValueError("runs must hold at least one trajectory")
    fig = Figure(figsize=(13, 6.5), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.7, 1))
    ax_xy = fig.add_subplot(grid[:, 0])
    ax_v, ax_a, ax_d = (fig.add_subplot(grid[i, 1]) for i in range(3))
    colors = [f"C{i}" for i in range(len(runs))]
    for cx, cy, r in runs[0].obstacles:
        ax_xy.add_patch(Circle((cx, cy), r, color=OBSTACLE_COLOR, alpha=0.8))
    for run, color in zip(runs, colors, strict=True):
        p = run.positions
        ax_xy.plot(p[:, 0, 0], p[:, 0, 1], "-", color=color, label=f"{run.label} human")
        ax_xy.plot(p[:, 1, 0], p[:, 1, 1], "--", color=color, label=f"{run.label} robot")
        every = max(1, round(1.0 / run.dt))
        for k in range(0, run.steps + 1, every):
            ax_xy.plot(p[k, :, 0], p[k, :, 1], "-", color=color, lw=0.6, alpha=0.35)
        t = run.times
        ax_v.plot(t, run.speeds[:, 0], "-", color=color)
        ax_v.plot(t, run.speeds[:, 1], "--", color=color)
        ax_a.step(t[:-1], run.acceleration_norms[:, 0], "-", where="post", color=color)
        ax_a.step(t[:-1], run.acceleration_norms[:, 1], "--", where="post", color=color)
        ax_d.plot(t, run.distance_errors + run.payload_length, "-", color=color, label=run.label)
    first = runs[0]
    ax_xy.plot(*first.positions[0].T, "ko", ms=5)
    ax_xy.plot(*first.targets.T, "kx", ms=9, mew=2)
    ax_xy.set(xlabel="x [m]", ylabel="y [m]", aspect="equal", title=title or "trajectories")
    ax_xy.legend(fontsize=7, ncol=2, loc="best")
    ax_v.set(ylabel="speed [m/s]")
    ax_a.set(ylabel="‖a‖ [m/s²]")
    ax_d.set(ylabel="distance [m]", xlabel="t [s]")
    if band_tolerance is not None:
        for edge in (-band_tolerance, band_tolerance):
            ax_d.axhline(first.payload_length + edge, color="k", lw=0.7, ls=":")
    ax_d.legend(fontsize=7, loc="best")
    for ax in (ax_v, ax_a, ax_d):
        ax.grid(alpha=0.3)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    return fig
