"""Shared fixtures: a tiny expert dataset in a temporary Minari root (generated once per session)."""

import pytest

from training.dataset import DatasetConfig, generate
from training.episodes import EpisodeDistribution

TINY = EpisodeDistribution(obstacles=(0, 1), max_steps=12)


@pytest.fixture(scope="session")
def minari_root(tmp_path_factory):
    return tmp_path_factory.mktemp("minari")


@pytest.fixture(scope="session")
def tiny_dataset(minari_root, tmp_path_factory):
    """Six short expert episodes (seeds 0..5) as the Minari dataset ``hrc/test/tiny-v0``; returns (id, report)."""
    config = DatasetConfig(dataset_id="hrc/test/tiny-v0", episodes=6, episodes_per_shard=3, distribution=TINY)
    report = generate(config, tmp_path_factory.mktemp("work"), backend="serial", progress=False, root=minari_root)
    return config, report
