"""Rendering of the payload task with matplotlib: frames, live windows and mp4 videos.

One figure per environment is built once; each frame only updates its artists, then rasterises the canvas.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle


class Drawable(Protocol):
    """What the renderer reads of a simulation (:class:`hrc_env.envs.core.PayloadCore` has it)."""

    positions: np.ndarray  # (T+1, 2, 2) [m]
    targets: np.ndarray  # (2, 2) [m]
    obstacles: np.ndarray  # (K, 4) slots (cx, cy, r, present) [m]
    n_obstacles: int
    scenario: Any  # identifies the episode's layout
    t: int
    collision: bool
    distance_error: float
    alpha: float
    config: Any  # a TaskConfig (its dt)


HUMAN_COLOR, ROBOT_COLOR, PAYLOAD_COLOR, OBSTACLE_COLOR = "tab:blue", "tab:red", "0.25", "0.55"


def view_box(points: np.ndarray, obstacles: np.ndarray, margin: float = 1.0) -> tuple[float, float, float, float]:
    """A square ``(x_min, x_max, y_min, y_max)`` holding ``points`` (…, 2) and the obstacle discs."""
    pts = points.reshape(-1, 2)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    if obstacles.size:
        lo = np.minimum(lo, (obstacles[:, :2] - obstacles[:, 2:3]).min(axis=0))
        hi = np.maximum(hi, (obstacles[:, :2] + obstacles[:, 2:3]).max(axis=0))
    centre, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) + margin
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


class Renderer:
    """Draws the workspace, obstacles, payload segment, both players, their targets and trails.

    Args:
        mode: ``"rgb_array"`` (returns frames) or ``"human"`` (a live pyplot window when the backend is
            interactive; otherwise frames are drawn off-screen).
        size: Frame size in pixels (square).
    """

    def __init__(self, mode: str, size: int = 480) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"render_mode must be one of ('rgb_array', 'human'), got {mode!r}")
        self.mode, self.size = mode, size
        self._scenario_id: int | None = None
        if mode == "human" and matplotlib.get_backend().lower() not in (
            "agg",
            "pdf",
            "svg",
            "ps",
            "cairo",
            "template",
        ):
            import matplotlib.pyplot as plt

            self.figure = plt.figure(figsize=(size / 100, size / 100), dpi=100)
            self._window = True
        else:
            self.figure = Figure(figsize=(size / 100, size / 100), dpi=100)
            FigureCanvasAgg(self.figure)
            self._window = False
        self.ax = self.figure.add_axes((0.1, 0.07, 0.86, 0.85))
        self.ax.set_aspect("equal")
        (self._trail_h,) = self.ax.plot([], [], "-", color=HUMAN_COLOR, lw=1.2, alpha=0.7)
        (self._trail_r,) = self.ax.plot([], [], "-", color=ROBOT_COLOR, lw=1.2, alpha=0.7)
        (self._payload,) = self.ax.plot([], [], "-", color=PAYLOAD_COLOR, lw=4, solid_capstyle="round")
        (self._targets,) = self.ax.plot([], [], "x", ms=10, mew=2, color="k")
        self._human = self.ax.plot([], [], "o", ms=9, color=HUMAN_COLOR, mec="k", zorder=5)[0]
        self._robot = self.ax.plot([], [], "s", ms=9, color=ROBOT_COLOR, mec="k", zorder=5)[0]
        self._title = self.ax.set_title("")
        self._discs: list[Circle] = []

    def _layout(self, core: Drawable) -> None:
        """Per-episode artists: obstacles and view box (built once per scenario, not per frame)."""
        for disc in self._discs:
            disc.remove()
        obstacles = core.obstacles[: core.n_obstacles, :3]
        self._discs = [Circle((cx, cy), r, color=OBSTACLE_COLOR, alpha=0.8) for cx, cy, r in obstacles]
        for disc in self._discs:
            self.ax.add_patch(disc)
        points = np.concatenate([core.positions[0], core.targets])
        x0, x1, y0, y1 = view_box(points, obstacles)
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)
        self._targets.set_data(core.targets[:, 0], core.targets[:, 1])
        self._scenario_id = id(core.scenario)

    def draw(self, core: Drawable) -> np.ndarray | None:
        """Draw the current state; returns an ``(H, W, 3)`` uint8 frame in ``rgb_array`` mode."""
        if self._scenario_id != id(core.scenario) or core.t == 0:
            self._layout(core)
        k = core.t
        trail = core.positions[: k + 1]
        self._trail_h.set_data(trail[:, 0, 0], trail[:, 0, 1])
        self._trail_r.set_data(trail[:, 1, 0], trail[:, 1, 1])
        x = core.positions[k]
        self._payload.set_data(x[:, 0], x[:, 1])
        self._payload.set_color("tab:orange" if core.collision else PAYLOAD_COLOR)
        self._human.set_data([x[0, 0]], [x[0, 1]])
        self._robot.set_data([x[1, 0]], [x[1, 1]])
        self._title.set_text(
            f"t = {k * core.config.dt:4.1f} s   Δd = {core.distance_error:+.3f} m   α = {core.alpha:.2f}"
        )
        self.figure.canvas.draw()
        if self._window:
            import matplotlib.pyplot as plt

            plt.pause(1e-3)
            return None
        frame = np.asarray(self.figure.canvas.buffer_rgba())[..., :3]  # type: ignore[attr-defined]
        return frame.copy() if self.mode == "rgb_array" else None

    def close(self) -> None:
        """Release the figure."""
        if self._window:
            import matplotlib.pyplot as plt

            plt.close(self.figure)


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames to an mp4 with imageio-ffmpeg (H.264, yuv420p for wide player support)."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=16, pixelformat="yuv420p") as writer:
        for frame in frames:
            writer.append_data(frame)  # type: ignore[attr-defined]
    return path
