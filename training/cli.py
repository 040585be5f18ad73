"""The ``hrc`` command line: one entry point, thin commands over the packages.

Each command lives in the module that owns its logic and exposes ``register(parser)``, which adds its
arguments and sets ``func``; only the module of the command that runs is imported.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": (
        "experts.reproduction.simulate",
        "run a paper scenario with the game expert; write trajectories and the figure",
    ),
    "reproduce": ("experts.reproduction.reproduce", "regenerate the paper's scenarios and Monte-Carlo table"),
    "dataset": ("training.dataset", "generate expert demonstrations as a Minari dataset"),
    "train": ("training.bc", "behaviour cloning of a torch policy"),
    "dagger": ("training.dagger", "DAgger: aggregate expert labels on the learner's states and retrain"),
    "evaluate": ("training.evaluate", "closed-loop evaluation of a policy against the expert"),
    "export": ("training.deploy", "write a policy checkpoint as ONNX, TorchScript or numpy"),
}
"""Command name -> (module with ``register(parser)``, one-line help)."""


def _overview() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hrc", description=__doc__)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, text) in COMMANDS.items():
        commands.add_parser(name, help=text, add_help=False)
    return parser


def build_parser(command: str) -> argparse.ArgumentParser:
    """The argument parser of one command (importing only its module)."""
    module_name, text = COMMANDS[command]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        if error.name is not None and module_name.startswith(error.name):
            raise SystemExit(f"hrc {command}: not available in this version ({module_name} is missing)") from error
        raise
    parser = argparse.ArgumentParser(prog=f"hrc {command}", description=text)
    module.register(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hrc`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        _overview().parse_args(argv or ["--help"])  # prints the help or the "invalid choice" error, then exits
        return 2
    args = build_parser(argv[0]).parse_args(argv[1:])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
