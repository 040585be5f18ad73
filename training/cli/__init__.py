"""The ``hrc`` command line: one entry point, thin commands over the packages.

Every command is a module of this package with ``add_arguments(parser, defaults)`` and ``run(args)``; only
the module of the command that runs is imported. Its options are generated from the config
dataclasses of the package that owns the logic (:mod:`training.cli.args`), so each default and its help text
live once, in the config class. A command with ``PRESETS`` takes ``--preset NAME``: a named set of defaults
(the shipped recipes), which any explicit option still overrides.

Errors: a user error (a bad option or value, a missing file) prints one line ``hrc <command>: error: …`` and
exits with status 2; ``--debug`` shows the traceback instead. Configs are validated before a command writes
anything.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from collections.abc import Sequence
from typing import Any, NoReturn

COMMANDS = {
    "simulate": "run a paper scenario with the game expert; write trajectories, metrics and the figure",
    "reproduce": "regenerate the paper's scenarios and Monte-Carlo table, and the studies beyond it",
    "dataset": "generate expert demonstrations as a Minari dataset",
    "train": "behaviour cloning of a torch policy",
    "dagger": "DAgger: aggregate expert labels on the learner's states and retrain",
    "label": "roll out a controller and record the expert's action at every state it visits",
    "evaluate": "closed-loop evaluation of controllers against the expert on held-out seeds",
    "export": "write a policy checkpoint as ONNX, TorchScript or numpy",
    "soup": "average the weights of policies fine-tuned from one network (a model soup)",
    "ppo": "PPO on the native vector env, from scratch or fine-tuning a cloned network",
    "sb3": "Stable-Baselines3 PPO or SAC for the robot, or parameter-sharing PPO for both agents",
    "distill-human": "distil the game expert's human side into the learned human model of the environments",
}
"""Command name → one-line help; each command is the module ``training.cli.<name>`` (``-`` read as ``_``)."""

USER_ERRORS = (ValueError, TypeError, FileNotFoundError, FileExistsError, ImportError)
"""Exceptions that mean a bad input (or a missing optional dependency), reported in one line."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``<prog>: error: <message>`` and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _module(command: str) -> Any:
    return importlib.import_module(f"training.cli.{command.replace('-', '_')}")


def _overview() -> Parser:
    parser = Parser(prog="hrc", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, text in COMMANDS.items():
        commands.add_parser(name, help=text, add_help=False)
    return parser


def build_parser(command: str, argv: Sequence[str] = ()) -> Parser:
    """The argument parser of one command, with the defaults of the ``--preset`` named in ``argv``."""
    module = _module(command)
    parser = Parser(prog=f"hrc {command}", description=COMMANDS[command])
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    presets: dict[str, dict[str, Any]] = getattr(module, "PRESETS", {})
    defaults: dict[str, Any] = {}
    if presets:
        probe = Parser(prog=f"hrc {command}", add_help=False)
        probe.add_argument("--preset", choices=sorted(presets))
        name = probe.parse_known_args(list(argv))[0].preset
        defaults = presets[name] if name else {}
        parser.add_argument(
            "--preset", choices=sorted(presets), help="start from a named set of defaults (options still override)"
        )
    module.add_arguments(parser, defaults)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hrc`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    words = [a for a in argv if a != "--debug"]
    if not words or words[0] not in COMMANDS:
        overview = _overview()
        if words and words[0] in ("-h", "--help"):
            overview.print_help()
            return 0
        overview.print_usage(sys.stderr)
        overview.exit(2, f"hrc: error: {'no command given' if not words else f'unknown command {words[0]!r}'}\n")
    command, rest = words[0], words[1:]
    try:
        args = build_parser(command, rest).parse_args(rest)
        return int(_module(command).run(args))
    except USER_ERRORS as error:
        if debug:
            traceback.print_exc()
        print(f"hrc {command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hrc {command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
