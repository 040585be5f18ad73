"""What both policy architectures share: their configuration and their input building blocks.

:class:`PolicyConfig` describes an :class:`~training.policy.MLPPolicy` (``encoder`` empty) or a
permutation-invariant :class:`~training.set_policy.SetPolicy` (``encoder`` set); the functions here select the
observation entries a policy sees, apply an obstacle margin, squash an output onto the unit disc and compute the
payload–obstacle geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from hrc_env.observation import N_FIXED, OBSTACLE_FIELDS, OWN_POSITION, TIME_LEFT, obstacle_count

FEATURES = {"own_position": tuple(range(OWN_POSITION.start, OWN_POSITION.stop)), "time_left": (TIME_LEFT,)}
"""Observation entries that :attr:`PolicyConfig.exclude` can leave out, by name."""

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture of a policy: an MLP on the whole observation, or a set encoder over the obstacle slots.

    Attributes:
        hidden: Hidden layer widths of the MLP (or of the set policy's head), each in ``[1, 4096]`` (at least
            one layer).
        activation: One of :data:`ACTIVATIONS`.
        exclude: Names in :data:`FEATURES` of observation entries the policy does not see.
        geometry: Also feed the payload–obstacle geometry of :func:`segment_features` (4 entries per obstacle
            slot) to the MLP; a set policy always has it.
        encoder: Hidden widths of the per-obstacle encoder, each in ``[1, 4096]``; non-empty makes the policy
            a permutation-invariant :class:`~training.set_policy.SetPolicy` that takes any number of obstacle
            slots; empty (the default) is the MLP.
    """

    hidden: tuple[int, ...] = (128, 128)
    activation: Literal["tanh", "relu", "elu", "silu"] = "tanh"
    exclude: tuple[Literal["own_position", "time_left"], ...] = ("own_position", "time_left")
    geometry: bool = False
    encoder: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "exclude", tuple(self.exclude))
        if not self.hidden or any(not 1 <= h <= 4096 for h in self.hidden):
            raise ValueError(f"hidden must be one or more widths in [1, 4096], got {self.hidden!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}")
        for name in self.exclude:
            if name not in FEATURES:
                raise ValueError(f"exclude entries must be in {sorted(FEATURES)}, got {name!r}")
        if not isinstance(self.geometry, bool):
            raise ValueError(f"geometry must be a bool, got {self.geometry!r}")
        object.__setattr__(self, "encoder", tuple(int(h) for h in self.encoder))
        if any(not 1 <= h <= 4096 for h in self.encoder):
            raise ValueError(f"encoder must be widths in [1, 4096], got {self.encoder!r}")
        if self.encoder and self.geometry:
            raise ValueError("geometry must be False with an encoder (the set policy computes the geometry itself)")

    @property
    def is_set(self) -> bool:
        """Whether the policy is the permutation-invariant set policy."""
        return bool(self.encoder)


def feature_index(obs_dim: int, exclude: tuple[str, ...]) -> list[int]:
    """Indices of the observation entries the policy sees."""
    dropped = {i % obs_dim for name in exclude for i in FEATURES[name]}
    return [i for i in range(obs_dim) if i not in dropped]


def obstacle_slots(obs_dim: int) -> tuple[list[int], list[int]]:
    """Indices of the obstacle radius entries and of their presence flags, ``(radii, flags)``."""
    slots = [N_FIXED + OBSTACLE_FIELDS * j for j in range(obstacle_count(obs_dim))]
    return [k + 2 for k in slots], [k + 3 for k in slots]


def check_margin(margin: float) -> float:
    """``margin`` as a float in ``[0, 1]`` m (``ValueError`` otherwise)."""
    margin = float(margin)
    if not (math.isfinite(margin) and 0.0 <= margin <= 1.0):
        raise ValueError(f"obstacle_margin must be in [0, 1] m, got {margin!r}")
    return margin


def disc_squash(z: torch.Tensor) -> torch.Tensor:
    """Map ``R²`` onto the open unit disc radially: ``z·tanh(‖z‖)/‖z‖`` (smooth, identity-like near 0)."""
    r = torch.sqrt((z * z).sum(dim=-1, keepdim=True) + 1e-12)
    return z * (torch.tanh(r) / r)


def segment_features(obs: torch.Tensor, n_obstacles: int) -> torch.Tensor:
    """Payload–obstacle geometry ``(..., 4K)`` from robot observations ``(..., 16 + 4K)``.

    The payload is the segment from the own position (the origin of the relative entries) to the partner's,
    ``p``. For each obstacle slot with centre ``o`` and radius ``r``: the clearance ``‖o − t·p‖ − r`` of the
    segment (``t = clip(o·p/‖p‖², 0, 1)`` the closest point), ``t`` itself, and the unit vector from the closest
    point to the centre; zero for absent slots. The network would otherwise have to learn this
    segment–disc distance, the quantity the obstacle constraint acts on. All entries are rotation-invariant
    scalars or rotation-equivariant vectors, so the planar augmentation of :mod:`training.symmetry` stays exact.
    """
    p = obs[..., 4:6].unsqueeze(-2)  # PARTNER_POSITION; TorchScript compiles only a literal slice here
    shape = list(obs.shape[:-1]) + [n_obstacles, 4]  # noqa: RUF005 (TorchScript has no starred lists)
    first = obs.shape[-1] - 4 * n_obstacles - 3  # the obstacle block sits before α, β and the time left
    slots = obs[..., first : first + 4 * n_obstacles].reshape(shape)
    centre, radius, present = slots[..., :2], slots[..., 2], slots[..., 3]
    t = ((centre * p).sum(-1) / ((p * p).sum(-1) + 1e-9)).clamp(0.0, 1.0)
    offset = centre - t.unsqueeze(-1) * p
    distance = torch.sqrt((offset * offset).sum(-1) + 1e-9)
    unit = offset / distance.unsqueeze(-1) * present.unsqueeze(-1)
    return torch.cat([(distance - radius) * present, t * present, unit.flatten(-2)], dim=-1)
