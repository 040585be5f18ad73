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
from hrc_env.sampling import ScenarioBatch


def _pair(array: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The x and y rows of a ``(2, ...)`` array (the points of :mod:`hrc_env.dynamics` as component tuples)."""
    return array[0], array[1]


class BatchCore:
    """State, step, v1 rewards, episode ends and metrics of ``num_envs`` sub-environments.

    Arrays keep the batch on the last axis, so that every operation runs over B contiguous numbers:
    ``p``, ``v`` and ``a`` are ``(2 agents, 2 axes, B)``, ``obstacles`` ``(3, K, B)`` (centre x, y, radius)
    with ``present`` ``(K, B)``; per-agent results are ``(2, B)``. :attr:`positions` and :attr:`velocities`
    are ``(B, 2, 2)`` views.

    Args:
        config: The task configuration.
        num_envs: B, the number of sub-environments.
        horizon: Truncation step budget T.
        reward: The v1 reward weights.
    """

    def __init__(self, config: TaskConfig, num_envs: int, horizon: int, reward: RewardV1Config) -> None:
        B, K = num_envs, config.max_obstacles
        self.config, self.num_envs, self.horizon, self.reward = config, B, horizon, reward
        self.a_max = config.a_max_array[:, None]
        self.v_max = config.v_max_array[:, None]
        self.p, self.v, self.a = np.zeros((2, 2, B)), np.zeros((2, 2, B)), np.zeros((2, 2, B))
        self.targets = np.zeros((2, 2, B))
        self.obstacles = np.zeros((3, K, B))
        self.present = np.zeros((K, B), dtype=bool)
        self.weights = np.zeros((3, B))  # α, β, fraction of the episode left (the observation's last entries)
        self.t = np.zeros(B, dtype=np.int64)
        self.phi = np.zeros(B)
        self.rewards = np.zeros((2, B))
        self.stage_cost = np.zeros((2, B))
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
        self.effort_sum, self.path_sum = np.zeros((2, B)), np.zeros((2, B))
        self.obs = np.zeros((2, observation_size(K), B), dtype=np.float32)

    @property
    def positions(self) -> np.ndarray:
        """``(B, 2, 2)`` positions (sub-env, agent, axis) [m], a view."""
        return self.p.transpose(2, 0, 1)

    @property
    def velocities(self) -> np.ndarray:
        """``(B, 2, 2)`` velocities [m/s], a view."""
        return self.v.transpose(2, 0, 1)

    # ------------------------------------------------------------------------------------------ episodes
    def load(self, index: np.ndarray, batch: ScenarioBatch, alpha: np.ndarray, beta: np.ndarray) -> None:
        """Start episodes in the sub-environments ``index`` from ``batch`` (one row each) and weights."""
        x0 = batch.x0.transpose(1, 2, 0)  # (agent, state entry, n)
        self.p[:, :, index], self.v[:, :, index] = x0[:, 0:2], x0[:, 2:4]
        self.targets[:, :, index] = batch.targets.transpose(1, 2, 0)
        self.obstacles[:, :, index] = batch.obstacles.transpose(2, 1, 0)
        self.present[:, index] = np.arange(self.config.max_obstacles)[:, None] < batch.n_obstacles
        self.weights[0, index], self.weights[1, index], self.weights[2, index] = alpha, beta, 1.0
        self.t[index] = 0
        self.rewards[:, index] = self.stage_cost[:, index] = 0.0
        self.error_sum[index] = self.error_max[index] = 0.0
        self.effort_sum[:, index] = self.path_sum[:, index] = 0.0
        p, targets = self.p[:, :, index], self.targets[:, :, index]
        error, clearance, goal = self._evaluate(p, targets, self.obstacles[:, :, index], self.present[:, index])
        self.distance_error[index], self.min_clearance[index], self.goal_reached[index] = error, clearance, goal
        self.clearance_min[index] = clearance
        self.collision[index] = self.collided_ever[index] = clearance < 0.0
        self.dropped[index] = self.dropped_ever[index] = np.abs(error) > self.config.drop_distance
        self.phi[index] = rewards.potential(_pair(p[0]), _pair(p[1]), _pair(targets[0]), _pair(targets[1]), self.reward)

    def _evaluate(
        self, p: np.ndarray, targets: np.ndarray, obstacles: np.ndarray, present: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance error, least exact segment clearance and goal flag of ``(2, 2, n)`` positions."""
        cfg = self.config
        x1, x2 = _pair(p[0]), _pair(p[1])
        error = dynamics.distance_error(x1, x2, cfg.payload_length)
        if present.shape[0]:
            gaps = dynamics.segment_clearance(x1, x2, (obstacles[0], obstacles[1]), obstacles[2])
            clearance = np.where(present, gaps, np.inf).min(axis=0)
        else:
            clearance = np.full(error.shape, np.inf)
        tol2 = cfg.goal_tolerance**2
        goal = (dynamics.squared_distance(x1, _pair(targets[0])) <= tol2) & (
            dynamics.squared_distance(x2, _pair(targets[1])) <= tol2
        )
        return error, clearance, goal

    # ------------------------------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> None:
        """Advance every sub-environment with the ``(2, 2, B)`` normalized accelerations (agent, axis, batch).

        Actions are projected onto the unit disc and scaled by ``a_max``; a speed above ``v_max`` after the
        step is projected back onto the ``v_max`` disc (:func:`hrc_env.dynamics.project_to_disc` for both).
        """
        cfg, rc = self.config, self.reward
        ux, uy = dynamics.project_to_disc((actions[:, 0], actions[:, 1]))  # (agent, B) each
        self.a[:, 0], self.a[:, 1] = ux * self.a_max, uy * self.a_max
        start = self.p.copy()
        self.p[:], velocity = dynamics.step(self.p, self.v, self.a, cfg.dt)
        self.v[:, 0], self.v[:, 1] = dynamics.project_to_disc((velocity[:, 0], velocity[:, 1]), self.v_max)
        self.t += 1
        error, clearance, goal = self._evaluate(self.p, self.targets, self.obstacles, self.present)
        self.distance_error[:], self.min_clearance[:], self.goal_reached[:] = error, clearance, goal
        np.less(clearance, 0.0, out=self.collision)
        np.greater(np.abs(error), cfg.drop_distance, out=self.dropped)
        self.collided_ever |= self.collision
        self.dropped_ever |= self.dropped
        x1, x2, t1, t2 = _pair(self.p[0]), _pair(self.p[1]), _pair(self.targets[0]), _pair(self.targets[1])
        costs = rewards.stage_costs(x1, x2, t1, t2, _pair(self.a[0]), _pair(self.a[1]), cfg)
        self.stage_cost[0], self.stage_cost[1] = costs
        phi = rewards.potential(x1, x2, t1, t2, rc)
        failed = self.collision | self.dropped
        shared = rewards.v1_shared_reward(
            self.phi, phi, error, goal, failed, self.horizon - self.t + 1, rc, cfg, clearance
        )
        u_squared = ux * ux + uy * uy
        self.rewards[0], self.rewards[1] = rewards.v1_rewards(shared, (u_squared[0], u_squared[1]), failed, rc)
        self.phi[:] = phi
        magnitude = np.abs(error)
        self.error_sum += magnitude
        np.maximum(self.error_max, magnitude, out=self.error_max)
        np.minimum(self.clearance_min, clearance, out=self.clearance_min)
        self.effort_sum += np.sqrt(dynamics.squared_norm((self.a[:, 0], self.a[:, 1])))
        self.path_sum += np.sqrt(dynamics.squared_distance((self.p[:, 0], self.p[:, 1]), (start[:, 0], start[:, 1])))
        self.weights[2] = np.maximum(0.0, 1.0 - self.t * cfg.dt / cfg.episode_length)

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

    def observations(self, index: np.ndarray | None = None) -> np.ndarray:
        """Encode into the ``(2, n_obs, B)`` float32 buffer (only the sub-environments ``index`` if given).

        Returns:
            The buffer.
        """
        if index is None:
            encode_observations_batch(
                self.p, self.v, self.targets, self.obstacles, self.present, self.distance_error, self.weights, self.obs
            )
        elif index.size:
            part = np.empty((*self.obs.shape[:2], index.size), dtype=np.float32)
            encode_observations_batch(
                self.p[:, :, index], self.v[:, :, index], self.targets[:, :, index], self.obstacles[:, :, index],
                self.present[:, index], self.distance_error[index], self.weights[:, index], part,
            )  # fmt: skip
            self.obs[:, :, index] = part
        return self.obs

    @property
    def safe(self) -> np.ndarray:
        """Neither a collision nor a drop so far in each sub-environment's episode."""
        return ~(self.collided_ever | self.dropped_ever)

    def metrics(self, index: np.ndarray) -> dict[str, np.ndarray]:
        """v1 episode metrics (:data:`~hrc_env.envs.v1.METRICS`) of the sub-environments ``index``."""
        cfg = self.config
        steps = self.t[index].astype(float)
        p, targets = self.p[:, :, index], self.targets[:, :, index]
        gap = np.sqrt(dynamics.squared_distance((p[:, 0], p[:, 1]), (targets[:, 0], targets[:, 1])))
        collided = self.clearance_min[index] < 0.0
        dropped = self.dropped_ever[index]
        out = {
            "goal_reached": np.all(gap <= cfg.goal_tolerance, axis=0).astype(float),
            "collision": collided.astype(float),
            "dropped": dropped.astype(float),
            "safe": (~collided & ~dropped).astype(float),
            "mean_distance_error": self.error_sum[index] / steps,
            "max_distance_error": self.error_max[index],
            "human_effort": self.effort_sum[0, index] / steps,
            "robot_effort": self.effort_sum[1, index] / steps,
            "min_clearance": self.clearance_min[index],
            "human_path_length": self.path_sum[0, index],
            "robot_path_length": self.path_sum[1, index],
            "final_time": steps * cfg.dt,
            "steps": steps,
        }
        return {key: out[key] for key in METRICS}
