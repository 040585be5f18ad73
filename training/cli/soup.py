"""``hrc soup``: the weight average of policies fine-tuned from one network (:mod:`training.soup`)."""

from __future__ import annotations

import argparse
from typing import Any

from training.cli.args import add_config, build
from training.soup import SoupConfig, write_soup


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~training.soup.SoupConfig`."""
    add_config(parser, SoupConfig, defaults=defaults)


def run(args: argparse.Namespace) -> int:
    """Validate, average, write the checkpoint and its exports, and print its path."""
    print(write_soup(build(SoupConfig, args)))
    return 0
