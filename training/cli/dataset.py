"""``hrc dataset``: expert demonstrations over randomised scenarios, as a Minari dataset (sharded, resumable)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from experts.experiment.runner import RunnerConfig
from hrc_env.config import TaskConfig
from training.cli.args import add_config, build
from training.dataset import DatasetConfig, StorageConfig, default_work_dir, generate
from training.episodes import EpisodeDistribution


def add_distribution(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~training.episodes.EpisodeDistribution` (shared by dataset, dagger, evaluate)."""
    group = parser.add_argument_group("episodes")
    add_config(group, EpisodeDistribution, defaults=defaults, exclude=("config",))
    group.add_argument(
        "--max-obstacles",
        type=int,
        default=defaults.get("max_obstacles", TaskConfig.max_obstacles),
        metavar="INT",
        help="Obstacle slots of the task (TaskConfig.max_obstacles), in [0, 64]; a set policy takes any number. "
        "(default: %(default)s)",
    )


def build_distribution(args: argparse.Namespace) -> EpisodeDistribution:
    """The episode distribution of the options, on a task with ``--max-obstacles`` slots."""
    return build(EpisodeDistribution, args, config=TaskConfig(max_obstacles=args.max_obstacles))


def add_runner(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~experts.experiment.runner.RunnerConfig`."""
    add_config(parser.add_argument_group("parallel runner"), RunnerConfig, defaults=defaults)


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """What to generate, the episode distribution, the storage and the runner."""
    add_config(parser, DatasetConfig, defaults=defaults, exclude=("distribution",))
    add_distribution(parser, defaults)
    add_config(parser.add_argument_group("storage"), StorageConfig, defaults=defaults)
    add_runner(parser, defaults)


def run(args: argparse.Namespace) -> int:
    """Validate every config, then generate (or resume) the dataset and print its report."""
    config = build(DatasetConfig, args, distribution=build_distribution(args))
    storage, runner = build(StorageConfig, args), build(RunnerConfig, args)
    work = storage.work_dir or default_work_dir(config.dataset_id)
    report = generate(config, work, **runner.kwargs(), force=storage.force, root=storage.root)
    print(json.dumps(report, indent=2))
    return 0
