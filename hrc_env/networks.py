"""A small multilayer perceptron in numpy: the forward pass and file format of the learned human model.

The environments run learned models (the human distilled from the game expert, :mod:`hrc_env.humans`) without
torch: a network is a list of ``(W, b)`` layers, an activation between them, and the radial squash
``u = z·tanh(‖z‖)/‖z‖`` onto the unit disc at the end (the output is a normalized action). Batches are rows.

File format (``.npz``, no pickles): the layers ``W0, b0, W1, b1, ...``, and ``header``, a JSON string with the
format name, the activation, the observation size, free-form metadata and the SHA-256 of the layers, checked on
loading so that a corrupted or truncated file fails with an error naming it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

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


def _digest(layers: Layers) -> str:
    digest = hashlib.sha256()
    for w, b in layers:
        for array in (w, b):
            digest.update(str(array.shape).encode())
            digest.update(np.ascontiguousarray(array, dtype=np.float32).tobytes())
    return digest.hexdigest()


def save_mlp(path: str | Path, layers: Layers, activation: str, meta: dict[str, Any] | None = None) -> Path:
    """Write a network in the module's ``.npz`` format (float32 layers, header with the content hash)."""
    obs_dim = check_layers(layers, activation)
    layers32 = [(np.asarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)) for w, b in layers]
    header = {"format": FORMAT, "activation": activation, "obs_dim": obs_dim, "meta": meta or {},
              "sha256": _digest(layers32)}  # fmt: skip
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
    return [(w.astype(np.float32), b.astype(np.float32)) for w, b in layers], header["activation"], header
