"""``hrc ppo``: PPO on the native vector env, from scratch or from a cloned network (with a demonstration loss)."""

from __future__ import annotations

import argparse
from typing import Any

from training.cli.args import add_config, build
from training.policy import PolicyConfig
from training.rl.envs import RLEnvConfig
from training.rl.ppo_config import PPOConfig
from training.rl.run import PPORunConfig

PRESETS: dict[str, dict[str, Any]] = {
    "scratch": {"total_steps": 4_000_000, "num_envs": 512, "curriculum_steps": 1_500_000, "shaping_gamma": 1.0},
    "finetune": {"total_steps": 10_000_000, "num_envs": 512, "init_log_std": -2.0, "lr": 1e-4, "bc_coef": 2.0,
                 "bc_decay": 0.9995, "critic_warmup": 20, "shaping_gamma": 1.0},
}  # fmt: skip
"""``scratch``: a new network with the curriculum; ``finetune``: from a cloned network (``--init``) with the
demonstration loss (``--dataset``), small exploration noise, a small learning rate and a critic warm-up. Both
are the recipes of the results page (:data:`training.rl.baselines.BASELINES`); both shape progress undiscounted
(``shaping_gamma`` 1: with the learner's discount, a robot that stalls earns as much as one that delivers)."""


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The run, the hyper-parameters, the env and the network of a new actor."""
    add_config(parser, PPORunConfig, defaults=defaults)
    add_config(parser.add_argument_group("PPO"), PPOConfig, defaults=defaults)
    add_config(parser.add_argument_group("environment"), RLEnvConfig, defaults=defaults)
    add_config(parser.add_argument_group("network (a new actor)"), PolicyConfig, defaults=defaults)


def run(args: argparse.Namespace) -> int:
    """Validate every config, then train (or resume)."""
    from training.rl.run import ppo

    run_config, config = build(PPORunConfig, args), build(PPOConfig, args)
    env, network = build(RLEnvConfig, args), build(PolicyConfig, args)
    rows = ppo(run_config, config, env, network)
    if rows:
        last = rows[-1]
        print(
            f"update {last['update']}: {last['steps']} steps, return {last['episode_return']:.2f}, "
            f"goal {last['episode_goal_reached']:.3f}, safe {last['episode_safe']:.3f} -> {run_config.out}"
        )
    return 0
