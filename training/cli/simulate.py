"""``hrc simulate``: a paper scenario with the game expert for each α; trajectories, metrics and the figure."""

from __future__ import annotations

import argparse
from typing import Any

from experts.reproduction.simulate import SimulateConfig, simulate
from training.cli.args import add_config, build


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~experts.reproduction.simulate.SimulateConfig`."""
    add_config(parser, SimulateConfig, defaults=defaults)


def run(args: argparse.Namespace) -> int:
    """Validate the config, then simulate."""
    simulate(build(SimulateConfig, args))
    return 0
