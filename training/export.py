"""Exports of a trained policy for other runtimes, and ``hrc export``.

Three formats share the deployable (folded) network of :meth:`training.policy.MLPPolicy.deployable` and the
policy's metadata, which every loader checks (env id and version, observation size):

* TorchScript ``.ts`` (:func:`training.policy.export_torchscript`): C++ ``torch::jit::load``, or Python;
* numpy ``.npz`` (:func:`training.numpy_policy.export_numpy`): no torch at all;
* ONNX ``.onnx`` (:func:`export_onnx`, optional): any ONNX runtime (C, C++, C#, Java, JavaScript, embedded
  targets). Exported by ``torch.onnx`` (its ``torch.export``-based exporter) with a dynamic batch axis; the
  metadata sits as JSON in the model's ``metadata_props`` (key ``meta.json``). :class:`OnnxPolicy` runs it
  through onnxruntime behind the same ``act(obs)`` as the expert. Needs ``pip install ".[onnx]"``.

``hrc export POLICY.pt --out DIR --formats onnx ts npz`` writes any of them from a checkpoint;
``hrc train`` and ``hrc dagger`` already write ``policy.ts`` and ``policy.npz`` next to ``policy.pt``.
"""

from __future__ import annotations

import argparse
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

FORMATS = ("onnx", "ts", "npz")
"""File formats of ``hrc export`` (their suffixes)."""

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
    meta = dict(policy.meta, obs_dim=policy.obs_dim, obstacle_margin=policy.obstacle_margin)
    entry = model.metadata_props.add()
    entry.key, entry.value = "meta.json", json.dumps(meta, default=str)
    onnx.checker.check_model(model)
    tmp = path.with_suffix(".tmp")
    onnx.save(model, str(tmp))
    tmp.replace(path)
    return path


class OnnxPolicy:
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
        self.meta = dict(meta)
        self.obs_dim = int(meta["obs_dim"])
        self._input = self.session.get_inputs()[0].name

    def reset(self) -> None:
        """Stateless: nothing to reset."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape != (self.obs_dim,):
            raise ValueError(f"obs must have shape ({self.obs_dim},) for this policy, got {x.shape}")
        return self.session.run(None, {self._input: x[None]})[0][0].astype(np.float64)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, obs_dim)``."""
        x = np.ascontiguousarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (B, {self.obs_dim}) for this policy, got {x.shape}")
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

    from training.policy import check_meta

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


def export(policy_path: str | Path, out: str | Path, formats: tuple[str, ...] = FORMATS) -> dict[str, Path]:
    """Write the exports ``formats`` (names in :data:`FORMATS`) of checkpoint ``policy_path`` into ``out``."""
    from training.numpy_policy import export_numpy
    from training.policy import export_torchscript, load_policy

    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ValueError(f"formats must be one or more of {FORMATS}, got {list(formats)}")
    policy = load_policy(policy_path)
    out = Path(out)
    writers = {"onnx": export_onnx, "ts": export_torchscript, "npz": export_numpy}
    return {f: writers[f](policy, out / f"policy.{f}") for f in formats}


def main(args: argparse.Namespace) -> int:
    """``hrc export``."""
    for name, path in export(args.policy, args.out, tuple(args.formats)).items():
        print(f"{name}: {path}")
    return 0


def register(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``hrc export``."""
    parser.add_argument("policy", help="policy checkpoint (.pt)")
    parser.add_argument("--out", required=True, help="directory for policy.onnx / policy.ts / policy.npz")
    parser.add_argument("--formats", nargs="+", choices=FORMATS, default=list(FORMATS))
    parser.set_defaults(func=main)
