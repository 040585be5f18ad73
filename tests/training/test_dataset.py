"""Demonstrations: Minari round-trip, determinism across backends and workers, clear errors."""

from pathlib import Path

import minari
import numpy as np
import pytest

from hrc_env import ENV_ID
from training.data import load_demonstrations
from training.dataset import DatasetConfig, datasets_root, default_work_dir, generate, generate_shard
from training.episodes import STATUS, EpisodeDistribution, scenario_from_record

from .conftest import TINY

ROOT = str(Path(__file__).resolve().parents[2])


def test_minari_round_trip(tiny_dataset, minari_root):
    config, report = tiny_dataset
    assert report["episodes"] == 6 and report["steps"] > 6
    # throughput per worker (wall) and per CPU-second of the workers (the per-core rate on a shared machine)
    assert 0 < report["steps_per_s_per_worker"] < float("inf") and 0 < report["steps_per_cpu_s"] < float("inf")
    with datasets_root(minari_root):
        dataset = minari.load_dataset(config.dataset_id)  # offline, from the local root
    assert dataset.total_episodes == 6 and dataset.total_steps == report["steps"]
    assert dataset.spec.env_spec.id == ENV_ID
    meta = dataset.storage.metadata
    assert meta["hrc_env_id"] == ENV_ID and meta["hrc_env_version"] == 0
    assert meta["hrc_seeds"] == [0, 6] and "git" in meta["hrc_code_version"] and "episodes" in meta["hrc_generator"]
    episode_meta = list(dataset.storage.get_episode_metadata(dataset.episode_indices))
    assert [m["seed"] for m in episode_meta] == list(range(6))
    for episode, em in zip(dataset.iterate_episodes(), episode_meta, strict=True):
        spec = TINY.draw(em["seed"])
        T = len(episode)
        assert episode.observations.shape == (T + 1, 28) and episode.actions.shape == (T, 2)
        infos = episode.infos
        for key in (
            "expert_action",
            "human_action",
            "alpha",
            "beta",
            "solver_status",
            "solver_iterations",
            "solver_time",
            "solver_failed",
            "fallback",
        ):
            assert len(infos[key]) == T + 1, key
        assert infos["solver_status"][0] == STATUS["none"] and np.all(infos["solver_status"][1:] >= 0)
        # the expert's whole plan per step: its first robot input is the label, its first human input what the
        # game's human did; a step that lost the plan has none
        plans = infos["expert_plan"]
        assert plans.shape == (T + 1, 2, 10, 2) and np.isnan(plans[0]).all()
        kept = infos["solver_status"][1:] < STATUS["unrecovered"]
        np.testing.assert_allclose(plans[1:, 1, 0][kept], infos["expert_action"][1:][kept], atol=1e-6)
        assert np.isnan(plans[1:][~kept]).all()
        if spec.human == "expert":
            np.testing.assert_allclose(plans[1:, 0, 0][kept], infos["human_action"][1:][kept], atol=1e-6)
        np.testing.assert_array_equal(episode.actions, infos["expert_action"][1:])  # the expert drove
        np.testing.assert_allclose(infos["alpha"][1:], spec.alpha, rtol=1e-6)
        np.testing.assert_allclose(episode.observations[:, -3], spec.alpha, rtol=1e-6)
        # the scenario is recorded, so every episode can be replayed exactly
        scenario = scenario_from_record(em["options"]["scenario"])
        np.testing.assert_allclose(scenario.human_start, spec.scenario.human_start)
        np.testing.assert_allclose(scenario.obstacles, spec.scenario.obstacles)
        assert em["options"]["human"] == spec.human
    demos = load_demonstrations(config.dataset_id, root=minari_root)
    assert len(demos) == report["steps"] and demos.meta["seeds"] == [[0, 6]]


def test_same_seeds_same_data_whatever_backend_or_workers(tmp_path):
    distribution = EpisodeDistribution(obstacles=(0, 1), max_steps=6)
    serial = generate_shard(distribution, range(10, 14))["records"]
    config = DatasetConfig(
        dataset_id="hrc/test/pool-v0", seed=10, episodes=4, episodes_per_shard=1, distribution=distribution
    )
    generate(config, tmp_path / "work", backend="process", workers=2, progress=False, root=tmp_path / "root")
    pooled = load_demonstrations("hrc/test/pool-v0", root=tmp_path / "root")
    np.testing.assert_array_equal(pooled.observations, np.concatenate([r.observations[:-1] for r in serial]))
    np.testing.assert_array_equal(pooled.actions, np.concatenate([r.expert_actions for r in serial]))


def test_work_dir_of_another_config_and_existing_dataset_are_refused(tmp_path):
    work = tmp_path / "w"
    small = DatasetConfig(dataset_id="hrc/test/other-v0", episodes=1, distribution=EpisodeDistribution(max_steps=2))
    generate(small, work, backend="serial", progress=False, root=tmp_path / "r")
    with pytest.raises(ValueError, match="different config"):
        generate(
            DatasetConfig(
                dataset_id="hrc/test/other-v0",
                episodes=2,
                episodes_per_shard=1,
                distribution=EpisodeDistribution(max_steps=2),
            ),
            work,
            backend="serial",
            progress=False,
            root=tmp_path / "r",
        )
    with pytest.raises(FileExistsError, match="exists"):
        generate(small, work, backend="serial", progress=False, root=tmp_path / "r")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"episodes": 0}, "episodes"),
        ({"episodes_per_shard": 0}, "episodes_per_shard"),
        ({"dataset_id": "bad id"}, "dataset_id"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_dataset_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DatasetConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"obstacles": (0, 9)}, "obstacles"),
        ({"alpha": (0.0, 0.5)}, "alpha"),
        ({"humans": (("robot", 1.0),)}, "humans"),
        ({"alpha_set": (1.5,)}, "alpha_set"),
        ({"max_steps": 0}, "max_steps"),
        ({"paper_scenario": 4}, "paper_scenario"),
        ({"expert_margin": -0.1}, "expert_margin"),
    ],
)
def test_bad_distribution(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EpisodeDistribution(**kwargs)


def test_missing_dataset_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="hrc dataset"):
        load_demonstrations("hrc/test/nothing-v0", root=tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="not a Minari dataset"):
        load_demonstrations(tmp_path / "empty")


def test_episode_draw_is_a_function_of_the_seed():
    a, b = TINY.draw(123), TINY.draw(123)
    assert (a.alpha, a.beta, a.human) == (b.alpha, b.beta, b.human)
    np.testing.assert_array_equal(a.scenario.obstacles, b.scenario.obstacles)
    assert TINY.draw(124).alpha != a.alpha


def test_default_work_dir_is_a_cache_outside_the_working_tree(monkeypatch, tmp_path):
    monkeypatch.delenv("HRC_WORK_DIR", raising=False)
    default = default_work_dir("hrc/a/b-v0")
    assert default.name == "hrc_a_b-v0" and default.parent == Path.home() / ".cache" / "hrc_game" / "datasets"
    monkeypatch.setenv("HRC_WORK_DIR", str(tmp_path))
    assert default_work_dir("hrc/a/b-v0") == tmp_path / "hrc_a_b-v0"
