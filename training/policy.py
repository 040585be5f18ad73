"""The fast controller: an α-conditioned MLP on the robot's observation and its checkpoints.

:class:`MLPPolicy` maps the robot's observation (α and β included, so one network serves every α of its
training range) to a normalized acceleration strictly inside the unit disc, through the radial squash
``u = z·tanh(‖z‖)/‖z‖``. The input normalisation (mean and standard deviation of the training observations)
is stored as buffers, so it travels with the weights. By default two groups of entries are left out: the
own absolute position (the task is translation invariant: everything the expert uses is relative, so the
policy should not learn where the data happened to be) and the fraction of the episode left (the
receding-horizon expert ignores it).

Obstacle margin (optional, deployment only): the expert's plans run with the payload close to the boundary
of its obstacle constraints, where a small imitation error penetrates. :attr:`MLPPolicy.obstacle_margin` δ
makes the policy act as if every present obstacle's radius were larger by δ (the radius entries are input
features and training radii span a range, so this stays near what the network has seen). Training always
uses δ = 0; δ is chosen afterwards in closed loop on validation seeds (``hrc evaluate --obstacle-margin``).
It is linear in the input (also in the optional geometry features, for 0/1 presence flags), so the
deployable policy folds it into the first layer at no inference cost.

Deployment: :meth:`MLPPolicy.deployable` folds the feature selection and the normalisation into the first
layer (one fewer op per layer on the critical path); :mod:`training.deploy` exports that form to TorchScript,
numpy and ONNX, each behind the same ``act(obs)`` as the expert.

Checkpoints (:func:`save_policy`, :func:`load_policy`) are plain ``torch.save`` dicts of tensors and JSON-like
metadata (``weights_only`` loading), carrying the env id and version, the observation size, the α range and
the seed ranges seen in training, so a policy for another env version or observation layout fails loudly. They
carry the SHA-256 of their content (:func:`checkpoint_digest`, see :mod:`experts.experiment.integrity`), checked on
loading: a corrupted checkpoint raises :class:`~experts.experiment.integrity.CorruptArtefactError` naming the
file. Checkpoints of the format before hashes (``hrc-policy-v1``) are still read, unchecked.
"""

from __future__ import annotations

import io
import itertools
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from experts.experiment.integrity import HASH_KEY, Digest, atomic_write, read_bytes, unreadable, verify
from hrc_env.registration import ENV_ID
from training.architecture import (
    ACTIVATIONS,
    FEATURES,
    PolicyConfig,
    check_margin,
    disc_squash,
    feature_index,
    obstacle_slots,
    segment_features,
)
from training.deploy.base import check_meta
from training.set_policy import SetPolicy

__all__ = [
    "ACTIVATIONS",
    "FEATURES",
    "AnyPolicy",
    "MLPPolicy",
    "PolicyConfig",
    "check_margin",
    "disc_squash",
    "feature_index",
    "load_policy",
    "make_policy",
    "save_policy",
    "segment_features",
]

FORMAT = "hrc-policy-v2"
"""The checkpoint format written: a ``torch.save`` dict with a content hash."""
LEGACY_FORMAT = "hrc-policy-v1"
"""The format before content hashes, still read (unchecked)."""
_HEADER = ("format", "obs_dim", "config", "obstacle_margin", "meta")


def _mlp(sizes: list[int], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


class MLPPolicy(nn.Module):
    """Observation ``(..., obs_dim)`` → normalized robot acceleration ``(..., 2)`` inside the unit disc.

    Args:
        obs_dim: Observation length (``16 + 4K``).
        config: The architecture.
        meta: Provenance carried into checkpoints (env id and version, α range, training seeds, ...).
        obstacle_margin: δ [m] added to the radius of every present obstacle the policy sees (see the module).
    """

    index: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor

    def __init__(
        self,
        obs_dim: int,
        config: PolicyConfig | None = None,
        meta: dict[str, Any] | None = None,
        obstacle_margin: float = 0.0,
    ) -> None:
        super().__init__()
        self.config = config or PolicyConfig()
        self.obs_dim = int(obs_dim)
        self.meta: dict[str, Any] = dict(meta or {})
        self.obstacle_margin = check_margin(obstacle_margin)
        self._radii, self._flags = obstacle_slots(self.obs_dim)
        self.n_obstacles = len(self._radii)
        index = feature_index(self.obs_dim, self.config.exclude)
        n_in = len(index) + (4 * self.n_obstacles if self.config.geometry else 0)
        self.register_buffer("index", torch.tensor(index, dtype=torch.long))
        self.register_buffer("mean", torch.zeros(n_in))
        self.register_buffer("std", torch.ones(n_in))
        self.net = _mlp([n_in, *self.config.hidden, 2], self.config.activation)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The network's un-normalised input: the selected entries (and the geometry, if configured)."""
        if self.obstacle_margin:
            obs = obs.clone()
            obs[..., self._radii] += self.obstacle_margin * obs[..., self._flags]
        x = torch.index_select(obs, -1, self.index)
        if self.config.geometry:
            x = torch.cat([x, segment_features(obs, self.n_obstacles)], dim=-1)
        return x

    def set_normalization(self, observations: np.ndarray) -> None:
        """Set the input statistics from training observations (constant entries keep unit scale).

        The statistics are those of the true radii (δ = 0) whatever the policy's margin, as in training.
        """
        margin, self.obstacle_margin = self.obstacle_margin, 0.0
        try:
            with torch.no_grad():
                x = self.features(torch.as_tensor(np.asarray(observations, dtype=np.float32)).to(self.mean.device))
        finally:
            self.obstacle_margin = margin
        std = x.std(dim=0)
        self.mean.copy_(x.mean(dim=0))
        self.std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The normalized action(s) for ``obs``."""
        return disc_squash(self.net((self.features(obs) - self.mean) / self.std))

    def deployable(self) -> nn.Module:
        """An equivalent module with selection, normalisation and margin folded into the first layer (CPU, no grad).

        The margin enters linearly: the radius entry ``r_j`` becomes ``r_j + δ·p_j`` and, with geometry features,
        the clearance ``(dist_j − r_j)·p_j`` becomes ``(dist_j − r_j)·p_j − δ·p_j`` (for presence flags
        ``p_j ∈ {0, 1}``, which is what the environment emits), so δ moves into the flags' columns.
        """
        layers = [m for m in self.net if isinstance(m, nn.Linear)]
        first = layers[0]
        n_geometry = 4 * self.n_obstacles if self.config.geometry else 0
        weight = torch.zeros(first.out_features, self.obs_dim + n_geometry)
        with torch.no_grad():
            scaled = first.weight.detach().cpu() / self.std.cpu()
            n_index = len(self.index)
            weight[:, self.index.cpu()] = scaled[:, :n_index]
            weight[:, self.obs_dim :] = scaled[:, n_index:]
            weight[:, self._flags] += self.obstacle_margin * weight[:, self._radii]
            if n_geometry:  # the clearances are the first K geometry entries
                clearance = weight[:, self.obs_dim : self.obs_dim + self.n_obstacles]
                weight[:, self._flags] -= self.obstacle_margin * clearance
            bias = first.bias.detach().cpu() - scaled @ self.mean.cpu()
            folded = nn.Linear(self.obs_dim + n_geometry, first.out_features)
            folded.weight.copy_(weight)
            folded.bias.copy_(bias)
        modules = [folded] + [_copy_cpu(m) for m in list(self.net)[1:]]
        deployed = _Deployed(nn.Sequential(*modules), self.n_obstacles if n_geometry else 0).eval()
        for parameter in deployed.parameters():
            parameter.requires_grad_(False)
        return deployed


def _copy_cpu(module: nn.Module) -> nn.Module:
    if isinstance(module, nn.Linear):
        out = nn.Linear(module.in_features, module.out_features)
        out.load_state_dict({k: v.detach().cpu() for k, v in module.state_dict().items()})
        return out
    return type(module)()


class _Deployed(nn.Module):
    """The folded MLP (with the geometry step of :func:`segment_features` when ``n_geometry`` > 0).

    ``raw`` is the output before the squash: the numpy wrapper squashes two floats in Python, cheaper than five
    more tensor ops for one observation.
    """

    def __init__(self, net: nn.Sequential, n_geometry: int = 0) -> None:
        super().__init__()
        self.net = net
        self.n_geometry = int(n_geometry)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return disc_squash(self.raw(obs))

    @torch.jit.export
    def raw(self, obs: torch.Tensor) -> torch.Tensor:
        """The network output before :func:`disc_squash`."""
        if self.n_geometry > 0:
            obs = torch.cat([obs, segment_features(obs, self.n_geometry)], dim=-1)
        return self.net(obs)


AnyPolicy = MLPPolicy | SetPolicy
"""Either architecture (they share their interface)."""


def make_policy(
    obs_dim: int, config: PolicyConfig | None = None, meta: dict[str, Any] | None = None, obstacle_margin: float = 0.0
) -> AnyPolicy:
    """The policy of ``config``: a :class:`~training.set_policy.SetPolicy` if it has an encoder, else an MLP."""
    config = config or PolicyConfig()
    if config.is_set:
        return SetPolicy(obs_dim, config, meta, obstacle_margin=obstacle_margin)
    return MLPPolicy(obs_dim, config, meta, obstacle_margin=obstacle_margin)


# ---------------------------------------------------------------------------------------------- checkpoints
def checkpoint_digest(payload: dict[str, Any]) -> str:
    """SHA-256 of a checkpoint payload: its JSON header, then each tensor of the state dict in key order."""
    digest = Digest().json("header", {key: payload.get(key) for key in _HEADER})
    for key in sorted(payload["state_dict"]):
        digest.array(key, payload["state_dict"][key].detach().cpu().numpy())
    return digest.hexdigest()


def save_policy(policy: AnyPolicy, path: str | Path) -> Path:
    """Write a checkpoint (weights, normalisation, architecture, metadata and their content hash), atomically."""
    payload = {
        "format": FORMAT,
        "obs_dim": policy.obs_dim,
        "config": asdict(policy.config),
        "obstacle_margin": policy.obstacle_margin,
        "meta": json.loads(json.dumps(policy.meta, default=str)),
        "state_dict": {k: v.detach().cpu() for k, v in policy.state_dict().items()},
    }
    payload[HASH_KEY] = checkpoint_digest(payload)
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return atomic_write(path, buffer.getvalue())  # a killed run leaves the previous checkpoint intact


def load_policy(
    path: str | Path,
    *,
    env_id: str = ENV_ID,
    obs_dim: int | None = None,
    device: str = "cpu",
    obstacle_margin: float | None = None,
) -> AnyPolicy:
    """Read a checkpoint of :func:`save_policy` (``obstacle_margin``: override the stored margin).

    A set policy's numpy export (``.npz``, e.g. a shipped network of :mod:`training.pretrained`) is read back
    into torch too (:meth:`training.set_policy.SetPolicy.from_export`).

    Raises:
        FileNotFoundError: no such file.
        CorruptArtefactError: the file is corrupted, truncated or not a policy checkpoint (a ``ValueError``).
        ValueError: a checkpoint for another env id/version or observation size, or an MLP's numpy export.
    """
    path = Path(path)
    if path.suffix == ".npz":
        return _from_export(path, env_id, obs_dim, obstacle_margin).to(device).eval()
    kind = f"{FORMAT} policy checkpoint"
    data = read_bytes(path, "policy: no checkpoint")
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several types for foreign or damaged files
        raise unreadable(path, kind, error) from error
    if not isinstance(payload, dict) or payload.get("format") not in (FORMAT, LEGACY_FORMAT):
        raise unreadable(path, kind, "no checkpoint payload")
    if payload["format"] == FORMAT:
        try:
            actual = checkpoint_digest(payload)
        except Exception as error:  # a payload whose entries are not what save_policy writes
            raise unreadable(path, kind, error) from error
        verify(path, payload.get(HASH_KEY), actual)
    meta = dict(payload["meta"])
    meta.setdefault("obs_dim", payload["obs_dim"])
    check_meta(meta, f"policy {path}", env_id, obs_dim)
    raw = payload["config"]
    config = PolicyConfig(
        hidden=tuple(raw["hidden"]),
        activation=raw["activation"],
        exclude=tuple(raw["exclude"]),
        geometry=bool(raw.get("geometry", False)),
        encoder=tuple(raw.get("encoder", ())),
    )
    margin = payload.get("obstacle_margin", 0.0) if obstacle_margin is None else obstacle_margin
    policy = make_policy(payload["obs_dim"], config, meta, obstacle_margin=margin)
    policy.load_state_dict(payload["state_dict"])
    return policy.to(device).eval()


def _from_export(path: Path, env_id: str, obs_dim: int | None, obstacle_margin: float | None) -> SetPolicy:
    """The torch policy of a set policy's numpy export at ``path`` (:func:`load_policy`)."""
    from training.deploy.numpy import load_numpy
    from training.deploy.numpy_set import NumpySetPolicy

    deployed = load_numpy(path, env_id=env_id, obs_dim=obs_dim)
    if not isinstance(deployed, NumpySetPolicy):
        raise ValueError(f"policy {path}: only a set policy's numpy export reads back into torch, this is an MLP's")
    policy = SetPolicy.from_export(deployed)
    if obstacle_margin is not None:
        policy.obstacle_margin = check_margin(obstacle_margin)
    return policy
