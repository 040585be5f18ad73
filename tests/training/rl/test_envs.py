"""The RL runs' episodes: the curricula, final approaches and the hook that switches to them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from training.rl.envs import (
    APPROACH_TRAVEL,
    APPROACH_TURN,
    FULL_TRAVEL,
    NEAR_TRAVEL,
    Curriculum,
    RLEnvConfig,
    make_vector_env,
)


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


def test_obstacle_weights_reach_the_training_episodes_and_the_final_approaches():
    config = RLEnvConfig(obstacle_weights=(1.0, 1.0, 1.0, 5.0), humans=(("virtual_target", 1.0),))
    assert config.sampler(0).count_weights == config.approach_sampler().count_weights == (1.0, 1.0, 1.0, 5.0)
    env = make_vector_env(config, 400)
    env.reset(seed=3)
    counts = env.core.present.sum(axis=0)  # (K, B) presence of the slots
    assert 0.5 < np.mean(counts == 3) < 0.75  # 5/8 of the episodes, against a uniform 1/4
    staged = RLEnvConfig(obstacle_weights=(1.0, 0.0, 2.0, 1.0), curriculum_steps=1000)
    np.testing.assert_allclose(staged.sampler(600).count_probabilities(), [1 / 3, 0.0, 2 / 3])  # stage: 0–2


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"obstacle_weights": (1.0, 1.0)}, "obstacles \\+ 1 = 4 entries"),
     ({"obstacle_weights": (1.0, -1.0), "obstacles": 1}, r"\[0, inf\)"),
     ({"obstacle_weights": (0.0, 1.0, 1.0, 1.0), "curriculum_steps": 10}, r"obstacle_weights\[0\]")],
)  # fmt: skip
def test_obstacle_weights_validation_names_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RLEnvConfig(**kwargs)


def test_the_clearance_cost_reaches_the_training_envs_reward():
    config = RLEnvConfig(clearance_weight=0.5, clearance_margin=0.2, humans=(("virtual_target", 1.0),))
    assert (config.reward.clearance_weight, config.reward.clearance_margin) == (0.5, 0.2)
    assert RLEnvConfig().reward.clearance_weight == 0.0  # v1's reward by default
    env = make_vector_env(config, 8)
    assert env.episodes.core.reward == config.reward
    with pytest.raises(ValueError, match=r"clearance_weight must be in \[0.0, 100.0\]"):
        RLEnvConfig(clearance_weight=-1.0)
    with pytest.raises(ValueError, match=r"clearance_margin must be in \(0, 1\] m"):
        RLEnvConfig(clearance_margin=0.0)


def test_approach_share_must_be_a_share():
    with pytest.raises(ValueError, match="approach_share"):
        RLEnvConfig(approach_share=1.5)


def test_the_reverse_curriculum_widens_from_final_approaches_to_the_full_distribution():
    config = RLEnvConfig(curriculum_steps=1000, curriculum_start="approach")
    first, middle, last = config.sampler(0), config.sampler(500), config.sampler(1000)
    assert first.travel == pytest.approx(APPROACH_TRAVEL) and first.heading_change == pytest.approx(APPROACH_TURN)
    assert first.max_count == 0
    # geometric in the travel: halfway is the geometric mean of both ends
    expected = [math.sqrt(a * b) for a, b in zip(APPROACH_TRAVEL, FULL_TRAVEL, strict=True)]
    assert middle.travel == pytest.approx(expected)
    assert middle.heading_change == pytest.approx((APPROACH_TURN[0] / 2, math.sqrt(APPROACH_TURN[1] * math.pi)))
    assert middle.max_count == 2  # one obstacle more per quarter of the ramp (K = 3)
    assert last.travel == FULL_TRAVEL and last.heading_change is None and last.max_count == 3
    assert RLEnvConfig(curriculum_steps=1000).sampler(0).travel == NEAR_TRAVEL  # the default start


def test_the_reverse_curriculum_starts_its_episodes_near_the_targets_and_ends_far_from_them():
    config = RLEnvConfig(curriculum_steps=10_000, curriculum_start="approach", humans=(("virtual_target", 1.0),))
    env = make_vector_env(config, 64)
    hook = Curriculum(config)
    gaps = []
    for steps in (0, 10_000):
        hook({"update": 1, "steps": float(steps)}, _Run(env))
        env.reset(seed=1)
        core = env.core
        gaps.append(np.linalg.norm(core.targets[0] - core.p[0], axis=0))  # the human's start-to-target distance
    assert gaps[0].max() <= APPROACH_TRAVEL[1] + 1e-9
    assert gaps[1].min() >= FULL_TRAVEL[0] - 1e-9


def test_curriculum_start_must_be_a_known_start():
    with pytest.raises(ValueError, match="curriculum_start"):
        RLEnvConfig(curriculum_start="far")  # type: ignore[arg-type]
