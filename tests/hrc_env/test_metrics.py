"""Run metrics from trajectories: where an episode ended (``final_state``)."""

import gymnasium as gym
import numpy as np
import pytest

from hrc_env import ENV_ID
from hrc_env.metrics import final_state


def test_final_state_is_the_last_state_of_the_env():
    env = gym.make(ENV_ID, scenario=2)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.3, -0.2], dtype=np.float32))
    core = env.unwrapped.core
    trajectory = core.trajectory()
    got = final_state(trajectory)
    gaps = np.linalg.norm(trajectory.positions[-1] - trajectory.targets, axis=1)
    speeds = np.linalg.norm(trajectory.velocities[-1], axis=1)
    expected = {"human_final_gap": gaps[0], "robot_final_gap": gaps[1], "human_final_speed": speeds[0],
                "robot_final_speed": speeds[1]}  # fmt: skip
    assert got == pytest.approx(expected, rel=1e-12)
    assert speeds[1] > 0.1  # the robot has been accelerated: the speeds are the last state's, not the first's
