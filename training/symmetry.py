"""The task's planar symmetries, for data augmentation in behaviour cloning.

Dynamics, limits (discs, not boxes), costs and shared constraints are all invariant under rotations and
reflections of the plane, so the expert is equivariant: rotating (or mirroring) every planar vector of the
robot's observation by ``R`` turns the expert's action ``u`` into ``R·u``. Every demonstration therefore
stands for a whole circle of them. Augmenting each minibatch with a random rotation and reflection teaches
the policy this equivariance instead of hoping the data covers every heading, at no inference cost.

Scalars (the distance error, radii, presence flags, α, β, the time left) are unchanged. The own absolute
position is a planar vector too and is rotated as well (the default policy does not look at it).
"""

from __future__ import annotations

import math

import torch

from hrc_env.observation import (
    N_FIXED,
    OBSTACLE_FIELDS,
    OWN_POSITION,
    OWN_TARGET,
    OWN_VELOCITY,
    PARTNER_POSITION,
    PARTNER_TARGET,
    PARTNER_VELOCITY,
    obstacle_count,
)


def planar_pairs(obs_dim: int) -> list[tuple[int, int]]:
    """``(x, y)`` index pairs of the planar vectors of an observation of length ``16 + 4K``."""
    K = obstacle_count(obs_dim)
    vectors = (OWN_POSITION, OWN_VELOCITY, PARTNER_POSITION, PARTNER_VELOCITY, OWN_TARGET, PARTNER_TARGET)
    fixed = [(v.start, v.start + 1) for v in vectors]
    return fixed + [(N_FIXED + OBSTACLE_FIELDS * j, N_FIXED + OBSTACLE_FIELDS * j + 1) for j in range(K)]


class PlanarAugmentation:
    """Random rotation (uniform angle) and reflection (probability ½) of observations and actions.

    Args:
        obs_dim: Observation length.
    """

    def __init__(self, obs_dim: int) -> None:
        pairs = planar_pairs(obs_dim)
        self.xs = torch.tensor([p[0] for p in pairs])
        self.ys = torch.tensor([p[1] for p in pairs])

    def __call__(
        self, obs: torch.Tensor, actions: torch.Tensor, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Transformed copies of a batch ``(B, obs_dim)``, ``(B, 2)``, one random transform per row."""
        n = obs.shape[0]
        angle = (2 * math.pi) * torch.rand(n, 1, generator=generator).to(obs.device)
        flip = torch.where(torch.rand(n, 1, generator=generator) < 0.5, -1.0, 1.0).to(obs.device)
        c, s = torch.cos(angle), torch.sin(angle)
        out = obs.clone()
        xs, ys = self.xs.to(obs.device), self.ys.to(obs.device)
        x, y = obs[:, xs], flip * obs[:, ys]  # reflect across the x axis first, then rotate
        out[:, xs], out[:, ys] = c * x - s * y, s * x + c * y
        ax, ay = actions[:, :1], flip * actions[:, 1:]
        return out, torch.cat([c * ax - s * ay, s * ax + c * ay], dim=1)
