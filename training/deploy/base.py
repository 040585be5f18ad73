"""What every deployed policy shares: metadata checks, input checks, the radial squash and ``reset``.

A deployed policy is the trained network in one runtime (TorchScript, numpy or ONNX Runtime) behind the
project's ``act(obs)`` protocol (:mod:`hrc_env.protocol`). Its metadata (env id and version, observation size,
obstacle margin, training ranges) travels inside the file and is checked on loading, so a policy for another
env version or observation layout fails loudly instead of acting on a misread observation.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from hrc_env.registration import OBSERVATION_LAYOUTS

REWRITE = "export it again from its checkpoint (hrc export POLICY.pt OUT)"
"""How to renew an export written before exports carried content hashes."""


def check_meta(meta: dict[str, Any], where: str, env_id: str, obs_dim: int | None) -> None:
    """Raise ``ValueError`` if a policy's metadata does not fit ``env_id`` (and ``obs_dim``).

    A policy fits an env id whose observation layout is its own (:data:`hrc_env.registration.OBSERVATION_LAYOUTS`:
    a policy of ``PayloadCarry-v0`` acts in ``-v1``, which observes alike).
    """
    found = str(meta.get("env_id"))
    layout = OBSERVATION_LAYOUTS.get(env_id)
    if found != env_id and (layout is None or OBSERVATION_LAYOUTS.get(found) != layout):
        raise ValueError(
            f"{where}: the policy was trained for {found!r}, not {env_id!r} (another env or observation layout)"
        )
    if obs_dim is not None and int(meta.get("obs_dim", -1)) != obs_dim:
        raise ValueError(f"{where}: the policy takes {meta.get('obs_dim')} observation entries, this env has {obs_dim}")


def export_meta(policy: Any) -> dict[str, Any]:
    """The metadata every export of ``policy`` carries, as plain JSON.

    Its own metadata, plus the observation size, the obstacle margin, and whether it takes any number of
    obstacle slots (a set policy).
    """
    meta = dict(policy.meta, obs_dim=policy.obs_dim, obstacle_margin=policy.obstacle_margin,
                any_slots=bool(policy.config.is_set))  # fmt: skip
    normalized: dict[str, Any] = json.loads(json.dumps(meta, default=str))
    return normalized


def squash(zx: float, zy: float) -> np.ndarray:
    """The radial squash ``z·tanh(‖z‖)/‖z‖`` of the network output on two floats (inside the unit disc).

    It is :func:`training.policy.disc_squash` for one output: cheaper in plain floats than as array ops.
    """
    r = math.sqrt(zx * zx + zy * zy + 1e-12)
    k = math.tanh(r) / r
    return np.array((zx * k, zy * k))


class DeployedPolicy:
    """Base of the runtimes: ``obs_dim``, ``meta``, input checks and a no-op ``reset``.

    Subclasses implement :meth:`act` (one observation) and :meth:`act_batch` (a batch).

    Args:
        obs_dim: Observation length the network was trained on.
        meta: The policy's metadata (stored with ``obs_dim``).
        any_slots: The network takes an observation with any number of obstacle slots K (``16 + 4K`` entries),
            as the set policy does; otherwise exactly ``obs_dim``.
    """

    def __init__(self, obs_dim: int, meta: dict[str, Any] | None = None, any_slots: bool = False) -> None:
        self.obs_dim = int(obs_dim)
        self.meta = dict(meta or {}, obs_dim=self.obs_dim)
        self.any_slots = bool(any_slots)

    def _fits(self, size: int) -> bool:
        if self.any_slots:
            return size >= 16 and (size - 16) % 4 == 0
        return size == self.obs_dim

    def _expected(self) -> str:
        return "16 + 4K for some K >= 0" if self.any_slots else str(self.obs_dim)

    def reset(self) -> None:
        """Stateless: nothing to reset."""

    def check_obs(self, obs: np.ndarray, dtype: type = np.float32) -> np.ndarray:
        """``obs`` as an array of shape ``(obs_dim,)`` of ``dtype``, or ``ValueError`` naming the shape."""
        x: np.ndarray = np.asarray(obs, dtype=dtype)
        if x.ndim != 1 or not self._fits(x.shape[0]):
            raise ValueError(f"obs must have shape ({self._expected()},) for this policy, got {x.shape}")
        return x

    def check_batch(self, obs: np.ndarray, dtype: type = np.float32) -> np.ndarray:
        """``obs`` as a C-contiguous ``(B, obs_dim)`` array of ``dtype``, or ``ValueError`` naming the shape."""
        x: np.ndarray = np.ascontiguousarray(obs, dtype=dtype)
        if x.ndim != 2 or not self._fits(x.shape[1]):
            raise ValueError(f"obs must have shape (B, {self._expected()}) for this policy, got {x.shape}")
        return x

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation."""
        raise NotImplementedError

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, obs_dim)``."""
        raise NotImplementedError
