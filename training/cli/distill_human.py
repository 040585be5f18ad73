"""``hrc distill-human``: the game expert's human side cloned into the learned human of the environments."""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

from experts.experiment.runner import RunnerConfig
from training.bc import BCConfig
from training.cli.args import add_config, build
from training.cli.dataset import add_runner
from training.human import HUMAN_BC, HUMAN_NETWORK, HumanDistillConfig, distill_human
from training.policy import PolicyConfig


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The data, the output, the network (an MLP) and its cloning (by default the shipped recipe), the runner."""
    add_config(parser, HumanDistillConfig, defaults=defaults)
    network = {"hidden": HUMAN_NETWORK.hidden, "activation": HUMAN_NETWORK.activation, **defaults}
    add_config(
        parser.add_argument_group("network"), PolicyConfig, defaults=network, exclude=("exclude", "encoder")
    )  # the learned human's format is an MLP (with the geometry features or without)
    add_config(parser.add_argument_group("behaviour cloning"), BCConfig, prefix="bc_",
               defaults=dataclasses.asdict(HUMAN_BC), exclude=("device", "tensorboard"))  # fmt: skip
    add_runner(parser, defaults)


def run(args: argparse.Namespace) -> int:
    """Validate, then generate, train and write the network."""
    network = build(PolicyConfig, args, exclude=HUMAN_NETWORK.exclude)
    bc = build(BCConfig, args, prefix="bc_")
    result = distill_human(build(HumanDistillConfig, args), network=network, bc=bc, runner=build(RunnerConfig, args))
    print(json.dumps({"path": str(result.path), "samples": result.samples, "best_val_loss": result.best_val_loss}))
    return 0
