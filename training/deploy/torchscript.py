"""TorchScript deployment: the folded network scripted and frozen, behind ``act(obs)``.

:func:`export_torchscript` scripts the deployable form of a policy (:meth:`training.policy.MLPPolicy.deployable`:
feature selection, input normalisation and obstacle margin folded into the first layer), freezes it for
inference and stores the policy's metadata in the archive's ``meta.json``; C++ loads it with
``torch::jit::load``. :class:`TorchPolicy` runs any torch module (eager or scripted) behind the numpy
``act(obs)`` of the project's controllers.
"""

from __future__ import annotations

import contextlib
import json
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrc_env.registration import ENV_ID
from training.deploy.base import DeployedPolicy, check_meta, export_meta, squash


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


def export_torchscript(policy: Any, path: str | Path) -> Path:
    """Script, freeze and save the deployable policy; the metadata goes in the archive's ``meta.json``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scripted = script(policy)
    meta = export_meta(policy)
    with quiet_jit():
        torch.jit.save(scripted, str(path), _extra_files={"meta.json": json.dumps(meta, default=str)})
    return path


def load_torchscript(path: str | Path, *, env_id: str = ENV_ID, obs_dim: int | None = None) -> TorchPolicy:
    """A :class:`TorchPolicy` around an exported TorchScript policy (metadata checked on loading).

    Raises:
        FileNotFoundError: no such file.
        ValueError: a policy for another env id/version or observation size.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy: no TorchScript file at {path}")
    extra = {"meta.json": ""}
    with quiet_jit():
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    meta = json.loads(extra["meta.json"] or "{}")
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
