"""``hrc dagger``: DAgger, the expert labelling the states the learner visits, then retraining."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from experts.experiment.runner import RunnerConfig
from experts.safety import SafetyFilterConfig
from training.bc import BCConfig
from training.cli.args import add_config, build
from training.cli.dataset import add_distribution, add_runner, build_distribution
from training.cli.train import add_learning
from training.dagger import DaggerConfig, DaggerRunConfig
from training.policy import PolicyConfig

PRESETS: dict[str, dict[str, Any]] = {
    "filtered": {
        "safety_filter": True, "iterations": 2, "episodes": 300, "beta_mix": 0.3, "retrain_epochs": 60,
        "patience": 15, "lr_patience": 5,
    },
}  # fmt: skip
"""``filtered``: the schedule of the stored DAgger runs (rollouts behind the safety filter, 2 × 300 episodes)."""

FILTER_PREFIX = "filter_"
"""Prefix of the safety-filter options (``--filter-margin`` …)."""


def add_filter(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~experts.safety.SafetyFilterConfig` as ``--filter-…`` (the agent is the robot)."""
    group = parser.add_argument_group("safety filter")
    add_config(group, SafetyFilterConfig, prefix=FILTER_PREFIX, exclude=("agent",), defaults=defaults)


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """Start and output, the schedule, the episodes, the learner, the filter and the runner."""
    add_config(parser, DaggerRunConfig, defaults=defaults)
    add_config(parser.add_argument_group("schedule"), DaggerConfig, defaults=defaults, exclude=("distribution",))
    add_distribution(parser, defaults)
    add_learning(parser, defaults)
    add_filter(parser, defaults)
    add_runner(parser, defaults)


def run(args: argparse.Namespace) -> int:
    """Validate every config, then run (or resume) DAgger and print one line per iteration."""
    from training.dagger import run_dagger
    from training.data import load_demonstrations

    job = build(DaggerRunConfig, args)
    shield = build(SafetyFilterConfig, args, prefix=FILTER_PREFIX) if job.safety_filter else None
    config = build(DaggerConfig, args, distribution=build_distribution(args), safety_filter=shield)
    policy_config, bc_config, runner = build(PolicyConfig, args), build(BCConfig, args), build(RunnerConfig, args)
    demos = load_demonstrations(job.dataset, root=job.root)
    rows = run_dagger(
        demos, config, job.out, policy_config=policy_config, bc_config=bc_config, init=job.init, **runner.kwargs()
    )
    keys = ("iteration", "beta_mix", "samples", "policy_success", "policy_mean_distance_error", "expert_success",
            "expert_mean_distance_error")  # fmt: skip
    for row in rows:
        print(", ".join(f"{k}={row[k]:.4g}" if isinstance(row.get(k), float) else f"{k}={row.get(k)}" for k in keys))
    print(f"final policy: {Path(job.out) / f'iter{config.iterations}' / 'policy.pt'}")
    return 0
