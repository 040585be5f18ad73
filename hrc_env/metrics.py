"""Episode trajectories and the paper's run metrics (docs/formulation.md §4), computed from the trajectory alone.

The environment fills a :class:`Trajectory` while it runs and reports :func:`episode_metrics` at the end of
an episode; the reproduction recomputes the same numbers from stored trajectories with the same function.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hrc_env import dynamics


@dataclass(frozen=True)
class Trajectory:
    """A closed-loop run of ``T`` steps.

    Attributes:
        dt: Sampling period [s].
        positions: ``(T+1, 2, 2)`` positions, axis 1 human/robot [m].
        velocities: ``(T+1, 2, 2)`` velocities [m/s].
        accelerations: ``(T, 2, 2)`` applied accelerations [m/s²].
        targets: ``(2, 2)`` target positions [m].
        obstacles: ``(M, 3)`` discs ``(cx, cy, r)`` [m].
        payload_length: d [m].
        label: A legend label.
    """

    dt: float
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    targets: np.ndarray
    obstacles: np.ndarray
    payload_length: float
    label: str = ""

    def __post_init__(self) -> None:
        steps = self.accelerations.shape[0]
        if self.positions.shape != (steps + 1, 2, 2) or self.velocities.shape != (steps + 1, 2, 2):
            raise ValueError(
                f"positions and velocities must have shape ({steps + 1}, 2, 2) for {steps} accelerations, "
                f"got {self.positions.shape} and {self.velocities.shape}"
            )

    @property
    def steps(self) -> int:
        """Number of steps ``T``."""
        return int(self.accelerations.shape[0])

    @property
    def times(self) -> np.ndarray:
        """``(T+1,)`` sample times [s]."""
        return self.dt * np.arange(self.steps + 1)

    @property
    def distance_errors(self) -> np.ndarray:
        """``(T+1,)`` signed distance errors ``‖x_1 − x_2‖ − d`` [m]."""
        return dynamics.distance_error(self.positions[:, 0], self.positions[:, 1], self.payload_length)

    @property
    def clearances(self) -> np.ndarray:
        """``(T+1,)`` exact least clearance of the payload segment over all obstacles [m] (``inf`` if none)."""
        if self.obstacles.shape[0] == 0:
            return np.full(self.steps + 1, np.inf)
        c = dynamics.segment_clearance(
            self.positions[:, None, 0],
            self.positions[:, None, 1],
            self.obstacles[None, :, :2],
            self.obstacles[:, 2],
        )
        return c.min(axis=1)

    @property
    def speeds(self) -> np.ndarray:
        """``(T+1, 2)`` speeds [m/s]."""
        return np.sqrt(dynamics.squared_norm(self.velocities))

    @property
    def acceleration_norms(self) -> np.ndarray:
        """``(T, 2)`` acceleration magnitudes [m/s²]."""
        return np.sqrt(dynamics.squared_norm(self.accelerations))

    def path_lengths(self) -> np.ndarray:
        """``(2,)`` travelled distance of each player [m]."""
        return np.sqrt(dynamics.squared_norm(np.diff(self.positions, axis=0))).sum(axis=0)


def episode_metrics(
    trajectory: Trajectory, goal_tolerance: float = 0.05, drop_distance: float | None = None
) -> dict[str, float]:
    """The run metrics of docs/formulation.md §4 and a few more, from a trajectory.

    Time averages run over the ``T`` states after each step (``k = 1..T``), so the measured initial state
    does not dilute them; accelerations are averaged over the ``T`` applied inputs.

    Args:
        trajectory: The run.
        goal_tolerance: Distance to its target under which a player has arrived [m].
        drop_distance: The drop threshold on ``|‖x_1 − x_2‖ − d|`` [m] (``TaskConfig.drop_distance``); if
            given, the result also holds ``dropped`` (1.0 if the error ever exceeded it, as the env's rule).

    Returns:
        ``collision_free`` (1.0 if the payload never penetrated an obstacle: the paper's "success"), ``collided``,
        ``mean_distance_error`` and ``max_distance_error`` (of ``|‖x_1 − x_2‖ − d|``) [m],
        ``robot_effort`` and ``human_effort`` (time-averaged ``‖a_i‖``) [m/s²], ``min_clearance`` [m],
        ``human_path_length`` and ``robot_path_length`` [m], ``final_time`` [s], ``reached_goal`` (1.0 if
        both players end within ``goal_tolerance`` of their targets) and ``steps``; with ``drop_distance``
        also ``dropped``.
    """
    steps = trajectory.steps
    errors = np.abs(trajectory.distance_errors[1:]) if steps else np.zeros(1)
    clearance = trajectory.clearances
    effort = trajectory.acceleration_norms.mean(axis=0) if steps else np.zeros(2)
    lengths = trajectory.path_lengths()
    final_gap = np.sqrt(dynamics.squared_distance(trajectory.positions[-1], trajectory.targets))
    min_clearance = float(clearance.min())
    metrics = {
        "collision_free": float(min_clearance >= 0.0),
        "collided": float(min_clearance < 0.0),
        "mean_distance_error": float(errors.mean()),
        "max_distance_error": float(errors.max()),
        "human_effort": float(effort[0]),
        "robot_effort": float(effort[1]),
        "min_clearance": min_clearance,
        "human_path_length": float(lengths[0]),
        "robot_path_length": float(lengths[1]),
        "final_time": float(steps * trajectory.dt),
        "reached_goal": float(np.all(final_gap <= goal_tolerance)),
        "steps": float(steps),
    }
    if drop_distance is not None:
        metrics["dropped"] = float(np.abs(trajectory.distance_errors).max() > drop_distance)
    return metrics


def final_state(trajectory: Trajectory) -> dict[str, float]:
    """Where an episode ended: each player's distance to its target [m] and speed [m/s] at the last state.

    For telling the ways an episode can miss its goal apart (:mod:`training.outcomes`): a pair that stopped a few
    centimetres short, one still on its way, one at rest far from its targets. Not part of
    :func:`episode_metrics`, so that the environments' episode statistics stay as they are.
    """
    gaps = np.sqrt(dynamics.squared_distance(trajectory.positions[-1], trajectory.targets))
    speeds = np.sqrt(dynamics.squared_norm(trajectory.velocities[-1]))
    return {
        "human_final_gap": float(gaps[0]),
        "robot_final_gap": float(gaps[1]),
        "human_final_speed": float(speeds[0]),
        "robot_final_speed": float(speeds[1]),
    }


def save_trajectory(run: Trajectory, path: str | Path) -> Path:
    """Store a trajectory as a compressed ``.npz`` (arrays plus ``dt``, ``payload_length`` and ``label``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path,
        dt=run.dt,
        positions=run.positions,
        velocities=run.velocities,
        accelerations=run.accelerations,
        targets=run.targets,
        obstacles=run.obstacles,
        payload_length=run.payload_length,
        label=run.label,
    )
    return path


def load_trajectory(path: str | Path) -> Trajectory:
    """Read a trajectory written by :func:`save_trajectory`."""
    with np.load(path) as data:
        return Trajectory(
            dt=float(data["dt"]),
            positions=data["positions"],
            velocities=data["velocities"],
            accelerations=data["accelerations"],
            targets=data["targets"],
            obstacles=data["obstacles"],
            payload_length=float(data["payload_length"]),
            label=str(data["label"]),
        )
