"""The simulation core shared by the PettingZoo and the Gymnasium environments.

One copy of the physics and the rules: both environments hold a :class:`PayloadCore` and only translate
its arrays into their APIs. The hot path (:meth:`PayloadCore.step`) works on preallocated ``(2, 2)`` arrays.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hrc_env import dynamics
from hrc_env.config import AGENTS, TaskConfig, check_range
from hrc_env.envs import rewards
from hrc_env.envs.episode import EpisodeSampler, ScenarioSource, WeightOrRange
from hrc_env.metrics import Trajectory, episode_metrics
from hrc_env.observation import Situation, encode_observations, encode_state
from hrc_env.protocol import parse_action
from hrc_env.rendering import Renderer
from hrc_env.scenarios import Scenario


def check_weight(name: str, value: float) -> float:
    """Validate a responsibility weight in (0, 1)."""
    check_range(name, value, 0.0, 1.0)
    return float(value)


class PayloadCore:
    """State, step, rewards and episode end of the payload task.

    Args:
        config: The task configuration.
        max_cycles: Truncate after this many steps (``None``: ``config.max_steps``).
    """

    def __init__(self, config: TaskConfig, max_cycles: int | None = None) -> None:
        if max_cycles is not None and (isinstance(max_cycles, bool) or int(max_cycles) != max_cycles or max_cycles < 1):
            raise ValueError(f"max_cycles must be an integer in [1, inf), got {max_cycles!r}")
        self.config = config
        self.horizon = min(config.max_steps, int(max_cycles)) if max_cycles is not None else config.max_steps
        K, T = config.max_obstacles, self.horizon
        # One row per time step: positions (h x, h y, r x, r y), velocities (same order), and in row k the
        # acceleration applied from k to k+1. The named arrays below are views into it.
        self._buffer = np.zeros((T + 1, 12))
        self.positions = self._buffer[:, 0:4].reshape(T + 1, 2, 2)
        self.velocities = self._buffer[:, 4:8].reshape(T + 1, 2, 2)
        self.accelerations = self._buffer[:T, 8:12].reshape(T, 2, 2)
        self.targets = np.zeros((2, 2))
        self.obstacles = np.zeros((K, 4))
        self.n_obstacles = 0
        self.scenario: Scenario | None = None
        self.alpha = self.beta = 0.05
        self.t = 0
        self.rewards = np.zeros(2)
        self.distance_error = 0.0
        self.min_clearance = math.inf
        self.collision = self.dropped = self.success = False
        self.collided_ever = self.dropped_ever = False
        self._state: tuple[float, ...] = (0.0,) * 8
        self._targets: tuple[float, ...] = (0.0,) * 4
        self._obstacles: list[tuple[float, float, float]] = []

    # ------------------------------------------------------------------------------------------ episode
    def reset(self, scenario: Scenario, alpha: float, beta: float) -> None:
        """Start an episode from ``scenario`` (validated against the config)."""
        scenario.validate(self.config)
        x0, targets = scenario.initial_state(), scenario.targets(self.config.payload_length)
        self.load(x0, targets, scenario.obstacles, alpha, beta, scenario)

    def load(
        self,
        x0: np.ndarray,
        targets: np.ndarray,
        obstacles: np.ndarray,
        alpha: float,
        beta: float,
        scenario: Scenario | None = None,
    ) -> None:
        """Start an episode from arrays already checked against the config (a validated scenario or a sampler's).

        Args:
            x0: ``(2, 4)`` initial states [m, m/s].
            targets: ``(2, 2)`` targets [m].
            obstacles: ``(M, 3)`` present obstacles [m].
            alpha: Band responsibility weight.
            beta: Obstacle responsibility weight.
            scenario: The scenario the arrays come from, if any.
        """
        self.scenario = scenario
        self.alpha = check_weight("alpha", alpha)
        self.beta = check_weight("beta", beta)
        self._buffer[:] = 0.0
        self.positions[0], self.velocities[0] = x0[:, :2], x0[:, 2:]
        self.targets[:] = targets
        self.obstacles[:] = 0.0
        self.n_obstacles = obstacles.shape[0]
        self.obstacles[: self.n_obstacles, :3] = obstacles
        self.obstacles[: self.n_obstacles, 3] = 1.0
        self._state = tuple(x0.ravel().tolist())
        self._targets = tuple(self.targets.ravel().tolist())
        self._obstacles = [(cx, cy, r) for cx, cy, r in np.asarray(obstacles, dtype=float).tolist()]
        self.t = 0
        self.rewards[:] = 0.0
        self.collided_ever = self.dropped_ever = False
        self._evaluate()

    def step(self, human: Any, robot: Any) -> None:
        """Advance one step with each player's normalized acceleration ``(u_x, u_y)``.

        Each ``u`` is projected radially onto the unit disc, scaled by ``a_max`` and held over ``dt``; a speed
        above ``v_max`` after the step is scaled back to ``v_max`` (the players' physical limit).

        Raises:
            TypeError: an action is not two numbers.
            ValueError: an action does not have shape ``(2,)`` or is NaN or infinite.
        """
        cfg = self.config
        new_state: list[float] = []
        accelerations: list[float] = []
        for i, (u, start) in enumerate(((human, 0), (robot, 4))):
            ux, uy = parse_action(AGENTS[i], u)
            scale = cfg.a_max[i] / max(1.0, math.hypot(ux, uy))
            ax, ay = ux * scale, uy * scale
            px, py, vx, vy = self._state[start : start + 4]
            px, vx = dynamics.step(px, vx, ax, cfg.dt)
            py, vy = dynamics.step(py, vy, ay, cfg.dt)
            speed = math.hypot(vx, vy)
            if speed > cfg.v_max[i]:
                vx, vy = vx * cfg.v_max[i] / speed, vy * cfg.v_max[i] / speed
            new_state += (px, py, vx, vy)
            accelerations += (ax, ay)
        s = self._state = tuple(new_state)
        k = self.t
        self._buffer[k, 8:12] = accelerations
        self._buffer[k + 1, 0:8] = (s[0], s[1], s[4], s[5], s[2], s[3], s[6], s[7])
        self.t = k + 1
        self._evaluate()
        self._reward(accelerations)

    def _evaluate(self) -> None:
        cfg, s = self.config, self._state
        x1, x2 = (s[0], s[1]), (s[4], s[5])
        self.distance_error = dynamics.distance_error(x1, x2, cfg.payload_length)
        self.min_clearance = min(
            (dynamics.segment_clearance(x1, x2, (cx, cy), r) for cx, cy, r in self._obstacles),
            default=math.inf,
        )
        self.collision = self.min_clearance < 0.0
        self.dropped = abs(self.distance_error) > cfg.drop_distance
        self.collided_ever |= self.collision
        self.dropped_ever |= self.dropped
        t = self._targets
        tol2 = cfg.goal_tolerance**2
        self.success = (
            dynamics.squared_distance(x1, (t[0], t[1])) <= tol2 and dynamics.squared_distance(x2, (t[2], t[3])) <= tol2
        )

    def stage_costs(self, a: list[float]) -> tuple[float, float]:
        """Both players' game stage costs of the step just taken with accelerations ``a`` (h x, h y, r x, r y)."""
        s, t = self._state, self._targets
        return rewards.stage_costs(
            (s[0], s[1]), (s[4], s[5]), (t[0], t[1]), (t[2], t[3]), (a[0], a[1]), (a[2], a[3]), self.config
        )

    def _reward(self, a: list[float]) -> None:
        costs = self.stage_costs(a)
        self.rewards[0], self.rewards[1] = rewards.v0_rewards(
            costs, self.distance_error, self.collision, self.dropped, self.config
        )

    # ------------------------------------------------------------------------------------------ status
    @property
    def terminated(self) -> bool:
        """Success, or a failure the config terminates on (penetration or drop)."""
        cfg = self.config
        return (
            self.success or (cfg.terminate_on_collision and self.collision) or (cfg.terminate_on_drop and self.dropped)
        )

    @property
    def truncated(self) -> bool:
        """The step budget (``min(T_f/dt, max_cycles)``) is spent without termination."""
        return self.t >= self.horizon and not self.terminated

    @property
    def time_left(self) -> float:
        """Fraction of the episode length ``T_f`` left."""
        return max(0.0, 1.0 - self.t * self.config.dt / self.config.episode_length)

    def observations(self) -> np.ndarray:
        """``(2, n_obs)`` observations of the human (row 0) and the robot (row 1)."""
        return encode_observations(
            self._state, self._targets, self._obstacles, self.config.max_obstacles, self.distance_error,
            (self.alpha, self.beta, self.time_left),
        )  # fmt: skip

    def state(self) -> np.ndarray:
        """The global state vector."""
        k = self.t
        return encode_state(
            self.positions[k],
            self.velocities[k],
            self.targets,
            self.obstacles,
            (self.alpha, self.beta, self.time_left),
        )

    def situation(self) -> Situation:
        """The exact (float64) physical situation, for experts labelling states."""
        k = self.t
        return Situation(
            x0=np.concatenate([self.positions[k], self.velocities[k]], axis=1),
            targets=self.targets.copy(),
            obstacles=self.obstacles[: self.n_obstacles, :3].copy(),
            alpha=self.alpha,
            beta=self.beta,
            time_left=self.time_left,
        )

    def info(self) -> dict[str, object]:
        """Per-step diagnostics; at episode end also ``episode``: the metrics of the run."""
        info: dict[str, object] = {
            "distance_error": self.distance_error,
            "min_clearance": self.min_clearance,
            "collision": self.collision,
            "dropped": self.dropped,
            "success": self.success,
            "t": self.t,
        }
        if self.t > 0 and (self.terminated or self.truncated):
            info["episode"] = episode_metrics(self.trajectory(), self.config.goal_tolerance, self.config.drop_distance)
        return info

    def trajectory(self, label: str = "") -> Trajectory:
        """A copy of the run so far."""
        k = self.t
        return Trajectory(
            dt=self.config.dt,
            positions=self.positions[: k + 1].copy(),
            velocities=self.velocities[: k + 1].copy(),
            accelerations=self.accelerations[:k].copy(),
            targets=self.targets.copy(),
            obstacles=self.obstacles[: self.n_obstacles, :3].copy(),
            payload_length=self.config.payload_length,
            label=label,
        )


class CoreEnvMixin:
    """Mixin of both environments: set-up of a ``self.core`` (a ``PayloadCore``), its state views and rendering."""

    core: PayloadCore
    render_mode: str | None
    _renderer: Renderer | None = None

    def _setup(
        self,
        scenario: ScenarioSource,
        config: TaskConfig | None,
        alpha: WeightOrRange,
        beta: WeightOrRange | None,
        render_mode: str | None,
        max_cycles: int | None,
        render_modes: list[str],
    ) -> None:
        """Validate the shared constructor arguments and build the core and the episode parameters."""
        self.config = config if config is not None else TaskConfig()
        if not isinstance(self.config, TaskConfig):
            raise ValueError(f"config must be a TaskConfig, got {type(config).__name__}")
        if render_mode is not None and render_mode not in render_modes:
            raise ValueError(f"render_mode must be one of {render_modes} or None, got {render_mode!r}")
        self.core = self.new_core(max_cycles)
        self.episode = EpisodeSampler(self.config, scenario, alpha, beta)
        self.render_mode = render_mode
        self._renderer = None

    def new_core(self, max_cycles: int | None) -> PayloadCore:
        """The core of this env's version (a later version's reward overrides :meth:`PayloadCore._reward`)."""
        return PayloadCore(self.config, max_cycles)

    def state(self) -> np.ndarray:
        """The global state vector (see :mod:`hrc_env.observation`)."""
        return self.core.state()

    def situation(self) -> Situation:
        """The exact physical situation (float64) for an expert."""
        return self.core.situation()

    def render(self) -> np.ndarray | None:
        """Draw the current state (``rgb_array``: an ``(H, W, 3)`` uint8 frame)."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = Renderer(self.render_mode)
        return self._renderer.draw(self.core)

    def close(self) -> None:
        """Close the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
