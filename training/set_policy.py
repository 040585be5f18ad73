"""A permutation-invariant policy: the obstacle slots go through one shared encoder and are pooled (DeepSets).

The MLP of :mod:`training.policy` reads the K obstacle slots of the observation as fixed positions of its input,
so it depends on their order and never learns from a slot that training left empty (with 0–2 obstacles in
training, the third slot of a K = 3 observation is always zero). :class:`SetPolicy` instead treats the
obstacles as a set (Zaheer et al., *Deep Sets*, NeurIPS 2017):

    e_j = φ([slot_j, geometry_j, context]),   pooled = [max_j e_j, mean_j e_j, any]   over present slots j,
    u = squash(ρ([context, pooled])).

``context`` is the observation without the obstacle block (the own absolute position and the time left left
out, as in :class:`~training.policy.MLPPolicy`), ``slot_j`` the relative centre, radius and presence flag of
obstacle ``j``, ``geometry_j`` its relation to the payload segment (clearance, closest-point parameter and the
unit vector to the centre, :func:`training.architecture.segment_features`), and ``any`` whether an obstacle is
present at all. The same weights serve every slot and the pooling ignores absent ones, so the output does not
depend on the slots' order, and one network takes an observation with any number of slots K (``16 + 4K``
entries): a policy trained with K = 3 runs with more slots, where it degrades gracefully (the max-pool
sees more candidates, the mean-pool averages them).

Inputs are normalised with statistics of the training observations (present slots only), stored as buffers.
The deployable form (:meth:`SetPolicy.deployable`) is a TorchScript-able module with the same ``forward`` and
``raw`` as the MLP's, so the TorchScript, numpy and ONNX exports and ``load_controller`` treat both alike.
"""

from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from hrc_env.observation import N_FIXED, OBSTACLE_FIELDS, obstacle_count
from training.architecture import ACTIVATIONS, PolicyConfig, check_margin, disc_squash

SLOT_FEATURES = OBSTACLE_FIELDS + 4
"""Per-slot inputs of the encoder: relative centre x, y, radius, presence, clearance, t, unit vector x, y."""
OWN_POSITION_INDEX, TIME_LEFT_FROM_END = (0, 1), 1


def context_index(obs_dim: int, exclude: tuple[str, ...]) -> list[int]:
    """Indices of the context entries: everything but the obstacle block, minus the excluded features."""
    K = obstacle_count(obs_dim)
    index = list(range(N_FIXED)) + list(range(N_FIXED + OBSTACLE_FIELDS * K, obs_dim))
    dropped: set[int] = set()
    if "own_position" in exclude:
        dropped |= set(OWN_POSITION_INDEX)
    if "time_left" in exclude:
        dropped.add(obs_dim - TIME_LEFT_FROM_END)
    return [i for i in index if i not in dropped]


def slot_features(obs: torch.Tensor, margin: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-slot features ``(..., K, 8)`` and the presence mask ``(..., K)`` of observations ``(..., 16 + 4K)``.

    ``margin`` δ is added to the radius of every present slot (and subtracted from its clearance).
    """
    K = (obs.shape[-1] - 16) // 4
    p = obs[..., 4:6].unsqueeze(-2)  # the partner relative to the own position: the payload is [0, p]
    shape = list(obs.shape[:-1]) + [K, 4]  # noqa: RUF005 (TorchScript has no starred lists)
    slots = obs[..., 13 : 13 + 4 * K].reshape(shape)
    centre, present = slots[..., :2], slots[..., 3]
    radius = slots[..., 2] + margin * present
    t = ((centre * p).sum(-1) / ((p * p).sum(-1) + 1e-9)).clamp(0.0, 1.0)
    offset = centre - t.unsqueeze(-1) * p
    distance = torch.sqrt((offset * offset).sum(-1).clamp(min=1e-12))  # a clamp, not + ε: ONNX keeps it
    unit = offset / distance.unsqueeze(-1) * present.unsqueeze(-1)
    clearance = (distance - radius) * present
    features = torch.cat(
        [centre, radius.unsqueeze(-1), present.unsqueeze(-1), clearance.unsqueeze(-1), (t * present).unsqueeze(-1),
         unit], dim=-1,
    )  # fmt: skip
    return features, present


def _mlp(sizes: list[int], activation: str, last_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_activation:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


class SetCore(nn.Module):
    """The encoder, pooling and head on normalised inputs: ``(context, slots, mask) → (..., outputs)``.

    TorchScript-able; shared by the policy (2 outputs, squashed by the caller) and an RL critic (1 output).
    """

    def __init__(self, n_context: int, config: PolicyConfig, outputs: int) -> None:
        super().__init__()
        width = config.encoder[-1]
        self.encoder = _mlp([SLOT_FEATURES + n_context, *config.encoder], config.activation, last_activation=True)
        sizes = [n_context + 2 * width + 1, *config.hidden, outputs]
        self.head = _mlp(sizes, config.activation, last_activation=False)

    def forward(self, context: torch.Tensor, slots: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Outputs for normalised ``context (..., C)``, ``slots (..., K, 8)`` and the presence ``mask (..., K)``."""
        K = slots.shape[-2]
        shape = list(context.shape[:-1]) + [K, context.shape[-1]]  # noqa: RUF005 (TorchScript)
        tiled = context.unsqueeze(-2).expand(shape)
        e = self.encoder(torch.cat([slots, tiled], dim=-1))
        m = mask.unsqueeze(-1)
        count = m.sum(-2)
        mean = (e * m).sum(-2) / count.clamp(min=1.0)
        # arithmetic masks (no where over broadcast shapes): they export to ONNX as they compute in torch
        best = (e * m - (1.0 - m) * 1e9).amax(-2) if K > 0 else mean
        best = best * (count > 0.5).to(e.dtype)
        anything = (count > 0.5).to(context.dtype)
        return self.head(torch.cat([context, best, mean, anything], dim=-1))


class SetPolicy(nn.Module):
    """Observation ``(..., 16 + 4K)`` for any K → normalized action ``(..., 2)`` in the unit disc.

    The same interface as :class:`training.policy.MLPPolicy` (normalisation from data, ``deployable``, obstacle
    margin, metadata), so behaviour cloning, DAgger, RL fine-tuning and every export take either.

    Args:
        obs_dim: Observation length of the training data (``16 + 4K``); the network itself takes any K.
        config: The architecture; ``config.encoder`` must be non-empty.
        meta: Provenance carried into checkpoints.
        obstacle_margin: δ [m] added to the radius of every present obstacle the policy sees.
        outputs: Outputs of the head (2 for a policy; an RL critic uses 1, unsquashed).
    """

    ctx_mean: torch.Tensor
    ctx_std: torch.Tensor
    slot_mean: torch.Tensor
    slot_std: torch.Tensor
    index: torch.Tensor

    def __init__(
        self,
        obs_dim: int,
        config: PolicyConfig | None = None,
        meta: dict[str, Any] | None = None,
        obstacle_margin: float = 0.0,
        outputs: int = 2,
    ) -> None:
        super().__init__()
        self.config = config or PolicyConfig(encoder=(64,))
        if not self.config.encoder:
            raise ValueError("config.encoder must hold at least one width for a SetPolicy")
        if self.config.geometry:
            raise ValueError("config.geometry: a SetPolicy always computes the payload-obstacle geometry per slot")
        self.obs_dim = int(obs_dim)
        self.n_obstacles = obstacle_count(self.obs_dim)
        self.meta: dict[str, Any] = dict(meta or {})
        self.obstacle_margin = check_margin(obstacle_margin)
        self.outputs = int(outputs)
        index = context_index(self.obs_dim, self.config.exclude)
        self.register_buffer("index", torch.tensor(index, dtype=torch.long))
        self.register_buffer("ctx_mean", torch.zeros(len(index)))
        self.register_buffer("ctx_std", torch.ones(len(index)))
        self.register_buffer("slot_mean", torch.zeros(SLOT_FEATURES))
        self.register_buffer("slot_std", torch.ones(SLOT_FEATURES))
        self.core = SetCore(len(index), self.config, self.outputs)

    def _inputs(self, obs: torch.Tensor, margin: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        context = torch.index_select(obs, -1, _context_index(obs.shape[-1], self.index, self.obs_dim))
        slots, mask = slot_features(obs, margin)
        return context, slots, mask

    def set_normalization(self, observations: np.ndarray) -> None:
        """Input statistics from training observations (present slots only; constant entries keep unit scale)."""
        with torch.no_grad():
            obs = torch.as_tensor(np.asarray(observations, dtype=np.float32)).to(self.ctx_mean.device)
            context, slots, mask = self._inputs(obs, 0.0)
            present = slots[mask > 0.5]
            for x, mean, std in ((context, self.ctx_mean, self.ctx_std), (present, self.slot_mean, self.slot_std)):
                if x.shape[0] > 1:
                    s = x.std(dim=0)
                    mean.copy_(x.mean(dim=0))
                    std.copy_(torch.where(s > 1e-6, s, torch.ones_like(s)))

    def raw(self, obs: torch.Tensor) -> torch.Tensor:
        """The head's output before the squash."""
        context, slots, mask = self._inputs(obs, self.obstacle_margin)
        context = (context - self.ctx_mean) / self.ctx_std
        slots = (slots - self.slot_mean) / self.slot_std * mask.unsqueeze(-1)
        return self.core(context, slots, mask)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The normalized action(s) for ``obs`` (or the critic's value, for ``outputs`` other than 2)."""
        out = self.raw(obs)
        return disc_squash(out) if self.outputs == 2 else out

    @classmethod
    def from_export(cls, deployed: Any) -> "SetPolicy":
        """The torch policy of a numpy export (:class:`training.deploy.numpy_set.NumpySetPolicy`).

        Its weights, normalisation, obstacle margin and metadata, so that a shipped network
        (``training.load_pretrained``) can be timed, fine-tuned or exported again in torch; its actions are the
        export's up to float32 round-off (the export folds the normalisation into its weights).

        Raises:
            ValueError: the export's context entries are those of no ``PolicyConfig.exclude``.
        """
        index = [int(i) for i in deployed.stats["index"]]
        excludes: list[tuple[Literal["own_position", "time_left"], ...]] = [
            (), ("own_position",), ("time_left",), ("own_position", "time_left"),
        ]  # fmt: skip
        exclude = next((e for e in excludes if context_index(deployed.trained_dim, e) == index), None)
        if exclude is None:
            raise ValueError(f"index: the export's context entries {index} are those of no exclude of {excludes}")
        config = PolicyConfig(
            hidden=tuple(w.shape[0] for w, _ in deployed.head[:-1]), activation=deployed.activation,
            exclude=exclude, encoder=tuple(w.shape[0] for w, _ in deployed.encoder),
        )  # fmt: skip
        policy = cls(deployed.trained_dim, config, dict(deployed.meta), obstacle_margin=deployed.margin)
        with torch.no_grad():
            for name in ("ctx_mean", "ctx_std", "slot_mean", "slot_std"):
                getattr(policy, name).copy_(torch.as_tensor(np.asarray(deployed.stats[name], np.float32)))
            for sequential, layers in ((policy.core.encoder, deployed.encoder), (policy.core.head, deployed.head)):
                linear = [m for m in sequential if isinstance(m, nn.Linear)]
                for module, (weight, bias) in zip(linear, layers, strict=True):
                    module.weight.copy_(torch.as_tensor(weight))
                    module.bias.copy_(torch.as_tensor(bias))
        return policy.eval()

    def deployable(self) -> nn.Module:
        """A TorchScript-able CPU copy without gradients (``forward`` and ``raw``), for the exports."""
        deployed = _DeployedSet(self).eval()
        for parameter in deployed.parameters():
            parameter.requires_grad_(False)
        return deployed


def _context_index(obs_dim: int, index: torch.Tensor, trained_dim: int) -> torch.Tensor:
    """The context indices for an observation of ``obs_dim`` entries, from those of ``trained_dim``.

    The context entries after the obstacle block (α, β, time left) move by ``obs_dim − trained_dim``.
    """
    shift = obs_dim - trained_dim
    return torch.where(index >= trained_dim - 3, index + shift, index)


class _DeployedSet(nn.Module):
    """The exportable form of a :class:`SetPolicy`: constants and the core, on the CPU."""

    index: torch.Tensor
    ctx_mean: torch.Tensor
    ctx_std: torch.Tensor
    slot_mean: torch.Tensor
    slot_std: torch.Tensor

    def __init__(self, policy: SetPolicy) -> None:
        super().__init__()
        self.core = SetCore(len(policy.index), policy.config, 2)
        self.core.load_state_dict({k: v.detach().cpu() for k, v in policy.core.state_dict().items()})
        for name in ("index", "ctx_mean", "ctx_std", "slot_mean", "slot_std"):
            self.register_buffer(name, getattr(policy, name).detach().cpu().clone())
        self.trained_dim = policy.obs_dim
        self.margin = float(policy.obstacle_margin)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return disc_squash(self.raw(obs))

    @torch.jit.export
    def raw(self, obs: torch.Tensor) -> torch.Tensor:
        """The head's output before the squash."""
        shift = obs.shape[-1] - self.trained_dim
        index = torch.where(self.index >= self.trained_dim - 3, self.index + shift, self.index)
        context = (torch.index_select(obs, -1, index) - self.ctx_mean) / self.ctx_std
        slots, mask = slot_features(obs, self.margin)
        slots = (slots - self.slot_mean) / self.slot_std * mask.unsqueeze(-1)
        return self.core(context, slots, mask)
