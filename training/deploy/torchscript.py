"""TorchScript deployment: the folded network scripted and frozen, behind ``act(obs)``.

:func:`export_torchscript` scripts the deployable form of a policy (:meth:`training.policy.MLPPolicy.deployable`:
feature selection, input normalisation and obstacle margin folded into the first layer), freezes it for
inference and stores the policy's metadata in the archive's ``meta.json``; C++ loads it with
``torch::jit::load``. :class:`TorchPolicy` runs any torch module (eager or scripted) behind the numpy
``act(obs)`` of the project's controllers.

The archive is a zip file; ``meta.json`` also holds the SHA-256 of the other members and the metadata
(:func:`torchscript_digest`), checked by :func:`load_torchscript` before torch reads the archive (torch itself
does not check the members' CRCs): a corrupted file raises
:class:`~experts.experiment.integrity.CorruptArtefactError` naming it. Exports without the hash are refused.
"""

from __future__ import annotations

import contextlib
import io
import json
import warnings
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from experts.experiment import integrity
from hrc_env.registration import ENV_ID
from training.deploy.base import REWRITE, DeployedPolicy, check_meta, export_meta, squash


@contextlib.contextmanager
def quiet_jit() -> Iterator[None]:
    """Silence TorchScript's deprecation warnings (torch ≥ 2.10) around a scripting or loading call.

    TorchScript is still the portable, Python-free deployment format the project promises (C++
    ``torch::jit::load``), so the warnings are silenced here rather than in every caller.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.jit")
        yield


def script(policy: Any) -> torch.jit.ScriptModule:
    """The deployable policy, scripted, frozen and optimised for inference (``forward`` and ``raw``)."""
    with quiet_jit():
        return torch.jit.optimize_for_inference(torch.jit.script(policy.deployable()), other_methods=["raw"])


META = "extra/meta.json"
"""The archive member (below the archive's root folder) that holds the metadata and the content hash."""
UNHASHED = (META, ".data/serialization_id")
"""Members the hash leaves out: the metadata (hashed as JSON instead) and the random id of every save."""
KIND = "TorchScript policy export"


def _members(data: bytes) -> dict[str, bytes]:
    """The members of a TorchScript archive by name below its root folder (CRCs checked by ``zipfile``)."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        return {name.partition("/")[2]: archive.read(name) for name in archive.namelist()}


def torchscript_digest(members: dict[str, bytes], meta: dict[str, Any]) -> str:
    """SHA-256 of an archive: its members but :data:`UNHASHED` in name order, then the metadata without its hash."""
    digest = integrity.Digest()
    for name in sorted(set(members) - set(UNHASHED)):
        digest.blob(name, members[name])
    return digest.json("meta", integrity.without_hash(meta)).hexdigest()


def _save(scripted: torch.jit.ScriptModule, meta: dict[str, Any]) -> bytes:
    buffer = io.BytesIO()
    with quiet_jit():
        torch.jit.save(scripted, buffer, _extra_files={"meta.json": json.dumps(meta)})
    return buffer.getvalue()


def export_torchscript(policy: Any, path: str | Path) -> Path:
    """Script, freeze and save the deployable policy, atomically; metadata and hash go in ``meta.json``.

    The module is saved twice, the second time with the hash of the first in its metadata: saving one scripted
    module writes the same members each time but the random ``serialization_id`` (checked below).
    """
    scripted = script(policy)
    meta = export_meta(policy)
    meta[integrity.HASH_KEY] = torchscript_digest(_members(_save(scripted, meta)), meta)
    data = _save(scripted, meta)
    if torchscript_digest(_members(data), meta) != meta[integrity.HASH_KEY]:
        raise RuntimeError("torch.jit.save wrote different archives for one module; cannot record its hash")
    return integrity.atomic_write(path, data)


def load_torchscript(path: str | Path, *, env_id: str = ENV_ID, obs_dim: int | None = None) -> TorchPolicy:
    """A :class:`TorchPolicy` around an exported TorchScript policy (content hash and metadata checked).

    Raises:
        FileNotFoundError: no such file.
        CorruptArtefactError: the file is corrupted, truncated, without a hash or not a policy export (a
            ``ValueError``).
        ValueError: a policy for another env id/version or observation size.
    """
    path = Path(path)
    data = integrity.read_bytes(path, "policy: no TorchScript file")
    try:
        members = _members(data)
        meta = json.loads(members[META])
        if not isinstance(meta, dict):
            raise TypeError(f"{META} holds no JSON object")
    except Exception as error:  # zipfile and json raise many types for damaged or foreign files
        raise integrity.unreadable(path, KIND, error) from error
    if integrity.HASH_KEY not in meta:
        raise integrity.no_hash(path, REWRITE)
    integrity.verify(path, meta[integrity.HASH_KEY], torchscript_digest(members, meta))
    try:
        with quiet_jit():
            module = torch.jit.load(io.BytesIO(data), map_location="cpu")
    except Exception as error:  # a hashed archive that torch cannot read was not written by export_torchscript
        raise integrity.unreadable(path, KIND, error) from error
    check_meta(meta, f"policy {path}", env_id, obs_dim)
    return TorchPolicy(module, int(meta["obs_dim"]), meta)


class TorchPolicy(DeployedPolicy):
    """Numpy ``act(obs)`` around a torch policy module (eager or TorchScript), like the expert's protocol.

    Args:
        module: Maps a float32 ``(obs_dim,)`` or ``(B, obs_dim)`` tensor to actions; if it has ``raw`` (the
            output before the squash), one observation is squashed in plain floats.
        obs_dim: Observation length.
        meta: The policy's metadata.
    """

    def __init__(self, module: Any, obs_dim: int, meta: dict[str, Any] | None = None) -> None:
        # a set policy takes any number of obstacle slots (its exports record it in the metadata)
        super().__init__(obs_dim, meta, any_slots=bool((meta or {}).get("any_slots", False)))
        self.module = module
        self._raw = getattr(module, "raw", None)
        # One input tensor whose memory a numpy view shares: an observation is copied in, not wrapped anew
        # (so one TorchPolicy serves one control loop at a time). A frozen TorchScript module has no
        # parameters, so nothing records a graph and the no_grad context (1-2 us per call) can be skipped.
        self._input = torch.zeros(self.obs_dim)
        self._input_np = self._input.numpy()
        self._grad_free = not any(p.requires_grad for p in module.parameters())

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action ``(2,)`` (float64) for one observation."""
        x = np.asarray(obs)
        if x.shape != (self.obs_dim,):
            return self.act_batch(self.check_obs(x)[None])[0].astype(np.float64)  # another slot count
        self._input_np[:] = x
        if self._raw is None or not self._grad_free:
            with torch.no_grad():
                if self._raw is None:
                    return self.module(self._input).numpy().astype(np.float64)
                zx, zy = self._raw(self._input).tolist()
        else:
            zx, zy = self._raw(self._input).tolist()
        return squash(zx, zy)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, obs_dim)``."""
        x = self.check_batch(obs)
        with torch.no_grad():
            return self.module(torch.from_numpy(x)).numpy()
