"""Torch-free deployment: the trained policy as a few numpy arrays behind the same ``act(obs)``.

For one observation, TorchScript spends most of its time per call (about twice the numpy export's for an MLP,
``results/imitation/bench_policy.md``) in interpreter and dispatch overhead, not in arithmetic: a 128×128 MLP is
about 20 000 multiply-adds. :class:`NumpyPolicy` evaluates the same folded
network as the TorchScript export (feature selection, input normalisation and obstacle margin folded into the
first layer by :meth:`training.policy.MLPPolicy.deployable`; optional geometry features appended by
:func:`segment_features`) with preallocated buffers and in-place numpy kernels, so a controller loop needs
neither torch nor a GPU runtime. ``scripts/bench_policy.py`` measures it
against TorchScript and the expert in the same run; ``tests/training/test_numpy_policy.py`` checks parity.

The export (:func:`export_numpy`) is a plain ``.npz`` (no pickles): the layers ``W0, b0, W1, b1, ...``, the
activation name and the policy's metadata as JSON, checked on loading like the other formats. The JSON header
carries the SHA-256 of the arrays and the header (:func:`npz_digest`), checked on loading: a corrupted file raises
:class:`~experts.experiment.integrity.CorruptArtefactError` naming it.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from experts.experiment import integrity
from hrc_env.networks import segment_features
from hrc_env.registration import ENV_ID
from training.deploy import numpy_set
from training.deploy.base import REWRITE, DeployedPolicy, check_meta, export_meta, squash

FORMAT = "hrc-policy-npz-v2"
"""The export format written (with a content hash); ``hrc-policy-npz-v1`` files have none and are refused."""
"""How to renew an export of an older format."""


def _elu(h: np.ndarray) -> None:
    np.copyto(h, np.expm1(h), where=h < 0)


def _silu(h: np.ndarray) -> None:
    h /= 1.0 + np.exp(-h)


ACTIVATIONS: dict[str, Callable[[np.ndarray], Any]] = {
    "tanh": lambda h: np.tanh(h, out=h),
    "relu": lambda h: np.maximum(h, 0.0, out=h),
    "elu": _elu,
    "silu": _silu,
}
"""In-place numpy versions of :data:`training.policy.ACTIVATIONS`."""


class NumpyPolicy(DeployedPolicy):
    """``act(obs)`` of a folded MLP in numpy (float32 by default), the same protocol as the expert.

    Args:
        layers: ``(W, b)`` per linear layer, ``W`` of shape ``(out, in)``; the first takes the raw observation.
        activation: A name in :data:`ACTIVATIONS`, applied after every layer but the last.
        meta: The policy's metadata (``obs_dim`` included).
        dtype: Arithmetic type.
        geometry: Obstacle slots K of a policy with geometry features (0: none); the first layer then takes
            ``obs_dim + 4K`` inputs (the observation, then :func:`segment_features`), ``obs_dim = 16 + 4K``.

    Raises:
        ValueError: unknown activation, or layer shapes that do not chain into 2 outputs.
    """

    def __init__(
        self,
        layers: list[tuple[np.ndarray, np.ndarray]],
        activation: str,
        meta: dict[str, Any] | None = None,
        dtype: type = np.float32,
        geometry: int = 0,
    ) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.layers: list[tuple[np.ndarray, np.ndarray]] = [
            (np.ascontiguousarray(w, dtype=dtype), np.ascontiguousarray(b, dtype=dtype)) for w, b in layers
        ]
        for i, (w, b) in enumerate(self.layers):
            previous = self.layers[i - 1][0].shape[0] if i else w.shape[1]
            if w.ndim != 2 or b.shape != (w.shape[0],) or w.shape[1] != previous:
                raise ValueError(
                    f"layers: layer {i} has shapes {w.shape}, {b.shape}; expected (out, {previous}), (out,)"
                )
        if not self.layers or self.layers[-1][0].shape[0] != 2:
            raise ValueError("layers: the last layer must have 2 outputs")
        self.activation = activation
        if isinstance(geometry, bool) or not isinstance(geometry, int) or geometry < 0:
            raise ValueError(f"geometry must be an integer in [0, inf), got {geometry!r}")
        self.geometry = geometry
        self.obs_dim = int(self.layers[0][0].shape[1]) - 4 * geometry
        if geometry and self.obs_dim != 16 + 4 * geometry:
            raise ValueError(
                f"geometry: a policy with {geometry} obstacle slots takes 16 + 4·{geometry} observation entries, "
                f"its first layer implies {self.obs_dim}"
            )
        if meta is not None and "obs_dim" in meta and int(meta["obs_dim"]) != self.obs_dim:
            raise ValueError(f"meta: obs_dim {meta['obs_dim']} does not match the layers ({self.obs_dim})")
        super().__init__(self.obs_dim, meta)
        self.dtype = dtype
        self._activate = ACTIVATIONS[activation]
        self._buffers: list[np.ndarray] = [np.empty(w.shape[0], dtype=dtype) for w, _ in self.layers]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation, inside the unit disc."""
        x = self.check_obs(obs, self.dtype)
        if self.geometry:
            x = self._with_geometry(x)
        last = len(self.layers) - 1
        for i, ((w, b), out) in enumerate(zip(self.layers, self._buffers, strict=True)):
            np.dot(w, x, out=out)
            np.add(out, b, out=out)
            if i < last:
                self._activate(out)
            x = out
        return squash(float(x[0]), float(x[1]))

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, obs_dim)``."""
        x = self.check_batch(obs, self.dtype)
        if self.geometry:
            x = self._with_geometry(x)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            if i < len(self.layers) - 1:
                self._activate(x)
        r = np.sqrt((x * x).sum(axis=1, keepdims=True) + 1e-12)
        return (x * (np.tanh(r) / r)).astype(np.float64)

    def _with_geometry(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, segment_features(obs, self.geometry)], axis=-1)


def numpy_policy(policy: Any, dtype: type = np.float32) -> Any:
    """The numpy runtime of a policy.

    A :class:`NumpyPolicy` for an MLP (its deployable, folded form), a
    :class:`~training.deploy.numpy_set.NumpySetPolicy` for a set policy.
    """
    if policy.config.is_set:
        return numpy_set.numpy_set_policy(policy)
    deployed = policy.deployable()
    layers = [
        (module.weight.detach().numpy(), module.bias.detach().numpy())
        for module in deployed.net
        if hasattr(module, "weight")  # the linear layers; activations have no parameters
    ]
    meta = export_meta(policy)
    geometry = policy.n_obstacles if policy.config.geometry else 0
    return NumpyPolicy(layers, policy.config.activation, meta, dtype, geometry)


def npz_digest(arrays: dict[str, np.ndarray], header: dict[str, Any]) -> str:
    """SHA-256 of an export: every array but the header in name order, then the header without its hash."""
    digest = integrity.Digest()
    for name in sorted(arrays):
        if name != "header":
            digest.array(name, arrays[name])
    return digest.json("header", integrity.without_hash(header)).hexdigest()


def export_numpy(policy: Any, path: str | Path) -> Path:
    """Write the folded policy as a pickle-free ``.npz`` with its content hash (see the module), atomically."""
    deployed = numpy_policy(policy)
    if isinstance(deployed, numpy_set.NumpySetPolicy):
        arrays, header = numpy_set.set_arrays(deployed)
    else:
        arrays = {f"{kind}{i}": a for i, (w, b) in enumerate(deployed.layers) for kind, a in (("W", w), ("b", b))}
        header = {"format": FORMAT, "activation": deployed.activation, "meta": deployed.meta,
                  "geometry": deployed.geometry}  # fmt: skip
    header = json.loads(json.dumps(header, default=str))  # the hash covers the header as it is read back
    header[integrity.HASH_KEY] = npz_digest(arrays, header)
    buffer = io.BytesIO()
    np.savez(buffer, header=np.array(json.dumps(header)), **arrays)  # type: ignore[arg-type]
    return integrity.atomic_write(path, buffer.getvalue())


def load_numpy(path: str | Path, *, env_id: str = ENV_ID, obs_dim: int | None = None) -> Any:
    """The numpy runtime of an :func:`export_numpy` file (an MLP's or a set policy's; hash and metadata checked).

    Raises:
        FileNotFoundError: no such file.
        CorruptArtefactError: the file is corrupted, truncated, of an older format or not an export of this
            project (a ``ValueError``).
        ValueError: an export for another env id/version or observation size.
    """
    path = Path(path)
    kind = f"{FORMAT} export"
    data = integrity.read_bytes(path, "policy: no numpy export")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
        header = json.loads(str(arrays["header"]))
        found = header["format"]
    except Exception as error:  # numpy, zipfile and json raise many types for damaged or foreign files
        raise integrity.unreadable(path, kind, error) from error
    if found == "hrc-policy-npz-v1":
        raise integrity.no_hash(path, REWRITE)
    if found not in (FORMAT, numpy_set.FORMAT):
        raise integrity.unreadable(path, kind, f"format {found!r}")
    integrity.verify(path, header.get(integrity.HASH_KEY), npz_digest(arrays, header))
    meta = header["meta"]
    check_meta(meta, f"policy {path}", env_id, obs_dim)
    if found == numpy_set.FORMAT:
        return numpy_set.from_arrays(arrays, header)
    count = sum(1 for name in arrays if name.startswith("W"))
    layers = [(arrays[f"W{i}"], arrays[f"b{i}"]) for i in range(count)]
    return NumpyPolicy(layers, header["activation"], meta, geometry=int(header["geometry"]))
