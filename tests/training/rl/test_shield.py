"""Shield distillation: the targets are the safety filter's actions, and the loss moves the actor toward them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from experts.safety import PASSED, SafetyFilter
from tests.training.rl.test_ppo import TINY, actor
from training.rl.envs import Curriculum, RLEnvConfig, make_vector_env
from training.rl.ppo import PPO
from training.rl.ppo_config import PPOConfig
from training.rl.shield import ShieldTargets

THREE = RLEnvConfig(humans=(("virtual_target", 1.0),), obstacle_weights=(0.0, 0.0, 0.0, 1.0))


def _states(n_steps: int = 12, seed: int = 0) -> np.ndarray:
    """Robot observations of three-obstacle episodes under random actions."""
    env = make_vector_env(THREE, 16)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = [obs]
    for _ in range(n_steps):
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, (16, 2)).astype(np.float32))
        rows.append(obs)
    return np.concatenate(rows)


def _unit_actions(n: int, seed: int) -> np.ndarray:
    angle = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, n)
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


def test_the_targets_are_the_filters_actions_where_it_changes_them():
    obs = _states()
    mean = _unit_actions(len(obs), 1)  # full-scale actions in every direction: some head into obstacles
    targets, mask = ShieldTargets()(obs, mean)
    assert mask.any() and (~mask).any()
    reference = SafetyFilter()
    for i in range(len(obs)):
        action = reference.filter(obs[i], mean[i])
        assert mask[i] == (reference.last_status != PASSED)
        np.testing.assert_allclose(targets[i], action if mask[i] else mean[i], atol=1e-6)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"obs must be \(N, obs_dim\) and mean \(N, 2\)"):
        ShieldTargets()(np.zeros((3, 28)), np.zeros((2, 2)))


def test_a_negative_weight_names_its_field():
    with pytest.raises(ValueError, match=r"shield_coef must be in \[0.0, 10000.0\]"):
        PPOConfig(shield_coef=-1.0)


def _distance_to_the_filter(policy: torch.nn.Module, obs: np.ndarray) -> float:
    """Mean ‖μ(s) − f(s, μ(s))‖ over ``obs``: how far the actor's actions are from the filter's safe ones."""
    with torch.no_grad():
        mean = policy(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    targets, _ = ShieldTargets()(obs, mean)
    return float(np.linalg.norm(mean - targets, axis=1).mean())


def test_the_shield_loss_moves_the_actor_toward_the_filters_actions(tmp_path):
    base = {**TINY.__dict__, "lr": 3e-3, "anneal_lr": False, "total_steps": 8 * 16 * 8}
    runs = {}
    for name, coef in (("plain", 0.0), ("shield", 100.0)):
        config = PPOConfig(**{**base, "shield_coef": coef})
        ppo = PPO(lambda c=config: make_vector_env(THREE, c.num_envs), config, actor(), tmp_path / name, None,
                  Curriculum(THREE))  # fmt: skip
        runs[name] = (ppo, ppo.train())
    shield_rows, plain_rows = runs["shield"][1], runs["plain"][1]
    assert all("shield_loss" not in r and "shield_fraction" not in r for r in plain_rows)
    assert all(0.0 < r["shield_fraction"] <= 1.0 for r in shield_rows)
    assert any(r["shield_loss"] > 0 for r in shield_rows)
    obs = _states(seed=5)
    # on states of other episodes the shielded actor is about 0.6× as far from the filter's actions
    assert _distance_to_the_filter(runs["shield"][0].actor, obs) < 0.75 * _distance_to_the_filter(
        runs["plain"][0].actor, obs
    )
