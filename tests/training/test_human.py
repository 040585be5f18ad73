"""The learned human: distilled from the game human, written in the env's network format, and its CLI."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import training.cli.distill_human as distill_cli
from hrc_env.humans import GoalSeekingHuman, LearnedHuman, LearnedHumanV2, LearnedHumanV3
from hrc_env.observation import observation_size
from training.bc import BCConfig
from training.cli import main
from training.episodes import EpisodeDistribution, EpisodeRunner
from training.human import (
    FIDELITY_SEED,
    HUMAN_BC,
    HUMAN_NETWORK,
    HumanDistillConfig,
    distill_human,
    fidelity_markdown,
    human_demonstrations,
    partner_outcomes,
)
from training.policy import PolicyConfig

LEARNER = str(Path(__file__).resolve().parents[2] / "results" / "imitation" / "bc_mixed" / "policy.npz")


def test_a_tiny_distillation_writes_a_human_the_env_can_load(tmp_path):
    config = HumanDistillConfig(episodes=2, episodes_per_shard=1, learner=LEARNER, learner_fraction=0.5,
                                out=str(tmp_path / "human.npz"), work_dir=str(tmp_path / "work"))  # fmt: skip
    distribution = EpisodeDistribution(obstacles=(0, 1), humans=(("expert", 1.0),), max_steps=6)
    network = PolicyConfig(hidden=(8, 8), exclude=HUMAN_NETWORK.exclude)
    result = distill_human(config, distribution, network, BCConfig(epochs=2, val_fraction=0.25))
    # every sample is a converged step of one of the two 6-step episodes
    assert 0 < result.samples <= 12 and np.isfinite(result.best_val_loss)
    human = LearnedHuman(result.path)
    assert human.meta["samples"] == result.samples and human.meta["network"]["hidden"] == [8, 8]
    assert [layer[0].shape for layer in human.layers] == [(8, observation_size(3)), (8, 8), (2, 8)]
    obs = np.random.default_rng(0).normal(size=(5, observation_size(3)))
    actions = human.act_batch(obs)
    assert actions.shape == (5, 2) and np.all(np.isfinite(actions))
    again = distill_human(config, distribution, network, BCConfig(epochs=2, val_fraction=0.25))  # resumes: no new data
    assert again.samples == result.samples


def test_the_cli_passes_the_network_options(monkeypatch, tmp_path):
    seen = {}

    def fake(config, network, bc, runner):
        seen.update(config=config, network=network, bc=bc)
        return type("R", (), {"path": tmp_path / "h.npz", "samples": 0, "best_val_loss": 0.0})()

    monkeypatch.setattr(distill_cli, "distill_human", fake)
    assert main(["distill-human", "--hidden", "32", "16", "--activation", "relu", "--geometry", "--episodes", "3",
                 "--bc-epochs", "7", "--bc-batch-size", "64", "--seed", "5", "--learner", LEARNER,
                 "--out", str(tmp_path / "h.npz"), "--backend", "serial"]) == 0  # fmt: skip
    assert seen["network"] == PolicyConfig(hidden=(32, 16), activation="relu", exclude=HUMAN_NETWORK.exclude,
                                           geometry=True)  # fmt: skip
    assert seen["bc"] == dataclasses.replace(HUMAN_BC, epochs=7, batch_size=64)  # --seed is the data's, not BC's
    assert seen["config"].episodes == 3 and seen["config"].seed == 5
    main(["distill-human", "--learner", LEARNER, "--backend", "serial"])  # the shipped recipe by default
    assert seen["network"] == HUMAN_NETWORK and seen["bc"] == HUMAN_BC


def test_the_cli_refuses_bad_options(capsys):
    assert main(["distill-human", "--hidden", "0"]) == 2  # a user error: one line, exit code 2, nothing written
    assert "hidden must be one or more widths in [1, 4096]" in capsys.readouterr().err


def test_a_human_with_geometry_acts_as_its_cloned_network(tmp_path):
    from training.deploy.numpy import numpy_policy
    from training.policy import load_policy

    config = HumanDistillConfig(episodes=1, episodes_per_shard=1, learner_fraction=0.0, out=str(tmp_path / "h.npz"),
                                work_dir=str(tmp_path / "work"))  # fmt: skip
    distribution = EpisodeDistribution(obstacles=(1, 1), humans=(("expert", 1.0),), max_steps=5)
    network = PolicyConfig(hidden=(8,), exclude=HUMAN_NETWORK.exclude, geometry=True)
    result = distill_human(config, distribution, network, BCConfig(epochs=2, val_fraction=0.25))
    human = LearnedHuman(result.path)
    assert human.geometry == 3 and human.meta["network"]["geometry"]
    cloned = numpy_policy(load_policy(tmp_path / "work" / "bc" / "mlp-8-tanh-own_position-time_left-geometry"
                                      / "policy.pt"))  # fmt: skip
    obs = np.random.default_rng(0).normal(size=(6, observation_size(3))).astype(np.float32)
    np.testing.assert_allclose(human.act_batch(obs), cloned.act_batch(obs), atol=1e-5)
    with pytest.raises(ValueError, match="encoder must be empty"):
        distill_human(config, distribution, PolicyConfig(encoder=(8,)), BCConfig(epochs=1))


class CountingHuman(GoalSeekingHuman):
    """The goal seeker, counting its calls."""

    calls = 0

    def act(self, obs):
        CountingHuman.calls += 1
        return super().act(obs)


def test_partner_outcomes_run_each_robot_with_each_human_on_the_same_episodes():
    distribution = EpisodeDistribution(obstacles=(0, 1), humans=(("expert", 1.0),), max_steps=5)
    seeds = range(FIDELITY_SEED, FIDELITY_SEED + 2)
    rows = partner_outcomes({"game": None, "counting": CountingHuman()}, {"GNE expert": None}, seeds, distribution)
    assert [(r["robot"], r["human"], r["episodes"]) for r in rows] == [("GNE expert", "game", 2),
                                                                        ("GNE expert", "counting", 2)]  # fmt: skip
    assert CountingHuman.calls == 10  # two episodes of five steps, driven by the given human
    runner = EpisodeRunner(distribution)
    direct = [runner.run(distribution.draw(s), label=False).metrics for s in seeds]  # the game human: the default
    assert rows[0]["success"] == sum(m["success"] > 0.5 for m in direct)
    assert rows[0]["reached_goal"] == sum(m["reached_goal"] > 0.5 for m in direct)
    table = fidelity_markdown(rows)
    assert table.count("\n") == 4 and "| GNE expert | counting | 2 |" in table


@pytest.mark.parametrize(("name", "model"), [("learned_v2", LearnedHumanV2), ("learned_v3", LearnedHumanV3)])
def test_the_shipped_geometry_humans_load_and_drive_the_env(name, model):
    human = model()
    assert human.geometry == 3 and human.obs_dim == observation_size(3) and human.meta["network"]["geometry"]
    env = gym.make("hrc_env/PayloadCarry-v1", human=name)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(2))
    assert np.all(np.isfinite(obs))
    assert isinstance(env.unwrapped.human, model)


def test_dagger_for_the_human_labels_the_learned_humans_states_with_the_game_humans_actions():
    from hrc_env.humans import LEARNED_HUMAN_V2
    from training.human import human_shard

    distribution = EpisodeDistribution(obstacles=(1, 1), humans=(("expert", 1.0),), max_steps=6)
    seeds = range(FIDELITY_SEED, FIDELITY_SEED + 1)
    game = human_shard(distribution, seeds, LEARNER, 0.0, 0.0)
    taken_over = human_shard(distribution, seeds, LEARNER, 0.0, 0.0, human=str(LEARNED_HUMAN_V2), human_mix=1.0)
    for key in ("observations", "actions"):  # the game human always executes: the plain data
        np.testing.assert_allclose(taken_over[key], game[key], atol=1e-6)
    learned = human_shard(distribution, seeds, LEARNER, 0.0, 0.0, human=str(LEARNED_HUMAN_V2), human_mix=0.0)
    assert not np.allclose(learned["observations"], game["observations"], atol=1e-3)  # the learned human drove
    executed = LearnedHumanV2().act_batch(learned["observations"])
    assert not np.allclose(learned["actions"], executed, atol=1e-3)  # the labels are the game human's
    assert np.all(np.hypot(*learned["actions"].T) <= 1.0 + 1e-6)


def test_aggregation_adds_an_earlier_runs_data(tmp_path):
    distribution = EpisodeDistribution(obstacles=(0, 0), humans=(("expert", 1.0),), max_steps=4)
    common = {"episodes_per_shard": 1, "learner": LEARNER, "learner_fraction": 0.0}
    first = HumanDistillConfig(episodes=1, work_dir=str(tmp_path / "first"), **common)
    alone = human_demonstrations(first, distribution)
    second = HumanDistillConfig(episodes=1, seed=FIDELITY_SEED, work_dir=str(tmp_path / "second"),
                                aggregate=(str(tmp_path / "first"),), **common)  # fmt: skip
    both = human_demonstrations(second, distribution)
    assert len(both) == 2 * len(alone) and both.meta["aggregated"] == [str(tmp_path / "first")]
    np.testing.assert_array_equal(both.observations[len(alone) :], alone.observations)
    with pytest.raises(FileNotFoundError, match="aggregate: no distillation data"):
        HumanDistillConfig(aggregate=(str(tmp_path / "nothing"),), **common)


def test_a_work_folder_is_only_resumed_with_the_settings_that_made_it(tmp_path):
    distribution = EpisodeDistribution(obstacles=(0, 0), humans=(("expert", 1.0),), max_steps=3)
    common = {"episodes_per_shard": 1, "learner": LEARNER, "work_dir": str(tmp_path / "work")}
    human_demonstrations(HumanDistillConfig(episodes=1, learner_fraction=0.0, **common), distribution)
    more = human_demonstrations(HumanDistillConfig(episodes=2, learner_fraction=0.0, **common), distribution)
    assert len(set(more.episodes.tolist())) == 2  # more episodes of the same settings resume and add shards
    with pytest.raises(ValueError, match="holds data made with other settings"):
        human_demonstrations(HumanDistillConfig(episodes=1, learner_fraction=1.0, **common), distribution)
