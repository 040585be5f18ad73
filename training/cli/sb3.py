"""``hrc sb3``: Stable-Baselines3 PPO or SAC for the robot, or parameter-sharing PPO for both agents (MARL)."""

from __future__ import annotations

import argparse
from typing import Any

from training.cli.args import add_config, build
from training.rl.envs import RLEnvConfig
from training.rl.sb3_baselines import SB3Config


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The run and the env."""
    add_config(parser, SB3Config, defaults=defaults)
    add_config(parser.add_argument_group("environment"), RLEnvConfig, defaults=defaults)


def run(args: argparse.Namespace) -> int:
    """Validate, then train (or continue from ``out/model.zip``)."""
    from training.rl.sb3_baselines import train_sb3

    print(f"model: {train_sb3(build(SB3Config, args), build(RLEnvConfig, args))}")
    return 0
