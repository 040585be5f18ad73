"""ONNX deployment (optional ``[onnx]`` extra): any ONNX runtime, here onnxruntime behind ``act(obs)``.

:func:`export_onnx` writes the deployable (folded) network of :meth:`training.policy.MLPPolicy.deployable`
through ``torch.onnx`` (its ``torch.export``-based exporter) with a dynamic batch axis; the policy's metadata
sits as JSON in the model's ``metadata_props`` (key ``meta.json``) and is checked on loading. C, C++, C#,
Java, JavaScript and embedded runtimes read the same file. Needs ``pip install ".[onnx]"``.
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

from hrc_env.registration import ENV_ID
from training.deploy.base import DeployedPolicy, check_meta, export_meta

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

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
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
    entry = model.metadata_props.add()
    entry.key, entry.value = "meta.json", json.dumps(meta, default=str)
    onnx.checker.check_model(model)
    tmp = path.with_suffix(".tmp")
    onnx.save(model, str(tmp))
    tmp.replace(path)
    return path


class OnnxPolicy(DeployedPolicy):
    """``act(obs)`` of an ONNX export through onnxruntime (one intra-op thread by default).

    Args:
        path: The ``.onnx`` file.
        meta: Its metadata (``obs_dim`` included).
        threads: onnxruntime intra-op threads.
    """

    def __init__(self, path: str | Path, meta: dict[str, Any], threads: int = 1) -> None:
        _require("onnxruntime")
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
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
    """An :class:`OnnxPolicy` from :func:`export_onnx` (metadata checked as for the other formats).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not an ONNX export of this project, or one for another env id/version or observation size.
        ImportError: ``onnx`` or ``onnxruntime`` is not installed.
    """
    _require("onnx", "onnxruntime")
    import onnx

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy: no ONNX file at {path}")
    try:
        model = onnx.load(str(path), load_external_data=False)
        props = {p.key: p.value for p in model.metadata_props}
        meta = json.loads(props["meta.json"])
    except Exception as error:  # protobuf raises its own DecodeError for foreign files
        raise ValueError(f"policy: {path} is not an ONNX policy export ({type(error).__name__}: {error})") from error
    check_meta(meta, f"policy {path}", env_id, obs_dim)
    return OnnxPolicy(path, meta)
