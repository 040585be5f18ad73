"""Weight averaging of policies fine-tuned from one network: a *model soup* (Wortsman et al., ICML 2022).

Networks fine-tuned from the same initialisation often lie in one basin of the loss, where the average of their
weights performs at least as well as the best of them and costs nothing at run time: it is one network of the
same architecture. :func:`soup` averages the trainable parameters of policy checkpoints, uniformly or with
weights; the normalisation buffers (the observation statistics of the cloned network they all start from) must
be identical, since an average of two normalisations is the normalisation of neither. ``hrc soup`` writes the
result as a checkpoint with its TorchScript and numpy exports.

The shipped ``training.load_pretrained("robot")`` is such a soup, of six continuations of an earlier soup
(``results/rl/README.md``, "A soup of the fine-tuned networks" and "Final approaches beside learned_v3").
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch


@dataclass(frozen=True)
class SoupConfig:
    """What ``hrc soup`` averages and where it writes the result."""

    policies: tuple[str, ...]
    """The policy checkpoints (``.pt``) to average, at least two, all fine-tuned from one network."""
    out: str = "results/soup"
    """Output folder for ``policy.pt``, ``policy.ts`` and ``policy.npz``."""
    weights: tuple[float, ...] = ()
    """Relative weight of each policy, finite and ≥ 0 with a positive sum (empty: uniform)."""

    def __post_init__(self) -> None:
        if len(self.policies) < 2:
            raise ValueError(f"policies must name at least 2 checkpoints, got {len(self.policies)}")
        _normalised(self.weights, len(self.policies))
        for path in self.policies:
            if not Path(path).is_file():
                raise FileNotFoundError(f"policies: no checkpoint at {path}")


def _normalised(weights: Sequence[float], n: int) -> list[float]:
    """``weights`` scaled to sum 1 (uniform if empty).

    Raises:
        ValueError: a length other than ``n``, a negative or non-finite weight, or a zero sum.
    """
    if not weights:
        return [1.0 / n] * n
    if len(weights) != n:
        raise ValueError(f"weights must give one weight per policy ({n}), got {len(weights)}")
    values = [float(w) for w in weights]
    if not all(math.isfinite(w) and w >= 0 for w in values) or sum(values) <= 0:
        raise ValueError(f"weights must be finite, >= 0 and sum to more than 0, got {list(weights)}")
    total = sum(values)
    return [w / total for w in values]


def soup(paths: Sequence[str | Path], weights: Sequence[float] = ()) -> Any:
    """The weighted average of the trainable parameters of the policy checkpoints ``paths``.

    Args:
        paths: Checkpoints of :func:`training.policy.save_policy`, at least two, of one architecture and one
            normalisation (networks fine-tuned from a common one).
        weights: One relative weight per checkpoint (empty: uniform), finite and ≥ 0 with a positive sum.

    Returns:
        A policy of the first checkpoint's class, configuration and metadata, with the averaged parameters. Its
        ``meta["soup"]`` lists the members, their weights and their checkpoints' content hashes.

    Raises:
        ValueError: fewer than two paths, bad weights, or checkpoints whose architecture, observation size,
            obstacle margin or normalisation differ (the message names the checkpoint and the entry).
    """
    from training.policy import load_policy

    if len(paths) < 2:
        raise ValueError(f"paths must name at least 2 checkpoints, got {len(paths)}")
    shares = _normalised(weights, len(paths))
    policies = [load_policy(path) for path in paths]
    first = policies[0]
    buffers = dict(first.named_buffers())
    for path, policy in zip(paths[1:], policies[1:], strict=True):
        for field in ("obs_dim", "config", "obstacle_margin"):
            if getattr(policy, field) != getattr(first, field):
                raise ValueError(f"{path}: {field} {getattr(policy, field)!r} differs from {paths[0]}'s")
        if type(policy) is not type(first):
            raise ValueError(f"{path}: a {type(policy).__name__}, not a {type(first).__name__} like {paths[0]}")
        for name, buffer in policy.named_buffers():
            if not torch.equal(buffer, buffers[name]):
                raise ValueError(f"{path}: normalisation buffer {name!r} differs from {paths[0]}'s")
    states = [dict(policy.named_parameters()) for policy in policies]
    with torch.no_grad():
        for name, parameter in first.named_parameters():
            total = torch.zeros_like(parameter, dtype=torch.float64)
            for share, state in zip(shares, states, strict=True):
                total += share * state[name].double()  # summed in float64, rounded once
            parameter.copy_(total.to(parameter.dtype))
    members = [
        {"path": str(path), "weight": share, "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()}
        for path, share in zip(paths, shares, strict=True)
    ]
    first.meta = {**first.meta, "trained_by": "training.soup", "soup": members}
    return first.eval()


def write_soup(config: SoupConfig) -> Path:
    """:func:`soup` of ``config.policies``, written to ``config.out`` with its exports; the checkpoint's path."""
    from training.deploy import save_deployment

    policy = soup(config.policies, config.weights)
    policy.meta["soup_config"] = asdict(config)
    return save_deployment(policy, config.out)
