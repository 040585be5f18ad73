"""``hrc export``: a policy checkpoint as ONNX, TorchScript and numpy exports."""

from __future__ import annotations

import argparse
from typing import Any

from training.cli.args import add_config, build
from training.deploy import ExportConfig, export


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~training.deploy.ExportConfig` (the checkpoint is positional)."""
    add_config(parser, ExportConfig, defaults=defaults)


def run(args: argparse.Namespace) -> int:
    """Validate, then write every format and print the paths."""
    config = build(ExportConfig, args)
    for name, path in export(config.policy, config.out, config.formats, config.obstacle_margin).items():
        print(f"{name}: {path}")
    return 0
