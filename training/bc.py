"""``hrc train``: behaviour cloning of a policy (an MLP or the set policy) on expert demonstrations.

Mean-squared error between the policy's action and the expert's, Adam, a validation split by episode, early
stopping on the validation loss, and the best checkpoint kept (``policy.pt``, written atomically whenever
the validation loss improves) plus its TorchScript export (``policy.ts``). Every epoch appends a row to
``log.csv`` (TensorBoard too with ``tensorboard=True``, if installed) and saves ``last.pt`` (weights,
optimiser, generator state and history), so an interrupted run resumes (``resume=True``) and ends exactly as
an uninterrupted one would. All randomness (initial weights, split, batch order) comes from ``config.seed``.
"""

from __future__ import annotations

import csv
import math
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import torch
from tqdm.auto import tqdm

from experts.experiment.version import code_label
from training.data import LABEL_FILTERS, Demonstrations, LabelFilter
from training.dataset import DEFAULT_DATASET_ID
from training.deploy import save_deployment
from training.policy import AnyPolicy, PolicyConfig, check_margin, make_policy
from training.symmetry import PlanarAugmentation

LossSpace = Literal["action", "symlog", "mixed", "calibrated"]
LOSS_SPACES: tuple[str, ...] = typing.get_args(LossSpace)
"""Where behaviour cloning takes its squared error (:attr:`BCConfig.loss_space`)."""


@dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning hyper-parameters; the defaults are the recipe of the shipped ``bc_mixed`` network.

    Attributes:
        epochs: Maximum epochs, in ``[1, 10⁵]``.
        batch_size: Minibatch size, in ``[1, 10⁶]``.
        lr: Adam learning rate, in ``(0, 1)``.
        lr_patience: Epochs without a validation improvement before the learning rate is multiplied by
            ``lr_factor`` (``ReduceLROnPlateau``), in ``[0, inf)``; 0 keeps it constant.
        lr_factor: The learning-rate decay factor, in ``(0, 1)``.
        weight_decay: Adam weight decay, in ``[0, 1)``.
        val_fraction: Fraction of episodes held out for validation, in ``[0, 1)`` (0: no early stopping).
        patience: Epochs without a validation improvement before stopping, in ``[1, inf)``.
        seed: Seed of the weights, the split and the batch order.
        device: ``"cpu"`` or ``"cuda"`` (``"cuda:N"``), when available.
        label_filter: Which labels to train on, one of :data:`training.data.LABEL_FILTERS`.
        tensorboard: Also log to TensorBoard (needs the ``tensorboard`` package).
        augment: Train on randomly rotated and mirrored copies of each minibatch (the task's planar symmetry,
            :mod:`training.symmetry`); the input statistics are then those of the symmetrised data.
        obstacle_margin: The obstacle margin δ [m] the saved policy (``policy.pt``/``.ts``/``.npz``, the returned
            policy) runs with, in ``[0, 1]`` (:mod:`training.policy`); training itself always sees the true
            radii.
        action_weight: κ ≥ 0 of the per-label loss weight ``w = 1 + κ‖a‖²`` (normalised to mean 1 over the
            training split; validation uses the same weights). The expert's labels are small almost everywhere
            (93 % have ‖a‖ < 0.2 on the 2000-episode data) and large exactly where it matters, near obstacles:
            unweighted, the rare large corrections are learnt at 25–77 % of their size. ``0`` is plain MSE.
        loss_space: Where the squared error is taken, one of :data:`LOSS_SPACES`. ``"action"`` is plain MSE.
            ``"symlog"`` takes it after the radial log map :func:`symlog_actions` of prediction and label
            (DreamerV3's symlog targets, made radial so the planar augmentation stays exact): labels span 0.005
            to 1, and near the goal the expert's actions are about 0.01, which plain MSE learns as 0, so the
            robot stalls a few centimetres short. ``"mixed"`` (the default) is the sum of both: the symlog map
            compresses the large labels (for c = 0.02 its slope at ‖a‖ = 0.5 is 1/26 of its slope at 0), so on
            its own it learns the rare large corrections near obstacles at about half their size, and the
            plain term keeps them. ``"calibrated"`` is ``mixed`` with the symlog term linearised at the
            prediction and its slope held fixed (stop-gradient),
            ``‖p − a‖²·(1 + 1/(ln(1 + 1/c)·(c + ‖p‖))²)``: its weight depends on the input only, so its
            minimiser is the conditional mean of the labels, which ``symlog`` and ``mixed`` are not (the
            symlog map is concave in ``‖a‖``, so where a label's size is uncertain they predict less than its
            mean). Validation (early stopping, the best checkpoint) uses the same space; the comparison of the
            four is in ``results/imitation/evaluation.md``.
        loss_scale: The symlog scale ``c`` in ``(0, 1]``: actions well below ``c`` are amplified by about
            ``1 / (c·ln(1 + 1/c))``.
    """

    epochs: int = 600
    batch_size: int = 512
    lr: float = 1e-3
    lr_patience: int = 10
    lr_factor: float = 0.5
    weight_decay: float = 0.0
    val_fraction: float = 0.1
    patience: int = 60
    seed: int = 0
    device: str = "cpu"
    label_filter: LabelFilter = "no_unrecovered"
    tensorboard: bool = False
    augment: bool = True
    obstacle_margin: float = 0.0
    action_weight: float = 0.0
    loss_space: LossSpace = "mixed"
    loss_scale: float = 0.02

    def __post_init__(self) -> None:
        if self.loss_space not in LOSS_SPACES:
            raise ValueError(f"loss_space must be one of {LOSS_SPACES}, got {self.loss_space!r}")
        if not (isinstance(self.loss_scale, (int, float)) and math.isfinite(self.loss_scale)):
            raise ValueError(f"loss_scale must be a number in (0, 1], got {self.loss_scale!r}")
        if not 0 < self.loss_scale <= 1:
            raise ValueError(f"loss_scale must be in (0, 1], got {self.loss_scale!r}")
        check_margin(self.obstacle_margin)
        if isinstance(self.action_weight, bool) or not isinstance(self.action_weight, (int, float)):
            raise ValueError(f"action_weight must be a number in [0, 1e6], got {self.action_weight!r}")
        if not (math.isfinite(self.action_weight) and 0 <= self.action_weight <= 1e6):
            raise ValueError(f"action_weight must be in [0, 1e6], got {self.action_weight!r}")
        _integer("epochs", self.epochs, 1, 10**5)
        _integer("batch_size", self.batch_size, 1, 10**6)
        _integer("patience", self.patience, 1, 10**9)
        _integer("seed", self.seed, 0, 2**63 - 1)
        if not (math.isfinite(self.lr) and 0 < self.lr < 1):
            raise ValueError(f"lr must be in (0, 1), got {self.lr!r}")
        _integer("lr_patience", self.lr_patience, 0, 10**9)
        if not (math.isfinite(self.lr_factor) and 0 < self.lr_factor < 1):
            raise ValueError(f"lr_factor must be in (0, 1), got {self.lr_factor!r}")
        if not (math.isfinite(self.weight_decay) and 0 <= self.weight_decay < 1):
            raise ValueError(f"weight_decay must be in [0, 1), got {self.weight_decay!r}")
        if not 0 <= self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")
        if self.label_filter not in LABEL_FILTERS:
            raise ValueError(f"label_filter must be one of {LABEL_FILTERS}, got {self.label_filter!r}")
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            raise ValueError(f"device must be 'cpu' or 'cuda[:N]', got {self.device!r}")


def _integer(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


def resolve_device(device: str) -> torch.device:
    """The torch device, with a clear error when CUDA is asked for and missing."""
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device: {device!r} is not available on this machine (no CUDA); use 'cpu'")
    return torch.device(device)


@dataclass
class BCResult:
    """Outcome of :func:`train_bc`: the best policy (on CPU) and the per-epoch history."""

    policy: AnyPolicy
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    best_loss: float = math.inf
    checkpoint: Path | None = None


def policy_meta(demos: Demonstrations, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The provenance a trained policy carries (env, observation size, α range, training seeds, code)."""
    meta = {
        "env_id": demos.meta.get("env_id"),
        "env_version": demos.meta.get("env_version"),
        "obs_dim": demos.obs_dim,
        "max_obstacles": demos.meta.get("max_obstacles"),
        "alpha_range": demos.meta.get("alpha_range"),
        "train_seeds": demos.meta.get("seeds", []),
        "sources": demos.meta.get("sources", []),
        "code_version": code_label(),
    }
    meta.update(extra or {})
    return meta


def symlog_actions(actions: torch.Tensor, scale: float) -> torch.Tensor:
    """The radial symlog ``T(a) = a/‖a‖ · ln(1 + ‖a‖/c) / ln(1 + 1/c)`` with ``c = scale``.

    Monotone in ``‖a‖``, ``‖T(a)‖ = 1`` on the unit circle, about ``a / (c·ln(1 + 1/c))`` for ``‖a‖ ≪ c``, and
    equivariant under rotations and mirrors.
    """
    norm = torch.sqrt((actions * actions).sum(dim=-1, keepdim=True) + 1e-12)
    return actions * (torch.log1p(norm / scale) / (norm * math.log1p(1.0 / scale)))


def action_error(space_name: str, scale: float) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The per-sample squared error ``(prediction, label) -> (n,)`` in the loss space ``space_name``.

    Args:
        space_name: One of :data:`LOSS_SPACES` (:attr:`BCConfig.loss_space` describes them).
        scale: The symlog scale ``c`` in ``(0, 1]`` (:attr:`BCConfig.loss_scale`).

    Raises:
        ValueError: an unknown space or a scale outside ``(0, 1]``.
    """
    if space_name not in LOSS_SPACES:
        raise ValueError(f"loss space must be one of {LOSS_SPACES}, got {space_name!r}")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and 0 < scale <= 1):
        raise ValueError(f"loss scale must be a number in (0, 1], got {scale!r}")
    if space_name == "calibrated":
        # The symlog metric linearised at the prediction, held fixed (stop-gradient): ‖ΔT(a)‖ ≈ ‖Δa‖·T'(‖p‖).
        # A weight that depends on the input only (through p) keeps the conditional mean as the minimiser.
        slope = 1.0 / math.log1p(1.0 / scale)

        def calibrated(prediction: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
            norm = torch.sqrt((prediction.detach() ** 2).sum(dim=-1) + 1e-12)
            return ((prediction - label) ** 2).sum(dim=-1) * (1.0 + (slope / (scale + norm)) ** 2)

        return calibrated
    if space_name == "symlog":
        space: Callable[[torch.Tensor], torch.Tensor] = lambda a: symlog_actions(a, scale)  # noqa: E731
    elif space_name == "mixed":  # ‖Δ(a, T(a))‖² = ‖Δa‖² + ‖ΔT(a)‖²
        space = lambda a: torch.cat([a, symlog_actions(a, scale)], dim=-1)  # noqa: E731
    else:
        return lambda prediction, label: ((prediction - label) ** 2).sum(dim=-1)
    return lambda prediction, label: ((space(prediction) - space(label)) ** 2).sum(dim=-1)


def _loss(
    policy: AnyPolicy,
    obs: torch.Tensor,
    target: torch.Tensor,
    weight: torch.Tensor,
    batch: int,
    error: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
) -> float:
    with torch.no_grad():
        total = sum(
            float((weight[i : i + batch] * error(policy(obs[i : i + batch]), target[i : i + batch])).sum())
            for i in range(0, len(obs), batch)
        )
    return total / max(1, len(obs))


def label_weights(actions: torch.Tensor, kappa: float, scale: float | None = None) -> tuple[torch.Tensor, float]:
    """``w = (1 + κ‖a‖²) / scale`` per label and the scale (the training split's mean, if not given)."""
    raw = 1.0 + kappa * (actions * actions).sum(dim=-1)
    scale = float(raw.mean()) if scale is None else scale
    return raw / scale, scale


class _Logger:
    """CSV (always) and TensorBoard (optional) per-epoch logs."""

    def __init__(self, out: Path | None, tensorboard: bool, append: bool) -> None:
        self.path = out / "log.csv" if out is not None else None
        self.fields = ["epoch", "train_loss", "val_loss", "best_val_loss", "seconds", "lr"]
        if self.path is not None and not (append and self.path.exists()):
            with open(self.path, "w", newline="") as handle:
                csv.DictWriter(handle, self.fields).writeheader()
        self.board = None
        if tensorboard and out is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as error:  # pragma: no cover - optional dependency
                raise RuntimeError("tensorboard=True needs the tensorboard package: pip install tensorboard") from error
            self.board = SummaryWriter(str(out / "tensorboard"))

    def write(self, row: dict[str, float]) -> None:
        if self.path is not None:
            with open(self.path, "a", newline="") as handle:
                csv.DictWriter(handle, self.fields).writerow(row)
        if self.board is not None:
            for key in ("train_loss", "val_loss"):
                self.board.add_scalar(key, row[key], int(row["epoch"]))

    def close(self) -> None:
        if self.board is not None:
            self.board.close()


def train_bc(
    demos: Demonstrations,
    *,
    policy_config: PolicyConfig | None = None,
    config: BCConfig | None = None,
    out_dir: str | Path | None = None,
    init: AnyPolicy | None = None,
    meta: dict[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> BCResult:
    """Behaviour cloning.

    Args:
        demos: The demonstrations (filtered here by ``config.label_filter``).
        policy_config: The architecture of a new policy (ignored with ``init``).
        config: Hyper-parameters.
        out_dir: Where ``policy.pt``, ``policy.ts``, ``policy.npz``, ``last.pt`` and ``log.csv`` go (``None``:
            nothing written).
        init: Start from this policy (DAgger's warm start; its normalisation is kept).
        meta: Extra metadata for the checkpoint.
        resume: Continue from ``out_dir/last.pt`` if it exists.
        progress: Show a progress bar.

    Raises:
        ValueError: no usable labels, or an unavailable device.
    """
    config = config or BCConfig()
    device = resolve_device(config.device)
    data = demos.filter(config.label_filter)
    if len(data) == 0:
        raise ValueError(f"demonstrations: no labels left after label_filter={config.label_filter!r}")
    train, val = data.split(config.val_fraction, config.seed)
    augment = PlanarAugmentation(data.obs_dim) if config.augment else None
    policy = _initial_policy(data, train, init, policy_config, meta, config.seed, augment).to(device)
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    scheduler = (
        torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer,
            factor=config.lr_factor,
            patience=config.lr_patience,
            threshold=1e-9,
            threshold_mode="abs",
            min_lr=config.lr * 1e-3,
        )
        if config.lr_patience
        else None
    )
    generator = torch.Generator().manual_seed(config.seed)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    result = BCResult(policy)
    best_state = _copy(policy)
    start_epoch = 0
    if resume and out is not None and (out / "last.pt").exists():
        state = torch.load(out / "last.pt", map_location=device, weights_only=True)
        policy.load_state_dict(state["policy"])
        optimizer.load_state_dict(state["optimizer"])
        if scheduler is not None and state.get("scheduler") is not None:
            scheduler.load_state_dict(state["scheduler"])
        generator.set_state(state["generator"])
        best_state, start_epoch = state["best_state"], state["epoch"]
        result.history, result.best_epoch, result.best_loss = state["history"], state["best_epoch"], state["best_loss"]
    logger = _Logger(out, config.tensorboard, append=start_epoch > 0)
    (x, y, w), (xv, yv, wv) = _tensors(train, val, config.action_weight, device)
    error = action_error(config.loss_space, config.loss_scale)
    bar = tqdm(range(start_epoch, config.epochs), disable=not progress, desc="behaviour cloning", unit="epoch")
    try:
        for epoch in bar:
            tic = time.perf_counter()
            train_loss = _epoch(policy, optimizer, x, y, w, config.batch_size, generator, augment, error)
            val_loss = _loss(policy, xv, yv, wv, 8192, error) if len(xv) else train_loss
            if scheduler is not None:
                scheduler.step(val_loss)
            if val_loss < result.best_loss - 1e-9:
                result.best_loss, result.best_epoch, best_state = val_loss, epoch + 1, _copy(policy)
                if out is not None:
                    _save_best(policy, best_state, out, config.obstacle_margin)
            row = {
                "epoch": epoch + 1,
                "train_loss": train_loss,
                "val_loss": val_loss,
                "best_val_loss": result.best_loss,
                "seconds": time.perf_counter() - tic,
                "lr": optimizer.param_groups[0]["lr"],
            }
            result.history.append(row)
            logger.write(row)
            bar.set_postfix(train=f"{train_loss:.2e}", val=f"{val_loss:.2e}", best=result.best_epoch)
            if out is not None:
                state = {
                    "policy": policy.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "scheduler": scheduler.state_dict() if scheduler is not None else None,
                    "generator": generator.get_state(),
                    "best_state": best_state,
                    "epoch": epoch + 1,
                    "history": result.history,
                    "best_epoch": result.best_epoch,
                    "best_loss": result.best_loss,
                }
                _atomic_save(state, out / "last.pt")
            if len(xv) and epoch + 1 - result.best_epoch >= config.patience:
                break
    finally:
        bar.close()
        logger.close()
    policy.load_state_dict(best_state)
    policy.obstacle_margin = config.obstacle_margin
    result.policy = policy.cpu().eval()
    if out is not None:
        result.checkpoint = _save_best(result.policy, result.policy.state_dict(), out, config.obstacle_margin)
    return result


def _tensors(
    train: Demonstrations, val: Demonstrations, kappa: float, device: torch.device
) -> tuple[tuple[torch.Tensor, ...], tuple[torch.Tensor, ...]]:
    """``(observations, actions, weights)`` of the training and validation splits on ``device``."""
    x, y = (torch.as_tensor(a, device=device) for a in (train.observations, train.actions))
    xv, yv = (torch.as_tensor(a, device=device) for a in (val.observations, val.actions))
    w, scale = label_weights(y, kappa)  # rotation-invariant, so the planar augmentation keeps them
    return (x, y, w), (xv, yv, label_weights(yv, kappa, scale)[0])


def _copy(policy: AnyPolicy) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}


def _atomic_save(state: dict[str, Any], path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)  # a kill mid-write leaves the previous epoch's state


def _initial_policy(
    data: Demonstrations,
    train: Demonstrations,
    init: AnyPolicy | None,
    policy_config: PolicyConfig | None,
    meta: dict[str, Any] | None,
    seed: int,
    augment: PlanarAugmentation | None,
) -> AnyPolicy:
    """A fresh policy normalised on the training split, or a copy of ``init`` (its normalisation kept)."""
    torch.manual_seed(seed)  # the initial weights
    if init is None:
        policy = make_policy(data.obs_dim, policy_config, policy_meta(data, meta))
        observations = torch.as_tensor(train.observations)
        if augment is not None:  # statistics of the data the network will see: four random turns of each state
            generator = torch.Generator().manual_seed(seed)
            turns = [augment(observations, torch.zeros(len(observations), 2), generator)[0] for _ in range(4)]
            observations = torch.cat(turns)
        policy.set_normalization(observations.numpy())
        return policy
    if init.obs_dim != data.obs_dim:
        raise ValueError(f"init policy takes {init.obs_dim} observation entries, the data has {data.obs_dim}")
    policy = make_policy(init.obs_dim, init.config, policy_meta(data, meta))
    policy.load_state_dict(init.state_dict())
    return policy


def _epoch(
    policy: AnyPolicy,
    optimizer: torch.optim.Optimizer,
    x: torch.Tensor,
    y: torch.Tensor,
    w: torch.Tensor,
    batch: int,
    generator: torch.Generator,
    augment: PlanarAugmentation | None,
    error: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
) -> float:
    policy.train()
    order = torch.randperm(len(x), generator=generator).to(x.device)
    total = 0.0
    for i in range(0, len(x), batch):
        index = order[i : i + batch]
        xb, yb = (x[index], y[index]) if augment is None else augment(x[index], y[index], generator)
        loss = (w[index] * error(policy(xb), yb)).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        total += float(loss.detach()) * len(index)
    policy.eval()
    return total / max(1, len(x))


def _save_best(policy: AnyPolicy, state: dict[str, torch.Tensor], out: Path, margin: float) -> Path:
    best = make_policy(policy.obs_dim, policy.config, policy.meta, obstacle_margin=margin)
    best.load_state_dict({k: v.detach().cpu() for k, v in state.items()})
    return save_deployment(best, out)


# ---------------------------------------------------------------------------------------------- CLI


@dataclass(frozen=True)
class TrainConfig:
    """What ``hrc train`` learns from and where it writes (the network and the hyper-parameters are separate)."""

    dataset: str = DEFAULT_DATASET_ID
    """Minari dataset id or directory of the demonstrations."""
    root: str | None = None
    """Minari datasets directory; ``None`` is ``$MINARI_DATASETS_PATH``."""
    out: str = "results/bc"
    """Output folder: ``policy.pt`` (best checkpoint), ``policy.ts``, ``policy.npz``, ``log.csv``, ``last.pt``."""
    resume: bool = False
    """Continue an interrupted run from ``out/last.pt`` (it ends exactly as an uninterrupted one would)."""
    threads: int = 1
    """torch CPU threads, in [1, 256]; 1 is faster for a small MLP than contended intra-op threads."""
    labels: tuple[str, ...] = ()
    """Folders of expert-labelled rollouts (``hrc label``, ``hrc dagger``) whose states join the demonstrations."""
    labels_repeat: int = 1
    """How many times each labelled rollout state is aggregated (its weight in the loss), in [1, 1000]."""

    def __post_init__(self) -> None:
        _integer("threads", self.threads, 1, 256)
        from training.labels import check_labels

        check_labels(self.labels, self.labels_repeat)


PRESETS: dict[str, dict[str, Any]] = {
    "bc_mixed": {
        "hidden": (128, 128), "activation": "tanh", "epochs": 600, "batch_size": 512, "patience": 60,
        "lr_patience": 10, "loss_space": "mixed", "loss_scale": 0.02,
    },
    "bc_deep": {
        "hidden": (256, 256, 256), "activation": "relu", "epochs": 300, "batch_size": 512, "patience": 30,
        "lr_patience": 5, "loss_space": "mixed", "loss_scale": 0.02,
    },
}  # fmt: skip
"""The recipes of the shipped networks (``results/imitation/``), as :class:`PolicyConfig` and
:class:`BCConfig` field values: ``hrc train --preset bc_deep``. ``bc_mixed`` is the defaults."""
