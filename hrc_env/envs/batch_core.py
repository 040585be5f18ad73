"""The simulation core of the vector environments: ``B`` payload tasks as numpy arrays, stepped at once.

The batched twin of :class:`~hrc_env.envs.v1.PayloadCoreV1`: the same model (:mod:`hrc_env.dynamics`
evaluated on ``(B, ...)`` arrays), the same v1 reward (:mod:`hrc_env.envs.rewards`), the same observation
layout (:func:`~hrc_env.observation.encode_observations_batch`) and the same episode metrics, accumulated
step by step instead of recomputed from a stored trajectory. Nothing here loops over sub-environments.
"""

from __future__ import annotations

import numpy as np

from hrc_env import dynamics
from hrc_env.config import RewardV1Config, TaskConfig
from hrc_env.envs import rewards
from hrc_env.envs.v1 import METRICS
from hrc_env.observation import encode_observations_batch, observation_size
from hrc_env.scenarios import ScenarioBatch


class BatchCore:
    """State, step, v1 rewards, episode ends and metrics of ``num_envs`` sub-environments.

    Args:
        config: The task configuration.
        num_envs: B, the number of sub-environments.
        horizon: Truncation step budget T.
        reward: The v1 reward weights.
    """

    def __init__(self, config: TaskConfig, num_envs: int, horizon: int, reward: RewardV1Config) -> None:
        B, K = num_envs, config.max_obstacles
        self.config, self.num_envs, self.horizon, self.reward = config, B, horizon, reward
        self.a_max, self.v_max = config.a_max_array, config.v_max_array
        self.positions, self.velocities = np.zeros((B, 2, 2)), np.zeros((B, 2, 2))
        self.targets = np.zeros((B, 2, 2))
        self.obstacles = np.zeros((B, K, 3))
        self.present = np.zeros((B, K), dtype=bool)
        self.weights = np.zeros((B, 3))  # α, β, fraction of the episode left (the observation's last entries)
        self.t = np.zeros(B, dtype=np.int64)
        self.phi = np.zeros(B)
        self.accelerations = np.zeros((B, 2, 2))
        self.rewards = np.zeros((B, 2))
        self.stage_cost = np.zeros((B, 2))
        self.distance_error = np.zeros(B)
        self.min_clearance = np.full(B, np.inf)
        self.goal_reached = np.zeros(B, dtype=bool)
        self.collision = np.zeros(B, dtype=bool)
        self.dropped = np.zeros(B, dtype=bool)
        self.collided_ever = np.zeros(B, dtype=bool)
        self.dropped_ever = np.zeros(B, dtype=bool)
        # Running sums of the episode metrics (hrc_env.metrics.episode_metrics over the steps so far).
        self.error_sum, self.error_max = np.zeros(B), np.zeros(B)
        self.clearance_min = np.full(B, np.inf)
        self.effort_sum, self.path_sum = np.zeros((B, 2)), np.zeros((B, 2))
        self.obs = np.zeros((B, 2, observation_size(K)), dtype=np.float32)

    # ------------------------------------------------------------------------------------------ episodes
    def load(self, index: np.ndarray, batch: ScenarioBatch, alpha: np.ndarray, beta: np.ndarray) -> None:
        """Start episodes in the sub-environments ``index`` from ``batch`` (one row each) and weights."""
        self.positions[index] = batch.x0[:, :, 0:2]
        self.velocities[index] = batch.x0[:, :, 2:4]
        self.targets[index] = batch.targets
        self.obstacles[index] = batch.obstacles
        self.present[index] = np.arange(self.config.max_obstacles) < batch.n_obstacles[:, None]
        self.weights[index, 0], self.weights[index, 1], self.weights[index, 2] = alpha, beta, 1.0
        self.t[index] = 0
        self.rewards[index] = 0.0
        self.stage_cost[index] = 0.0
        self.accelerations[index] = 0.0
        self.error_sum[index] = self.error_max[index] = 0.0
        self.effort_sum[index] = self.path_sum[index] = 0.0
        self.collided_ever[index] = self.dropped_ever[index] = False
        error, clearance, goal = self._evaluate(index)
        self.distance_error[index], self.min_clearance[index], self.goal_reached[index] = error, clearance, goal
        self.collision[index] = clearance < 0.0
        self.dropped[index] = np.abs(error) > self.config.drop_distance
        self.clearance_min[index] = clearance
        self.collided_ever[index] |= self.collision[index]
        self.dropped_ever[index] |= self.dropped[index]
        self.phi[index] = rewards.potential(
            self.positions[index, 0], self.positions[index, 1], batch.targets[:, 0], batch.targets[:, 1], self.reward
        )

    def _evaluate(self, index: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance error, least exact clearance and goal flag of the sub-environments ``index``."""
        cfg = self.config
        x1, x2 = self.positions[index, 0], self.positions[index, 1]
        error = dynamics.distance_error(x1, x2, cfg.payload_length)
        if cfg.max_obstacles:
            obstacles = self.obstacles[index]
            gaps = dynamics.segment_clearance(x1[:, None], x2[:, None], obstacles[..., 0:2], obstacles[..., 2])
            clearance = np.where(self.present[index], gaps, np.inf).min(axis=1)
        else:
            clearance = np.full(x1.shape[0], np.inf)
        tol2 = cfg.goal_tolerance**2
        goal = dynamics.squared_distance(self.positions[index], self.targets[index]).max(axis=1) <= tol2
        return error, clearance, goal

    # ------------------------------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> None:
        """Advance every sub-environment with the ``(B, 2, 2)`` normalized accelerations (human, robot).

        Actions are projected onto the unit disc and scaled by ``a_max``; a speed above ``v_max`` after the
        step is projected back onto the ``v_max`` disc (:func:`hrc_env.dynamics.project_to_disc` for both).
        """
        cfg, rc = self.config, self.reward
        u = dynamics.project_to_disc(actions)
        a = u * self.a_max[None, :, None]
        start = self.positions.copy()
        positions, velocities = dynamics.step(self.positions, self.velocities, a, cfg.dt)
        self.positions[:] = positions
        self.velocities[:] = dynamics.project_to_disc(velocities, self.v_max)
        self.accelerations[:] = a
        self.t += 1
        error, clearance, goal = self._evaluate(slice(None))
        self.distance_error[:], self.min_clearance[:], self.goal_reached[:] = error, clearance, goal
        np.less(clearance, 0.0, out=self.collision)
        np.greater(np.abs(error), cfg.drop_distance, out=self.dropped)
        self.collided_ever |= self.collision
        self.dropped_ever |= self.dropped
        x1, x2, t1, t2 = self.positions[:, 0], self.positions[:, 1], self.targets[:, 0], self.targets[:, 1]
        costs = rewards.stage_costs(x1, x2, t1, t2, a[:, 0], a[:, 1], cfg)
        self.stage_cost[:, 0], self.stage_cost[:, 1] = costs
        phi = rewards.potential(x1, x2, t1, t2, rc)
        failed = self.collision | self.dropped
        steps_left = self.horizon - self.t + 1
        shared = rewards.v1_shared_reward(self.phi, phi, error, goal, failed, steps_left, rc, cfg)
        u_squared = dynamics.squared_norm(u)
        self.rewards[:, 0], self.rewards[:, 1] = rewards.v1_rewards(
            shared, (u_squared[:, 0], u_squared[:, 1]), failed, rc
        )
        self.phi[:] = phi
        magnitude = np.abs(error)
        self.error_sum += magnitude
        np.maximum(self.error_max, magnitude, out=self.error_max)
        np.minimum(self.clearance_min, clearance, out=self.clearance_min)
        self.effort_sum += np.sqrt(dynamics.squared_norm(a))
        self.path_sum += np.sqrt(dynamics.squared_distance(self.positions, start))
        self.weights[:, 2] = np.maximum(0.0, 1.0 - self.t * cfg.dt / cfg.episode_length)

    # ------------------------------------------------------------------------------------------ status
    @property
    def terminated(self) -> np.ndarray:
        """Goal reached, or a failure the config terminates on."""
        cfg = self.config
        out = self.goal_reached.copy()
        if cfg.terminate_on_collision:
            out |= self.collision
        if cfg.terminate_on_drop:
            out |= self.dropped
        return out

    def truncated(self, terminated: np.ndarray) -> np.ndarray:
        """The step budget is spent without termination."""
        return (self.t >= self.horizon) & ~terminated

    def observations(self, index: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Encode the observations of ``index`` into the ``(B, 2, n_obs)`` buffer and return the buffer."""
        out = self.obs[index] if isinstance(index, slice) else np.empty((len(index), *self.obs.shape[1:]), np.float32)
        encode_observations_batch(
            self.positions[index], self.velocities[index], self.targets[index], self.obstacles[index],
            self.present[index], self.distance_error[index], self.weights[index], out,
        )  # fmt: skip
        if not isinstance(index, slice):
            self.obs[index] = out
        return self.obs

    @property
    def safe(self) -> np.ndarray:
        """Neither a collision nor a drop so far in each sub-environment's episode."""
        return ~(self.collided_ever | self.dropped_ever)

    def metrics(self, index: np.ndarray) -> dict[str, np.ndarray]:
        """v1 episode metrics (:data:`~hrc_env.envs.v1.METRICS`) of the sub-environments ``index``."""
        cfg = self.config
        steps = self.t[index].astype(float)
        gap = np.sqrt(dynamics.squared_distance(self.positions[index], self.targets[index]))
        collided = self.clearance_min[index] < 0.0
        dropped = self.dropped_ever[index]
        out = {
            "goal_reached": np.all(gap <= cfg.goal_tolerance, axis=1).astype(float),
            "collision": collided.astype(float),
            "dropped": dropped.astype(float),
            "safe": (~collided & ~dropped).astype(float),
            "mean_distance_error": self.error_sum[index] / steps,
            "max_distance_error": self.error_max[index],
            "human_effort": self.effort_sum[index, 0] / steps,
            "robot_effort": self.effort_sum[index, 1] / steps,
            "min_clearance": self.clearance_min[index],
            "human_path_length": self.path_sum[index, 0],
            "robot_path_length": self.path_sum[index, 1],
            "final_time": steps * cfg.dt,
            "steps": steps,
        }
        return {key: out[key] for key in METRICS}
