"""``hrc label``: roll out a controller and record the expert's action at every state it visits."""

from __future__ import annotations

import argparse
from typing import Any

from experts.experiment.runner import RunnerConfig
from experts.safety import SafetyFilterConfig
from training.cli.args import add_config, build
from training.cli.dagger import FILTER_PREFIX, add_filter
from training.cli.dataset import add_distribution, add_runner, build_distribution
from training.labels import LabelConfig


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The controller and seeds, the episodes, the filter and the runner."""
    add_config(parser, LabelConfig, defaults=defaults)
    text = "Roll out behind the safety filter (the labels stay the expert's). (default: False)"
    parser.add_argument("--safety-filter", action=argparse.BooleanOptionalAction, default=False, help=text)
    add_distribution(parser, defaults)
    add_filter(parser, defaults)
    add_runner(parser, defaults)


def run(args: argparse.Namespace) -> int:
    """Validate every config, then roll out (or resume) and print what was labelled."""
    import numpy as np

    from training.labels import label_rollouts, load_labels

    config, distribution, runner = build(LabelConfig, args), build_distribution(args), build(RunnerConfig, args)
    safety = build(SafetyFilterConfig, args, prefix=FILTER_PREFIX).to_dict() if args.safety_filter else None
    records = label_rollouts(config, distribution, runner, safety)
    demos = load_labels(config.out)
    success = np.mean([r.metrics["success"] for r in records])
    goal = np.mean([r.metrics["reached_goal"] for r in records])
    print(f"{len(records)} episodes (success {success:.1%}, goal {goal:.1%}), {len(demos)} labelled states -> "
          f"{config.out}")  # fmt: skip
    return 0
