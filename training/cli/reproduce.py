"""``hrc reproduce``: the paper's scenarios 1–3 and its Monte-Carlo table, and the studies beyond it."""

from __future__ import annotations

import argparse
from typing import Any

from experts.reproduction.reproduce import ReproduceConfig, reproduce
from training.cli.args import add_config, build


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~experts.reproduction.reproduce.ReproduceConfig` (the task is the paper's)."""
    add_config(parser, ReproduceConfig, defaults=defaults, exclude=("task",))


def run(args: argparse.Namespace) -> int:
    """Validate the config, then run its parts."""
    reproduce(build(ReproduceConfig, args))
    return 0
