"""v0 is frozen: a few episodes' returns, final states and metrics pinned to literal values.

The literals were computed with the v0 engine before any later version shared it; a change of any RNG
stream, reward term or info key of v0 shows up here.
"""

import numpy as np
import pytest

from hrc_env import TaskConfig, payload_carry_v0
from hrc_env.envs.robot import PayloadCarryRobotEnv

NO_FAILURE = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)


def _parallel_episode(scenario, seed, config=None):
    env = payload_carry_v0.parallel_env(scenario=scenario, config=config, alpha=(0.05, 0.5))
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    returns, steps = np.zeros(2), 0
    while env.agents:
        obs, rewards, _, _, infos = env.step({a: rng.uniform(-0.3, 0.3, 2) for a in env.agents})
        returns += (rewards["human"], rewards["robot"])
        steps += 1
    final = env.core.positions[env.core.t].ravel()
    return steps, returns, final, obs["robot"][:13], infos["robot"]["episode"]


PARALLEL = [
    (
        (None, 3, None),
        18,
        [-1083.538187892745, -43365.71019901658],
        [-3.9233615065551497, 5.993900370732785, -4.072411987390164, 2.4822886145461354],
        {"dropped": 1.0, "final_time": 1.8, "robot_effort": 5.3953450229214415, "min_clearance": 2.439430588902727},
    ),
    (
        (2, 0, None),
        6,
        [-764.8444074561673, -28199.856823240603],
        [-1.3944560478790593, 6.524668337407858, -3.7083621228714683, 3.745677542868423],
        {"dropped": 1.0, "mean_distance_error": 0.3092228429748094, "human_path_length": 0.11542856785015007},
    ),
    (
        (None, 7, NO_FAILURE),
        100,
        [-17774.15169093095, -956049656.9382565],
        [9.66800528482491, 7.723713024814252, -7.113823959717191, 7.541028095471781],
        {"collided": 1.0, "min_clearance": -0.5703038706515302, "max_distance_error": 13.782823557923066},
    ),
]


@pytest.mark.parametrize(("args", "steps", "returns", "final", "metrics"), PARALLEL)
def test_parallel_v0_episodes_are_pinned(args, steps, returns, final, metrics):
    got_steps, got_returns, got_final, _, got_metrics = _parallel_episode(*args)
    assert got_steps == steps
    np.testing.assert_allclose(got_returns, returns, rtol=1e-12)
    np.testing.assert_allclose(got_final, final, rtol=1e-12, atol=1e-12)
    for key, value in metrics.items():
        assert got_metrics[key] == pytest.approx(value, rel=1e-12)
    assert sorted(got_metrics) == sorted(
        ["collided", "collision_free", "dropped", "final_time", "human_effort", "human_path_length",
         "max_distance_error", "mean_distance_error", "min_clearance", "reached_goal", "robot_effort",
         "robot_path_length", "steps"]
    )  # fmt: skip


def test_parallel_v0_observation_is_pinned():
    *_, obs, _ = _parallel_episode(None, 3)
    expected = [-4.072412014007568, 2.4822885990142822, 2.352186441421509, -1.342513918876648, 0.14905047416687012,
                3.5116117000579834, -2.368511438369751, 1.6533175706863403, 8.853482246398926, -2.479308843612671,
                6.133982181549072, -1.2126920223236084, 0.5147735476493835]  # fmt: skip
    np.testing.assert_array_equal(obs, np.array(expected, dtype=np.float32))


@pytest.mark.parametrize(
    ("scenario", "seed", "human", "steps", "ret", "final"),
    [
        (None, 11, "virtual_target", 7, -18352.40977616604,
         [-1.5576126226864215, -3.5462986310651807, -1.6927810742810996, -1.1840422385313705]),
        (3, 5, "goal_seeking", 16, -2790.8918686378643,
         [0.0761183813318334, 5.753417584298569, -0.7046795335904403, 2.9203592514557557]),
        (None, 2, None, 12, -1752.0152845091723,
         [-4.60737639451509, -1.1667313388005742, -1.6762021508841456, 0.009574440439777038]),
    ],
)  # fmt: skip
def test_robot_v0_episodes_are_pinned(scenario, seed, human, steps, ret, final):
    env = PayloadCarryRobotEnv(scenario=scenario, human=human)
    env.reset(seed=seed)
    total, n = 0.0, 0
    while True:
        _, reward, term, trunc, info = env.step(np.array([0.1, -0.05], dtype=np.float32))
        total += reward
        n += 1
        if term or trunc:
            break
    assert n == steps and total == pytest.approx(ret, rel=1e-12)
    np.testing.assert_allclose(env.core.positions[env.core.t].ravel(), final, rtol=1e-12, atol=1e-12)
    assert {"distance_error", "min_clearance", "collision", "dropped", "success", "t", "episode"} <= set(info)
