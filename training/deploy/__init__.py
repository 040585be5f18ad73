"""Deployed policies: one ``act(obs)`` runtime per export format, and the exports themselves.

Three formats share the deployable (folded) network of :meth:`training.policy.MLPPolicy.deployable` and the
policy's metadata, which every loader checks (env id and version, observation size):

* TorchScript ``.ts`` (:mod:`training.deploy.torchscript`): C++ ``torch::jit::load``, or Python;
* numpy ``.npz`` (:mod:`training.deploy.numpy`): no torch at all;
* ONNX ``.onnx`` (:mod:`training.deploy.onnx`, optional): any ONNX runtime.

Every policy also exports as C (``.c`` and ``.h``, :mod:`training.deploy.native`): a self-contained controller
with the weights built in, for a robot's own code, and the fastest for one observation;
:func:`training.deploy.native.native_policy` compiles it for Python from the numpy export.

:func:`load_controller` reads any of the three (or a ``.pt`` checkpoint) into an ``act(obs)`` controller;
:func:`export` writes them from a checkpoint (``hrc export``); :func:`save_deployment` writes the checkpoint
with its TorchScript and numpy exports, as training does. The runtimes share :mod:`training.deploy.base`.
Importing this package imports no runtime: the numpy one works without torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from hrc_env.config import check_range
from hrc_env.registration import ENV_ID

FORMATS = ("onnx", "ts", "npz", "c")
"""Export formats of :func:`export` (their file suffixes)."""
DEFAULT_FORMATS = ("onnx", "ts", "npz")
"""What ``hrc export`` writes unless told."""


@dataclass(frozen=True)
class ExportConfig:
    """What ``hrc export`` writes."""

    policy: str
    """The policy checkpoint (``.pt``)."""
    out: str
    """Output folder for ``policy.onnx``, ``policy.ts``, ``policy.npz`` (and ``policy.c`` with ``policy.h``)."""
    formats: tuple[Literal["onnx", "ts", "npz", "c"], ...] = DEFAULT_FORMATS  # type: ignore[assignment]
    """The formats to write."""
    obstacle_margin: float | None = None
    """δ [m] added to the radius of every present obstacle the exports see, in [0, 1], folded into them;
    ``None`` keeps the checkpoint's own."""

    def __post_init__(self) -> None:
        if not self.formats or set(self.formats) - set(FORMATS):
            raise ValueError(f"formats must be one or more of {FORMATS}, got {list(self.formats)}")
        if self.obstacle_margin is not None:
            check_range("obstacle_margin", self.obstacle_margin, 0.0, 1.0, closed=True)
        if not Path(self.policy).is_file():
            raise FileNotFoundError(f"policy: no checkpoint at {self.policy}")


def load_controller(
    path: str | Path, *, env_id: str = ENV_ID, obs_dim: int | None = None, obstacle_margin: float | None = None
) -> Any:
    """The ``act(obs)`` of a policy file.

    A checkpoint (``.pt``), an export (TorchScript ``.ts``, numpy ``.npz``, ONNX ``.onnx``), or a
    Stable-Baselines3 model (``.zip``).

    ``obstacle_margin`` overrides a checkpoint's margin; an export has its margin folded in, so asking for
    another one is an error.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a policy of this project, or one for another env id/version or observation size.
    """
    suffix = Path(path).suffix
    if suffix == ".zip":
        from training.deploy.sb3 import SB3Controller

        return SB3Controller(path)
    if suffix == ".npz":
        from training.deploy.numpy import load_numpy

        controller: Any = load_numpy(path, env_id=env_id, obs_dim=obs_dim)
    elif suffix == ".onnx":
        from training.deploy.onnx import load_onnx

        controller = load_onnx(path, env_id=env_id, obs_dim=obs_dim)
    elif suffix in (".ts", ".jit"):
        from training.deploy.torchscript import load_torchscript

        controller = load_torchscript(path, env_id=env_id, obs_dim=obs_dim)
    else:
        from training.deploy.torchscript import TorchPolicy, export_meta, script
        from training.policy import load_policy

        policy = load_policy(path, env_id=env_id, obs_dim=obs_dim, obstacle_margin=obstacle_margin)
        return TorchPolicy(script(policy), policy.obs_dim, export_meta(policy))
    stored = float(controller.meta.get("obstacle_margin", 0.0))
    if obstacle_margin is not None:
        from training.policy import check_margin  # torch: only when a margin is asked for

        if check_margin(obstacle_margin) != stored:
            raise ValueError(
                f"policy {path}: an export has its obstacle margin ({stored}) built in; "
                "pass the .pt checkpoint to use another one"
            )
    return controller


def save_deployment(policy: Any, directory: str | Path) -> Path:
    """``policy.pt`` (checkpoint), ``policy.ts`` (TorchScript) and ``policy.npz`` (numpy) in ``directory``.

    Returns:
        The checkpoint's path.
    """
    from training.deploy.numpy import export_numpy
    from training.deploy.torchscript import export_torchscript
    from training.policy import save_policy

    directory = Path(directory)
    path = save_policy(policy, directory / "policy.pt")
    export_torchscript(policy.eval(), directory / "policy.ts")
    export_numpy(policy, directory / "policy.npz")
    return path


def export(
    policy_path: str | Path,
    out: str | Path,
    formats: tuple[str, ...] = DEFAULT_FORMATS,
    obstacle_margin: float | None = None,
) -> dict[str, Path]:
    """Write the exports ``formats`` (names in :data:`FORMATS`) of checkpoint ``policy_path`` into ``out``.

    ``obstacle_margin`` replaces the checkpoint's margin δ [m] in the exports (``None`` keeps it).

    Raises:
        ValueError: an unknown format.
    """
    from training.deploy.native import export_c
    from training.deploy.numpy import export_numpy
    from training.deploy.onnx import export_onnx
    from training.deploy.torchscript import export_torchscript
    from training.policy import load_policy

    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ValueError(f"formats must be one or more of {FORMATS}, got {list(formats)}")
    policy = load_policy(policy_path, obstacle_margin=obstacle_margin)
    out = Path(out)
    writers = {"onnx": export_onnx, "ts": export_torchscript, "npz": export_numpy, "c": export_c}
    return {f: writers[f](policy, out / f"policy.{f}") for f in formats}
