"""PPO on the native vector env: it runs, it is deterministic, it resumes exactly, the demonstration loss pulls."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from hrc_env.observation import observation_size
from training.deploy import load_controller
from training.policy import PolicyConfig, make_policy
from training.rl.envs import Curriculum, RLEnvConfig, make_vector_env, set_game_workers
from training.rl.ppo import PPO, Demonstrations
from training.rl.ppo_config import PPOConfig

ENV = RLEnvConfig(humans=(("goal_seeking", 1.0), ("virtual_target", 1.0)), curriculum_steps=400)
TINY = PPOConfig(total_steps=8 * 16 * 3, num_envs=8, rollout_steps=16, epochs=2, minibatches=2,
                 critic_hidden=(16,), checkpoint_every=1, seed=3)  # fmt: skip


def actor(seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    policy = make_policy(observation_size(3), PolicyConfig(hidden=(16, 16)), {"env_id": "hrc_env/PayloadCarry-v1"})
    env = make_vector_env(ENV, 8)
    obs, _ = env.reset(seed=0)
    policy.set_normalization(obs)
    return policy


def run(out, config=TINY, demos=None, seed=0) -> tuple[PPO, list[dict]]:
    ppo = PPO(lambda: make_vector_env(ENV, config.num_envs), config, actor(seed), out, demos, Curriculum(ENV))
    return ppo, ppo.train()


def params(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def test_a_run_trains_logs_and_writes_a_deployable_policy(tmp_path):
    ppo, rows = run(tmp_path)
    assert [r["update"] for r in rows] == [1, 2, 3] and rows[-1]["steps"] == 8 * 16 * 3
    assert all(np.isfinite(r["policy_loss"]) and np.isfinite(r["value_loss"]) for r in rows)
    assert sum(r["episodes"] for r in rows) > 0 and np.isfinite(rows[0]["episode_return"])
    assert len(list(csv.DictReader((tmp_path / "log.csv").open()))) == 3
    deployed = load_controller(tmp_path / "policy.npz", env_id="hrc_env/PayloadCarry-v1")
    assert deployed.meta["rl"]["update"] == 3
    obs = ppo.obs[:4]
    np.testing.assert_allclose(deployed.act_batch(obs), ppo.actor(torch.as_tensor(obs)).detach().numpy(), atol=1e-5)


def test_the_same_seed_gives_the_same_run(tmp_path):
    a, _ = run(tmp_path / "a")
    b, _ = run(tmp_path / "b")
    for p, q in zip(params(a.actor), params(b.actor), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_an_interrupted_run_resumes_where_it_stopped(tmp_path):
    straight, _ = run(tmp_path / "straight")
    short = PPOConfig(**{**TINY.__dict__, "total_steps": 8 * 16 * 3})
    first = PPO(lambda: make_vector_env(ENV, 8), short, actor(), tmp_path / "resumed", None, Curriculum(ENV))
    first.train(max_updates=1)  # stop after one update, as a kill would (the checkpoint is every update)
    again = PPO(lambda: make_vector_env(ENV, 8), short, actor(), tmp_path / "resumed", None, Curriculum(ENV))
    assert again.resume() and again.update == 1
    again.train()
    for p, q in zip(params(straight.actor), params(again.actor), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    with pytest.raises(ValueError, match="another config"):
        PPO(lambda: make_vector_env(ENV, 8), PPOConfig(**{**TINY.__dict__, "lr": 1e-3}), actor(),
            tmp_path / "resumed").resume()  # fmt: skip


def test_the_demonstration_loss_pulls_the_actor_to_the_labels(tmp_path):
    env = make_vector_env(ENV, 8)
    obs, _ = env.reset(seed=1)
    demos = Demonstrations(np.repeat(obs, 8, axis=0), np.tile([[0.5, -0.5]], (64, 1)).astype(np.float32))
    config = PPOConfig(**{**TINY.__dict__, "bc_coef": 50.0, "lr": 3e-3, "anneal_lr": False})
    ppo, rows = run(tmp_path, config, demos)
    before = np.abs(actor()(torch.as_tensor(demos.observations)).detach().numpy() - demos.actions).mean()
    after = np.abs(ppo.actor(torch.as_tensor(demos.observations)).detach().numpy() - demos.actions).mean()
    assert after < 0.5 * before and rows[-1]["bc_loss"] > 0


def test_bad_configs_name_their_field():
    with pytest.raises(ValueError, match="minibatches must divide"):
        PPOConfig(num_envs=8, rollout_steps=16, minibatches=3)
    with pytest.raises(ValueError, match="gamma"):
        PPOConfig(gamma=0.0)
    with pytest.raises(ValueError, match="needs demonstrations"):
        PPO(lambda: make_vector_env(ENV, 8), PPOConfig(**{**TINY.__dict__, "bc_coef": 1.0}), actor(), "/nonexistent")


def test_the_deterministic_evaluation_is_logged_every_eval_every_updates(tmp_path):
    config = PPOConfig(**{**TINY.__dict__, "eval_every": 2, "eval_envs": 6})
    ppo = PPO(lambda: make_vector_env(ENV, 8), config, actor(), tmp_path, None, Curriculum(ENV),
              lambda n: make_vector_env(ENV, n))  # fmt: skip
    rows = ppo.train()
    assert np.isnan(rows[0]["eval_safe"]) and np.isfinite(rows[1]["eval_safe"]) and np.isfinite(rows[2]["eval_safe"])
    assert 0.0 <= rows[1]["eval_goal_reached"] <= 1.0 and rows[1]["eval_return"] < 0
    assert ppo.evaluate() == ppo.evaluate()  # the same seeds every time


def test_critic_warmup_leaves_the_actor_alone(tmp_path):
    config = PPOConfig(**{**TINY.__dict__, "critic_warmup": 2, "total_steps": 8 * 16 * 2})
    start = actor()
    ppo, rows = run(tmp_path, config)
    for p, q in zip(params(start), params(ppo.actor), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    assert rows[-1]["value_loss"] > 0


def test_a_noise_schedule_replaces_the_learnt_log_std(tmp_path):
    config = PPOConfig(**{**TINY.__dict__, "init_log_std": -1.0, "final_log_std": -3.0, "entropy": 0.5})
    assert [config.scheduled_log_std(k) for k in range(3)] == [-1.0, -2.0, -3.0]
    assert TINY.scheduled_log_std(1) is None  # no schedule: learnt
    _, rows = run(tmp_path, config)
    # each update samples with its scheduled noise, which the entropy bonus cannot move
    assert [r["log_std"] for r in rows] == pytest.approx([-1.0, -2.0, -3.0], abs=1e-6)
    learnt = PPOConfig(**{**TINY.__dict__, "init_log_std": -1.0, "entropy": 0.5})
    _, rows = run(tmp_path / "learnt", learnt)
    assert rows[-1]["log_std"] > -1.0  # without a schedule the entropy bonus widens the noise
    with pytest.raises(ValueError, match="final_log_std"):
        PPOConfig(final_log_std=5.0)


def test_a_run_beside_the_game_human_resumes_exactly(tmp_path):
    """The game human's experts carry warm starts: the checkpoint keeps them, so a resumed run is the same run."""
    env = RLEnvConfig(humans=(("game", 1.0), ("virtual_target", 1.0)), obstacles=1)
    config = PPOConfig(**{**TINY.__dict__, "num_envs": 4, "rollout_steps": 8, "total_steps": 4 * 8 * 3})
    vector = make_vector_env(env, 4)
    assert type(vector.human.models[0]).__name__ == "GameHuman"

    def trainer(out, workers=0):
        return PPO(lambda: make_vector_env(env, 4, game_workers=workers), config, actor(), out, None, Curriculum(env))

    straight = trainer(tmp_path / "straight")
    straight.train()
    first = trainer(tmp_path / "resumed", workers=2)  # solved in two worker processes, then resumed without
    first.train(max_updates=1)
    first.env.human.models[0].close()
    again = trainer(tmp_path / "resumed")
    assert again.resume() and again.update == 1
    set_game_workers(again.env, 0)
    again.train()
    for p, q in zip(params(straight.actor), params(again.actor), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_an_unknown_training_human_names_the_choices():
    with pytest.raises(ValueError, match="'game'"):
        RLEnvConfig(humans=(("gme", 1.0),))


@pytest.mark.parametrize(("field", "value"), [("bc_loss_space", "huber"), ("bc_loss_scale", 0.0),
                                              ("bc_loss_scale", 1.5)])  # fmt: skip
def test_a_bad_demonstration_loss_space_names_its_field(field, value):
    with pytest.raises(ValueError, match=field):
        PPOConfig(**{**TINY.__dict__, field: value})


def test_the_symlog_demonstration_loss_keeps_the_small_labels(tmp_path):
    """Labels of about 0.01: in the mixed space the actor comes much closer to them than with plain MSE."""
    env = make_vector_env(ENV, 8)
    obs, _ = env.reset(seed=1)
    demos = Demonstrations(np.repeat(obs, 8, axis=0), np.tile([[0.01, -0.005]], (64, 1)).astype(np.float32))
    start = actor()(torch.as_tensor(demos.observations)).detach().numpy()
    errors = {"start": np.linalg.norm(start - demos.actions, axis=1).mean() / np.linalg.norm(demos.actions[0])}
    for space in ("action", "mixed"):
        config = PPOConfig(**{**TINY.__dict__, "total_steps": 8 * 16 * 8, "bc_coef": 1.0, "lr": 3e-3,
                              "anneal_lr": False, "bc_loss_space": space})  # fmt: skip
        ppo, rows = run(tmp_path / space, config, demos)
        predicted = ppo.actor(torch.as_tensor(demos.observations)).detach().numpy()
        errors[space] = np.linalg.norm(predicted - demos.actions, axis=1).mean() / np.linalg.norm(demos.actions[0])
        assert rows[-1]["bc_loss"] > 0
    assert errors["mixed"] < 0.5 * errors["action"] < 0.5 * errors["start"], errors


def test_a_partner_aware_critic_reads_each_sub_environments_human(tmp_path):
    """``critic_partner``: the critic's input is the observation and the one-hot of its sub-environment's human
    (the mix's blocks), in the rollout, the bootstrap and every minibatch (rows ``t·B + b``); the actor is unchanged."""
    from training.rl.envs import partner_onehot

    env = make_vector_env(ENV, 8)
    onehot = partner_onehot(env)
    assert onehot.shape == (8, 2) and onehot.sum(1).tolist() == [1.0] * 8
    for column, block in enumerate(env.human.blocks):  # goal_seeking then virtual_target, 4 each
        assert len(block) == 4 and np.all(onehot[block, column] == 1.0)
    single = make_vector_env(RLEnvConfig(humans=(("virtual_target", 1.0),)), 3)
    assert partner_onehot(single).tolist() == [[1.0]] * 3

    config = PPOConfig(**{**TINY.__dict__, "critic_partner": True})
    ppo = PPO(lambda: make_vector_env(ENV, 8), config, actor(), tmp_path, None, Curriculum(ENV))
    assert ppo.critic.net[0].in_features == observation_size(3) + 2
    start = ppo.obs.copy()
    ppo.critic.set_normalization(ppo._critic_input(ppo.obs).numpy())
    batch, _ = ppo._rollout()
    np.testing.assert_array_equal(batch["obs"][:8].numpy(), start)  # row t·B + b: step t of sub-environment b
    rows = torch.arange(3 * 8, 5 * 8)
    inputs = ppo._critic_input(batch["obs"][rows], rows.numpy() % 8)
    np.testing.assert_array_equal(inputs[:, -2:].numpy(), onehot[rows.numpy() % 8])
    swapped = inputs.clone()
    swapped[:, -2:] = 1.0 - swapped[:, -2:]
    assert not torch.allclose(ppo.critic(inputs), ppo.critic(swapped))  # the values depend on the partner
    rows = ppo.train()
    assert len(rows) == 3 and all(np.isfinite(r["value_loss"]) for r in rows)
    again = PPO(lambda: make_vector_env(ENV, 8), config, actor(), tmp_path, None, Curriculum(ENV))
    assert again.resume() and again.update == 3  # the checkpoint holds the wider critic
