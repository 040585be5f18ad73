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
    from training.labels import label_rollouts, load_labels, outcomes

    config, distribution, runner = build(LabelConfig, args), build_distribution(args), build(RunnerConfig, args)
    safety = build(SafetyFilterConfig, args, prefix=FILTER_PREFIX).to_dict() if args.safety_filter else None
    records = label_rollouts(config, distribution, runner, safety)
    summary, states = outcomes(records), len(load_labels(config.out))
    print(f"{len(records)} episodes (success {summary['success']:.1%}, goal {summary['reached_goal']:.1%}, "
          f"mean ‖a − a*‖ {summary['action_error']:.3f}), {states} labelled states -> {config.out}")  # fmt: skip
    return 0
