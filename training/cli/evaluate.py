"""``hrc evaluate``: controllers against the expert on the same held-out episodes, with paired tests."""

from __future__ import annotations

import argparse
from typing import Any

from experts.experiment.runner import RunnerConfig
from experts.safety import SafetyFilterConfig
from training.cli.args import add_config, build
from training.cli.dagger import FILTER_PREFIX, add_filter
from training.cli.dataset import add_distribution, add_runner, build_distribution
from training.evaluate import EvaluateConfig

PRESETS: dict[str, dict[str, Any]] = {
    "test600": {"episodes": 600, "seed": 1_000_000, "safety_filter": True, "baseline": True},
}
"""``test600``: the stored evaluation (``results/imitation/evaluation_test600.json``), given the policies."""


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """Controllers and seeds, the episodes, the filter and the runner."""
    add_config(parser, EvaluateConfig, defaults=defaults)
    add_distribution(parser, defaults)
    add_filter(parser, defaults)
    add_runner(parser, defaults)


def run(args: argparse.Namespace) -> int:
    """Validate every config, then evaluate."""
    from training.evaluate import evaluate

    config, distribution = build(EvaluateConfig, args), build_distribution(args)
    shield, runner = build(SafetyFilterConfig, args, prefix=FILTER_PREFIX), build(RunnerConfig, args)
    evaluate(config, distribution, shield, runner)
    return 0
