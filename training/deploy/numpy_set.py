"""Torch-free deployment of the set policy (:class:`training.set_policy.SetPolicy`) behind ``act(obs)``.

The same computation as the torch module, in numpy: the context entries and the per-slot features of every
obstacle slot (relative centre, radius, presence, clearance to the payload segment, closest-point parameter,
unit vector), normalised; one shared encoder over the slots; masked max- and mean-pooling; the head; the radial
squash. The encoder's first layer is split into its slot and context columns, so the context part is computed
once per observation instead of once per slot. Like the torch module it takes an observation with any number
of obstacle slots K.

The export (written by :func:`training.deploy.numpy.export_numpy`, with its content hash) is a pickle-free
``.npz``: the encoder and head layers, the normalisation statistics, the context indices, and a JSON header
(format, activation, the training observation size, the obstacle margin, the policy's metadata).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hrc_env.networks import ACTIVATIONS
from training.deploy.base import DeployedPolicy, export_meta

FORMAT = "hrc-set-policy-npz-v1"

Layers = list[tuple[np.ndarray, np.ndarray]]


class NumpySetPolicy(DeployedPolicy):
    """``act(obs)`` of a set policy in numpy (float32 arithmetic).

    Args:
        encoder: ``(W, b)`` layers of the per-slot encoder (its first layer takes 8 slot features, then the
            context); an activation follows every layer.
        head: ``(W, b)`` layers of the head (its input: context, max-pool, mean-pool, any-obstacle flag); an
            activation follows every layer but the last, which has 2 outputs.
        activation: A name in :data:`hrc_env.networks.ACTIVATIONS`.
        stats: ``index`` (context indices for the training observation size), ``ctx_mean``, ``ctx_std``,
            ``slot_mean``, ``slot_std``.
        obs_dim: The training observation size (other sizes ``16 + 4K`` are accepted too).
        margin: The obstacle margin δ [m] added to every present radius.
        meta: The policy's metadata.
    """

    def __init__(
        self,
        encoder: Layers,
        head: Layers,
        activation: str,
        stats: dict[str, np.ndarray],
        obs_dim: int,
        margin: float = 0.0,
        meta: dict[str, Any] | None = None,
    ) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        f32 = np.float32
        self.encoder = [(np.ascontiguousarray(w, f32), np.ascontiguousarray(b, f32)) for w, b in encoder]
        self.head = [(np.ascontiguousarray(w, f32), np.ascontiguousarray(b, f32)) for w, b in head]
        self.activation, self._activate = activation, ACTIVATIONS[activation]
        self.stats = {k: np.asarray(v) for k, v in stats.items()}
        self.trained_dim, self.margin = int(obs_dim), float(margin)
        n_context = len(self.stats["index"])
        first = self.encoder[0][0]
        if first.shape[1] != 8 + n_context or self.head[-1][0].shape[0] != 2:
            raise ValueError(
                f"layers: the encoder must take 8 + {n_context} inputs and the head give 2 outputs, got "
                f"{first.shape[1]} and {self.head[-1][0].shape[0]}"
            )
        self._w_slot, self._w_ctx = first[:, :8].copy(), first[:, 8:].copy()
        super().__init__(obs_dim, dict(meta or {}, obstacle_margin=self.margin), any_slots=True)
        self._indices: dict[int, np.ndarray] = {}

    def _index(self, obs_dim: int) -> np.ndarray:
        if obs_dim not in self._indices:
            index = self.stats["index"]
            shift = obs_dim - self.trained_dim  # α, β and the time left follow the obstacle block
            self._indices[obs_dim] = np.where(index >= self.trained_dim - 3, index + shift, index)
        return self._indices[obs_dim]

    def _slots(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised slot features ``(B, K, 8)`` (zero for absent slots) and the mask ``(B, K)``."""
        K = (obs.shape[1] - 16) // 4
        slots = obs[:, 13 : 13 + 4 * K].reshape(obs.shape[0], K, 4)
        p = obs[:, None, 4:6]
        centre, present = slots[..., :2], slots[..., 3]
        radius = slots[..., 2] + self.margin * present
        t = np.clip((centre * p).sum(-1) / ((p * p).sum(-1) + 1e-9), 0.0, 1.0)
        offset = centre - t[..., None] * p
        distance = np.sqrt(np.maximum((offset * offset).sum(-1), 1e-12))
        unit = offset / distance[..., None] * present[..., None]
        features = np.concatenate(
            [centre, radius[..., None], present[..., None], ((distance - radius) * present)[..., None],
             (t * present)[..., None], unit], axis=-1,
        )  # fmt: skip
        features = (features - self.stats["slot_mean"]) / self.stats["slot_std"] * present[..., None]
        return features.astype(np.float32), present

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, 16 + 4K)``."""
        x = self.check_batch(obs)
        context = ((x[:, self._index(x.shape[1])] - self.stats["ctx_mean"]) / self.stats["ctx_std"]).astype(np.float32)
        slots, mask = self._slots(x)
        b0 = self.encoder[0][1]
        h = slots @ self._w_slot.T + (context @ self._w_ctx.T + b0)[:, None, :]
        h = self._activate(h)
        for w, b in self.encoder[1:]:
            h = self._activate(h @ w.T + b)
        m = mask[..., None]
        count = m.sum(1)
        mean = (h * m).sum(1) / np.maximum(count, 1.0)
        best = np.where(m > 0.5, h, -1e9).max(1) if h.shape[1] else mean
        best = np.where(count > 0.5, best, 0.0)
        z = np.concatenate([context, best, mean, (count > 0.5).astype(np.float32)], axis=1)
        last = len(self.head) - 1
        for i, (w, b) in enumerate(self.head):
            z = z @ w.T + b
            if i < last:
                z = self._activate(z)
        r = np.sqrt((z * z).sum(axis=1, keepdims=True) + 1e-12)
        return (z * (np.tanh(r) / r)).astype(np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation."""
        return self.act_batch(self.check_obs(obs)[None])[0]


def numpy_set_policy(policy: Any) -> NumpySetPolicy:
    """The :class:`NumpySetPolicy` of a :class:`training.set_policy.SetPolicy`."""

    def layers(sequential: Any) -> Layers:
        linear = [m for m in sequential if hasattr(m, "weight")]  # activations have no parameters
        return [(m.weight.detach().cpu().numpy(), m.bias.detach().cpu().numpy()) for m in linear]

    names = ("index", "ctx_mean", "ctx_std", "slot_mean", "slot_std")
    stats = {name: getattr(policy, name).detach().cpu().numpy() for name in names}
    meta = export_meta(policy)
    return NumpySetPolicy(
        layers(policy.core.encoder), layers(policy.core.head), policy.config.activation, stats, policy.obs_dim,
        policy.obstacle_margin, meta,
    )  # fmt: skip


def set_arrays(deployed: NumpySetPolicy) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and the header of an export."""
    arrays: dict[str, np.ndarray] = dict(deployed.stats)
    for part, layers in (("enc", deployed.encoder), ("head", deployed.head)):
        for i, (w, b) in enumerate(layers):
            arrays[f"{part}_W{i}"], arrays[f"{part}_b{i}"] = w, b
    header = {"format": FORMAT, "activation": deployed.activation, "obs_dim": deployed.trained_dim,
              "margin": deployed.margin, "meta": deployed.meta}  # fmt: skip
    return arrays, header


def from_arrays(arrays: dict[str, np.ndarray], header: dict[str, Any]) -> NumpySetPolicy:
    """A :class:`NumpySetPolicy` from the arrays and header of an export (:func:`set_arrays`)."""

    def layers(part: str) -> Layers:
        count = sum(1 for key in arrays if key.startswith(f"{part}_W"))
        return [(arrays[f"{part}_W{i}"], arrays[f"{part}_b{i}"]) for i in range(count)]

    stats = {name: arrays[name] for name in ("index", "ctx_mean", "ctx_std", "slot_mean", "slot_std")}
    return NumpySetPolicy(
        layers("enc"), layers("head"), header["activation"], stats, int(header["obs_dim"]), float(header["margin"]),
        header["meta"],
    )  # fmt: skip
