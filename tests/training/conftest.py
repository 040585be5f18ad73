"""Shared fixtures: a tiny expert dataset in a temporary Minari root (generated once per test run)."""

import pytest

from training.dataset import DatasetConfig, generate
from training.episodes import EpisodeDistribution

TINY = EpisodeDistribution(obstacles=(0, 1), max_steps=12)


@pytest.fixture(scope="session")
def minari_root(tmp_path_factory):
    return tmp_path_factory.mktemp("minari")


TINY_CONFIG = DatasetConfig(dataset_id="hrc/test/tiny-v0", episodes=6, episodes_per_shard=3, distribution=TINY)
"""Six short expert episodes (seeds 0..5) in two shards."""


@pytest.fixture(scope="session")
def tiny_work_dir(tmp_path_factory):
    """The shard store of the tiny dataset (copy it before writing to it)."""
    return tmp_path_factory.mktemp("work")


@pytest.fixture(scope="session")
def tiny_dataset(minari_root, tiny_work_dir):
    """:data:`TINY_CONFIG` as the Minari dataset ``hrc/test/tiny-v0`` in ``minari_root``; returns (config, report)."""
    report = generate(TINY_CONFIG, tiny_work_dir, backend="serial", progress=False, root=minari_root)
    return TINY_CONFIG, report
