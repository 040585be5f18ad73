"""The RL runs' episodes: final approaches and the hook that switches to them."""

from __future__ import annotations

import numpy as np
import pytest

from training.rl.envs import APPROACH_TURN, Curriculum, RLEnvConfig, make_vector_env


class _Run:
    def __init__(self, env) -> None:
        self.env = env


def test_final_approaches_take_their_share_of_the_updates_drawn_from_the_seed():
    config = RLEnvConfig(approach_share=0.25)
    draws = np.array([config.approach(3, update) for update in range(1, 2001)])
    assert 0.22 < draws.mean() < 0.28
    assert np.array_equal(draws, [config.approach(3, update) for update in range(1, 2001)])
    assert not np.array_equal(draws, [config.approach(4, update) for update in range(1, 2001)])
    assert not any(RLEnvConfig().approach(3, update) for update in range(1, 200))


def test_the_hook_starts_final_approaches_in_their_updates_and_the_full_distribution_in_the_others():
    config = RLEnvConfig(approach_share=0.5, humans=(("virtual_target", 1.0),))
    env = make_vector_env(config, 64)
    hook = Curriculum(config, seed=7)
    seen = set()
    for update in range(1, 9):
        hook({"update": update, "steps": 512.0 * update}, _Run(env))
        env.reset(seed=update)
        core = env.core
        gap = np.linalg.norm(core.targets[1] - core.p[1], axis=0)  # the robot's start-to-target distance
        approach = config.approach(7, update)
        seen.add(approach)
        source = env.episodes.sampler.scenario
        assert (source.heading_change == APPROACH_TURN) if approach else source.heading_change is None
        assert (gap.max() < 0.6) if approach else (np.median(gap) > 2.0), update
    assert seen == {True, False}


def test_approach_share_must_be_a_share():
    with pytest.raises(ValueError, match="approach_share"):
        RLEnvConfig(approach_share=1.5)
