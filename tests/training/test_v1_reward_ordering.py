"""The v1 reward ranks controllers as a researcher would: expert > behaviour cloning > zero action > yanking.

Held-out seeds of the evaluation range (:data:`training.evaluate.DEFAULT_EVAL_SEED`), 0-2 obstacles, the
goal-seeking or the virtual-target human. On the first 8 seeds the expert and the network have the same
outcomes and the network's tighter band keeps it level; over 16 the expert's fewer collisions show.
"""

import numpy as np
import pytest

from hrc_env.envs.v1 import PayloadCarryRobotEnvV1
from hrc_env.observation import PARTNER_POSITION
from hrc_env.registration import ENV_ID
from training.episodes import EpisodeDistribution
from training.evaluate import DEFAULT_EVAL_SEED

DISTRIBUTION = EpisodeDistribution(obstacles=(0, 2), humans=(("goal_seeking", 0.5), ("virtual_target", 0.5)))
BC_POLICY = "results/imitation/bc_mixed/policy.npz"


class Zero:
    def act(self, obs):
        return np.zeros(2)


class Yank:
    """Accelerate the robot straight away from the human at full strength from the first step."""

    def act(self, obs):
        away = -obs[PARTNER_POSITION].astype(float)
        return away / np.linalg.norm(away)


def mean_return(controller, seeds) -> float:
    returns = []
    for seed in seeds:
        spec = DISTRIBUTION.draw(seed)
        env = PayloadCarryRobotEnvV1(human=spec.human)
        obs, _ = env.reset(seed=seed, options=spec.options())
        if hasattr(controller, "reset"):
            controller.reset()
        total = 0.0
        while True:
            obs, reward, term, trunc, _ = env.step(np.asarray(controller.act(obs), dtype=np.float32))
            total += reward
            if term or trunc:
                break
        returns.append(total)
    return float(np.mean(returns))


def _controllers():
    from experts import GNEExpert
    from training.deploy import load_controller

    bc = load_controller(BC_POLICY, env_id=ENV_ID)  # trained on v0: v1 keeps its observation layout
    return {"expert": GNEExpert.paper("robot"), "bc": bc, "zero": Zero(), "yank": Yank()}


def _assert_ordering(seeds):
    returns = {name: mean_return(controller, seeds) for name, controller in _controllers().items()}
    assert returns["expert"] > returns["bc"] > returns["zero"] > returns["yank"], returns
    return returns


def test_expert_beats_bc_beats_zero_beats_yank_on_held_out_seeds():
    returns = _assert_ordering(range(DEFAULT_EVAL_SEED, DEFAULT_EVAL_SEED + 16))
    assert returns["expert"] > -30.0 and returns["yank"] < -140.0  # the documented scales


@pytest.mark.slow
def test_the_ordering_holds_on_more_seeds():
    _assert_ordering(range(DEFAULT_EVAL_SEED + 16, DEFAULT_EVAL_SEED + 80))
