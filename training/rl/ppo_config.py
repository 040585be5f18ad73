"""The hyper-parameters of a PPO run (:class:`training.rl.ppo.PPO`), validated once.

CleanRL's defaults for continuous control, a batch sized for a native vector env, and the terms this
project adds: the demonstration loss (``bc_*``), shield distillation (``shield_coef``), the noise schedule,
an asymmetric critic and a critic warm-up. :class:`PPOConfig` also derives the run's batch, its number of
updates and the scheduled noise.
"""

from __future__ import annotations

from dataclasses import dataclass

from training.bc import LOSS_SPACES, LossSpace


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (CleanRL's defaults for continuous control, a batch sized for a vector env)."""

    total_steps: int = 5_000_000
    """Environment steps to train for (summed over the sub-environments), in [1, 10¹¹]."""
    num_envs: int = 256
    """Sub-environments of the vector env, in [1, 10⁶]."""
    rollout_steps: int = 64
    """Steps per sub-environment per update, in [1, 10⁴]."""
    epochs: int = 4
    """Passes over each rollout, in [1, 100]."""
    minibatches: int = 8
    """Minibatches per pass, in [1, 10⁴]."""
    lr: float = 3e-4
    """Adam learning rate, in (0, 1)."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over the run."""
    gamma: float = 0.99
    """Discount factor, in (0, 1]; it should match the reward's shaping discount."""
    gae_lambda: float = 0.95
    """GAE λ, in [0, 1]."""
    clip: float = 0.2
    """Clipping range of the probability ratio, in (0, 1)."""
    entropy: float = 0.0
    """Entropy bonus coefficient, in [0, 1]."""
    value_coef: float = 0.5
    """Value loss coefficient, in [0, 10]."""
    max_grad_norm: float = 0.5
    """Gradient clipping norm, in (0, inf)."""
    target_kl: float | None = 0.05
    """Stop a pass over the rollout once the approximate KL exceeds it; ``None`` never stops."""
    init_log_std: float = -1.0
    """Initial log standard deviation of the exploration noise, in [-10, 2]."""
    final_log_std: float | None = None
    """With a value in [-10, 2], the noise's log standard deviation is not learnt but follows a schedule, linear
    in the update from ``init_log_std`` to this value (broad exploration first, then little of the noise that
    destroys the goal's 5 cm precision, ``training.rl.noise``); ``None`` learns it."""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the critic MLP."""
    critic_partner: bool = False
    """Give the critic (not the actor) the one-hot of the human model of each sub-environment: a privileged,
    asymmetric critic; the actor and its exports are unchanged."""
    critic_warmup: int = 0
    """First updates that train the critic only, in [0, 10⁶]: a fine-tuned actor is not moved by the
    advantages of a critic that has not learnt its values yet."""
    bc_coef: float = 0.0
    """Weight of the demonstration loss, in [0, 10⁴]; 0 is plain PPO."""
    bc_decay: float = 1.0
    """Factor of ``bc_coef`` per update, in (0, 1]."""
    bc_batch: int = 512
    """Expert-labelled states per minibatch of the demonstration loss, in [1, 10⁶]."""
    bc_loss_space: LossSpace = "action"
    """Where the demonstration loss takes its squared error, one of :data:`training.bc.LOSS_SPACES`:
    ``"action"`` is plain MSE, which learns the expert's actions of about 0.01 near the goal as 0;
    ``"mixed"`` adds the symlog term of behaviour cloning's default, which keeps them."""
    bc_loss_scale: float = 0.02
    """The symlog scale ``c`` of ``bc_loss_space``, in (0, 1]."""
    shield_coef: float = 0.0
    """Weight of the shield-distillation loss (:mod:`training.rl.shield`), in [0, 10⁴]: the squared error to
    the safety filter's action on the rollout states where the filter (its default settings) changes the
    actor's mean action; 0 is none. The actor still runs bare."""
    seed: int = 0
    """Seed of the env, the networks and the minibatch order, in [0, inf)."""
    checkpoint_every: int = 10
    """Updates between checkpoints (``last.pt`` and the policy), in [1, 10⁶]."""
    eval_every: int = 10
    """Updates between evaluations of the deterministic actor, in [0, 10⁶] (0: none)."""
    eval_envs: int = 256
    """Episodes of an evaluation (one per sub-environment of the evaluation env, always the same seeds), in
    [1, 10⁶]."""

    def __post_init__(self) -> None:
        for name, low, high in (("total_steps", 1, 10**11), ("num_envs", 1, 10**6), ("rollout_steps", 1, 10**4),
                                ("epochs", 1, 100), ("minibatches", 1, 10**4), ("bc_batch", 1, 10**6),
                                ("seed", 0, 2**62), ("checkpoint_every", 1, 10**6),
                                ("eval_every", 0, 10**6), ("eval_envs", 1, 10**6),
                                ("critic_warmup", 0, 10**6)):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        for name, lo, hi in (("lr", 0.0, 1.0), ("clip", 0.0, 1.0)):
            if not lo < getattr(self, name) < hi:
                raise ValueError(f"{name} must be in ({lo}, {hi}), got {getattr(self, name)!r}")
        for name, lo, hi in (("gae_lambda", 0.0, 1.0), ("entropy", 0.0, 1.0), ("value_coef", 0.0, 10.0),
                             ("init_log_std", -10.0, 2.0), ("bc_coef", 0.0, 1e4),
                             ("shield_coef", 0.0, 1e4)):  # fmt: skip
            if not lo <= getattr(self, name) <= hi:
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {getattr(self, name)!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma!r}")
        if not 0.0 < self.bc_decay <= 1.0:
            raise ValueError(f"bc_decay must be in (0, 1], got {self.bc_decay!r}")
        if not self.max_grad_norm > 0:
            raise ValueError(f"max_grad_norm must be in (0, inf), got {self.max_grad_norm!r}")
        self._check_optional()
        if (self.num_envs * self.rollout_steps) % self.minibatches:
            raise ValueError(
                f"minibatches must divide num_envs·rollout_steps = {self.num_envs * self.rollout_steps}, "
                f"got {self.minibatches}"
            )

    def _check_optional(self) -> None:
        if self.target_kl is not None and not self.target_kl > 0:
            raise ValueError(f"target_kl must be in (0, inf) or None, got {self.target_kl!r}")
        if self.final_log_std is not None and not -10.0 <= self.final_log_std <= 2.0:
            raise ValueError(f"final_log_std must be in [-10.0, 2.0] or None, got {self.final_log_std!r}")
        if self.bc_loss_space not in LOSS_SPACES:
            raise ValueError(f"bc_loss_space must be one of {LOSS_SPACES}, got {self.bc_loss_space!r}")
        if not (isinstance(self.bc_loss_scale, (int, float)) and 0.0 < self.bc_loss_scale <= 1.0):
            raise ValueError(f"bc_loss_scale must be a number in (0, 1], got {self.bc_loss_scale!r}")

    @property
    def batch(self) -> int:
        """Transitions per update."""
        return self.num_envs * self.rollout_steps

    @property
    def updates(self) -> int:
        """Updates of the run."""
        return max(1, self.total_steps // self.batch)

    def scheduled_log_std(self, update: int) -> float | None:
        """The noise's log standard deviation during update ``update`` (0-based); ``None``: it is learnt."""
        if self.final_log_std is None:
            return None
        fraction = min(update / max(self.updates - 1, 1), 1.0)
        return self.init_log_std + (self.final_log_std - self.init_log_std) * fraction
