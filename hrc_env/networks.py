"""A small multilayer perceptron in numpy: the forward pass and file format of the learned human model.

The environments run learned models (the human distilled from the game expert, :mod:`hrc_env.humans`) without
torch: a network is a list of ``(W, b)`` layers, an activation between them, and the radial squash
``u = z·tanh(‖z‖)/‖z‖`` onto the unit disc at the end (the output is a normalized action). Batches are rows.

A network may also see the payload–obstacle geometry of its observation (:func:`segment_features`, 4 entries
per obstacle slot appended to the observation): its header's ``geometry`` is then the number of slots.

File format (``.npz``, no pickles): the layers ``W0, b0, W1, b1, ...``, and ``header``, a JSON string with the
format name, the activation, the observation size, the geometry slots (0 when absent), free-form metadata and the
SHA-256 of the layers, checked on loading so that a corrupted or truncated file fails with an error naming it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hrc_env.observation import PARTNER_POSITION

FORMAT = "hrc-mlp-v1"


def _tanh(h: np.ndarray) -> np.ndarray:
    return np.tanh(h, out=h)


def _relu(h: np.ndarray) -> np.ndarray:
    return np.maximum(h, 0.0, out=h)


def _elu(h: np.ndarray) -> np.ndarray:
    return np.where(h > 0.0, h, np.expm1(np.minimum(h, 0.0)))


def _silu(h: np.ndarray) -> np.ndarray:
    # exp(-h) overflows to inf for very negative h, and h / inf is the correct limit (-0): not an error.
    with np.errstate(over="ignore"):
        return h / (1.0 + np.exp(-h))


ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {"tanh": _tanh, "relu": _relu, "elu": _elu, "silu": _silu}
"""Activations by name (those of :data:`training.policy.ACTIVATIONS`)."""

Layers = Sequence[tuple[np.ndarray, np.ndarray]]


def check_layers(layers: Layers, activation: str) -> int:
    """Validate the layer shapes (``W`` of shape ``(out, in)``, chaining into 2 outputs); returns the input size.

    Raises:
        ValueError: unknown activation, or shapes that do not chain into 2 outputs.
    """
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
    if not layers:
        raise ValueError("layers: at least one layer is needed")
    for i, (w, b) in enumerate(layers):
        previous = layers[i - 1][0].shape[0] if i else w.shape[1]
        if w.ndim != 2 or b.shape != (w.shape[0],) or w.shape[1] != previous:
            raise ValueError(f"layers: layer {i} has shapes {w.shape}, {b.shape}; expected (out, {previous}), (out,)")
    if layers[-1][0].shape[0] != 2:
        raise ValueError("layers: the last layer must have 2 outputs")
    return int(layers[0][0].shape[1])


def mlp_actions(layers: Layers, activation: str, x: np.ndarray) -> np.ndarray:
    """Normalized actions ``(B, 2)`` in the unit disc for inputs ``x`` of shape ``(B, in)``."""
    activate = ACTIVATIONS[activation]
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        x = x @ w.T
        x += b
        if i < last:
            x = activate(x)
    r = np.sqrt((x * x).sum(axis=1, keepdims=True) + 1e-12)
    return x * (np.tanh(r) / r)


def segment_features(obs: np.ndarray, n_obstacles: int) -> np.ndarray:
    """Payload–obstacle geometry ``(..., 4K)`` of observations ``(..., 16 + 4K)`` (either agent's).

    The payload is the segment from the own position (the origin of the relative entries) to the partner's,
    ``p``. For each obstacle slot with centre ``o`` and radius ``r``: the clearance ``‖o − t·p‖ − r`` of the
    segment (``t = clip(o·p/‖p‖², 0, 1)`` the closest point), ``t`` itself, and the unit vector from the closest
    point to the centre; zero for absent slots.
    """
    p = obs[..., None, PARTNER_POSITION]
    first = obs.shape[-1] - 4 * n_obstacles - 3  # the obstacle block sits before α, β and the time left
    slots = obs[..., first : first + 4 * n_obstacles].reshape(*obs.shape[:-1], n_obstacles, 4)
    centre, radius, present = slots[..., :2], slots[..., 2], slots[..., 3]
    t = np.clip((centre * p).sum(-1) / ((p * p).sum(-1) + 1e-9), 0.0, 1.0)
    offset = centre - t[..., None] * p
    distance = np.sqrt((offset * offset).sum(-1) + 1e-9)
    unit = offset / distance[..., None] * present[..., None]
    flat = unit.reshape(*unit.shape[:-2], 2 * n_obstacles)
    return np.concatenate([(distance - radius) * present, t * present, flat], axis=-1)


def _digest(layers: Layers) -> str:
    digest = hashlib.sha256()
    for w, b in layers:
        for array in (w, b):
            digest.update(str(array.shape).encode())
            digest.update(np.ascontiguousarray(array, dtype=np.float32).tobytes())
    return digest.hexdigest()


def save_mlp(
    path: str | Path, layers: Layers, activation: str, meta: dict[str, Any] | None = None, geometry: int = 0
) -> Path:
    """Write a network in the module's ``.npz`` format (float32 layers, header with the content hash).

    Args:
        path: The file.
        layers: ``(W, b)`` per layer.
        activation: A name in :data:`ACTIVATIONS`.
        meta: Free-form metadata.
        geometry: Obstacle slots K whose :func:`segment_features` the first layer takes after the observation
            (0: none); the observation then has ``16 + 4K`` entries.
    """
    obs_dim = check_layers(layers, activation) - 4 * _check_geometry(geometry)
    if geometry and obs_dim != 16 + 4 * geometry:
        raise ValueError(f"geometry: {geometry} slots need an observation of {16 + 4 * geometry} entries, the first "
                         f"layer implies {obs_dim}")  # fmt: skip
    layers32 = [(np.asarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)) for w, b in layers]
    header = {"format": FORMAT, "activation": activation, "obs_dim": obs_dim, "geometry": geometry,
              "meta": meta or {}, "sha256": _digest(layers32)}  # fmt: skip
    arrays: dict[str, np.ndarray] = {}
    for i, (w, b) in enumerate(layers32):
        arrays[f"W{i}"], arrays[f"b{i}"] = w, b
    arrays["header"] = np.array(json.dumps(header, default=str))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    with tmp.open("wb") as handle:
        np.savez(handle, **arrays)  # type: ignore[arg-type]
    tmp.replace(path)
    return path


def load_mlp(path: str | Path) -> tuple[list[tuple[np.ndarray, np.ndarray]], str, dict[str, Any]]:
    """Read a network written by :func:`save_mlp`: ``(layers, activation, header)``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a network of this format, or its content hash does not match (corrupted).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"network: no file at {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            count = sum(1 for key in data.files if key.startswith("W"))
            layers = [(data[f"W{i}"], data[f"b{i}"]) for i in range(count)]
    except Exception as error:  # zipfile, numpy and json raise several types for a damaged file
        raise ValueError(f"network {path}: not a readable {FORMAT} file ({type(error).__name__}: {error})") from error
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"network {path}: not a {FORMAT} file")
    if header.get("sha256") != _digest(layers):
        raise ValueError(f"network {path}: content hash mismatch (the file is corrupted or was modified)")
    check_layers(layers, header["activation"])
    header.setdefault("geometry", 0)  # files written before the geometry entry have none
    _check_geometry(header["geometry"])
    return [(w.astype(np.float32), b.astype(np.float32)) for w, b in layers], header["activation"], header


def _check_geometry(geometry: Any) -> int:
    if isinstance(geometry, bool) or not isinstance(geometry, int) or geometry < 0:
        raise ValueError(f"geometry must be an integer in [0, inf), got {geometry!r}")
    return geometry


def network_actions(layers: Layers, activation: str, geometry: int, x: np.ndarray) -> np.ndarray:
    """:func:`mlp_actions` of observations ``x (B, obs_dim)``, with their geometry appended when ``geometry > 0``."""
    if geometry:
        x = np.concatenate([x, segment_features(x, geometry).astype(x.dtype)], axis=-1)
    return mlp_actions(layers, activation, x)
