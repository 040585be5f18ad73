"""``hrc distill-human``: the game expert's human side cloned into the learned human of the environments."""

from __future__ import annotations

import argparse
import json
from typing import Any

from experts.experiment.runner import RunnerConfig
from training.cli.args import add_config, build
from training.cli.dataset import add_runner
from training.human import HumanDistillConfig, distill_human


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The data, the output and the runner (the network and its training are the shipped recipe)."""
    add_config(parser, HumanDistillConfig, defaults=defaults)
    add_runner(parser, defaults)


def run(args: argparse.Namespace) -> int:
    """Validate, then generate, train and write the network."""
    result = distill_human(build(HumanDistillConfig, args), runner=build(RunnerConfig, args))
    print(json.dumps({"path": str(result.path), "samples": result.samples, "best_val_loss": result.best_val_loss}))
    return 0
