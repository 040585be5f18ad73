"""ONNX deployment (optional ``[onnx]`` extra): any ONNX runtime, here onnxruntime behind ``act(obs)``.

:func:`export_onnx` writes the deployable (folded) network of :meth:`training.policy.MLPPolicy.deployable`
through ``torch.onnx`` (its ``torch.export``-based exporter) with a dynamic batch axis; the policy's metadata
sits as JSON in the model's ``metadata_props`` (key ``meta.json``) and is checked on loading. C, C++, C#,
Java, JavaScript and embedded runtimes read the same file. Needs ``pip install ".[onnx]"``.

``meta.json`` also holds the SHA-256 of the model serialized without its ``metadata_props`` and of the metadata
(:func:`onnx_digest`), checked by :func:`load_onnx`, which hands onnxruntime the very bytes it checked: a
corrupted file raises :class:`~experts.experiment.integrity.CorruptArtefactError` naming it. Exports without
the hash are refused.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from experts.experiment import integrity
from hrc_env.registration import ENV_ID
from training.deploy.base import REWRITE, DeployedPolicy, check_meta, export_meta

KIND = "ONNX policy export"
ONNX_EXTRA = 'ONNX export needs the optional dependencies: pip install -c constraints.txt -e ".[onnx]"'


def _require(*modules: str) -> None:
    import importlib.util

    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise ImportError(f"{ONNX_EXTRA} (missing: {', '.join(missing)})")


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    # The exporter reports its passes on stdout and warns about torch internals; neither is the user's concern.
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def export_onnx(policy: Any, path: str | Path) -> Path:
    """Write an :class:`~training.policy.MLPPolicy` as ONNX (``obs (B, obs_dim)`` → ``action (B, 2)``).

    Raises:
        ImportError: ``onnx`` or ``onnxscript`` is not installed (the ``[onnx]`` extra).
    """
    _require("onnx", "onnxscript")
    import onnx
    import torch

    module = policy.deployable()
    example = torch.zeros(2, policy.obs_dim)
    with _quiet():
        program = torch.onnx.export(
            module,
            (example,),
            dynamo=True,
            input_names=["obs"],
            output_names=["action"],
            dynamic_shapes=({0: torch.export.Dim("batch")},),
            verbose=False,
        )
    model = program.model_proto  # type: ignore[union-attr]
    meta = dict(export_meta(policy), any_slots=False)  # the graph is exported for the training slot count
    meta[integrity.HASH_KEY] = onnx_digest(model, meta)
    entry = model.metadata_props.add()
    entry.key, entry.value = "meta.json", json.dumps(meta)
    onnx.checker.check_model(model)
    return integrity.atomic_write(path, model.SerializeToString(deterministic=True))


def onnx_digest(model: Any, meta: dict[str, Any]) -> str:
    """SHA-256 of an ONNX model serialized without its ``metadata_props``, then of the metadata without its hash."""
    import onnx

    bare = onnx.ModelProto()
    bare.CopyFrom(model)
    del bare.metadata_props[:]
    digest = integrity.Digest().blob("model", bare.SerializeToString(deterministic=True))
    return digest.json("meta", integrity.without_hash(meta)).hexdigest()


class OnnxPolicy(DeployedPolicy):
    """``act(obs)`` of an ONNX export through onnxruntime (one intra-op thread by default).

    Args:
        model: The ``.onnx`` file, or its bytes.
        meta: Its metadata (``obs_dim`` included).
        threads: onnxruntime intra-op threads.
    """

    def __init__(self, model: str | Path | bytes, meta: dict[str, Any], threads: int = 1) -> None:
        _require("onnxruntime")
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
        source = model if isinstance(model, bytes) else str(model)
        self.session = onnxruntime.InferenceSession(source, options, providers=["CPUExecutionProvider"])
        super().__init__(int(meta["obs_dim"]), meta)
        self._input = self.session.get_inputs()[0].name

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation."""
        x = self.check_obs(obs)
        return self.session.run(None, {self._input: x[None]})[0][0].astype(np.float64)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, obs_dim)``."""
        x = self.check_batch(obs)
        return self.session.run(None, {self._input: x})[0]


def load_onnx(path: str | Path, *, env_id: str = ENV_ID, obs_dim: int | None = None) -> OnnxPolicy:
    """An :class:`OnnxPolicy` from :func:`export_onnx` (content hash and metadata checked).

    Raises:
        FileNotFoundError: no such file.
        CorruptArtefactError: the file is corrupted, truncated, without a hash or not an ONNX export of this
            project (a ``ValueError``).
        ValueError: an export for another env id/version or observation size.
        ImportError: ``onnx`` or ``onnxruntime`` is not installed.
    """
    _require("onnx", "onnxruntime")
    import onnx

    path = Path(path)
    data = integrity.read_bytes(path, "policy: no ONNX file")
    try:
        model = onnx.load_model_from_string(data)
        meta = json.loads({p.key: p.value for p in model.metadata_props}["meta.json"])
        if not isinstance(meta, dict):
            raise TypeError("meta.json holds no JSON object")
    except Exception as error:  # protobuf raises its own DecodeError for damaged or foreign files
        raise integrity.unreadable(path, KIND, error) from error
    if integrity.HASH_KEY not in meta:
        raise integrity.no_hash(path, REWRITE)
    integrity.verify(path, meta[integrity.HASH_KEY], onnx_digest(model, meta))
    check_meta(meta, f"policy {path}", env_id, obs_dim)
    return OnnxPolicy(data, meta)
