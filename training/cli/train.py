"""``hrc train``: behaviour cloning of the α-conditioned MLP policy on expert demonstrations."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

from training.bc import PRESETS, BCConfig, TrainConfig
from training.cli.args import add_config, build
from training.policy import PolicyConfig

__all__ = ["PRESETS", "add_arguments", "add_learning", "run"]


def add_learning(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """The options of :class:`~training.policy.PolicyConfig` and :class:`~training.bc.BCConfig`."""
    add_config(parser.add_argument_group("network"), PolicyConfig, defaults=defaults)
    add_config(parser.add_argument_group("behaviour cloning"), BCConfig, defaults=defaults)


def add_arguments(parser: argparse.ArgumentParser, defaults: dict[str, Any]) -> None:
    """Data and output, the network and the hyper-parameters."""
    add_config(parser, TrainConfig, defaults=defaults)
    add_learning(parser, defaults)


def run(args: argparse.Namespace) -> int:
    """Validate every config, then train and print a summary."""
    import torch

    from training.bc import train_bc
    from training.data import load_demonstrations
    from training.labels import with_labels

    job, policy_config, config = build(TrainConfig, args), build(PolicyConfig, args), build(BCConfig, args)
    torch.set_num_threads(job.threads)
    demos = with_labels(load_demonstrations(job.dataset, root=job.root), job.labels, job.labels_repeat)
    assert demos is not None  # a dataset is always given
    result = train_bc(
        demos,
        policy_config=policy_config,
        config=config,
        out_dir=job.out,
        resume=job.resume,
        meta={"trained_by": "bc", "bc": asdict(config)},
    )
    summary = {
        "samples": len(demos),
        "best_epoch": result.best_epoch,
        "best_val_loss": result.best_loss,
        "epochs_run": len(result.history),
        "checkpoint": str(result.checkpoint),
    }
    print(json.dumps(summary, indent=2))
    return 0
