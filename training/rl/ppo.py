"""Proximal policy optimisation on a native vector env, in one readable module (CleanRL's PPO, continuous).

Schulman et al., *Proximal Policy Optimization Algorithms* (2017), as in CleanRL's ``ppo_continuous_action``:
rollouts of ``rollout_steps`` steps in ``num_envs`` sub-environments, generalised advantage estimation
(Schulman et al. 2016), ``epochs`` passes of clipped-surrogate minibatch updates with a value loss and an
entropy bonus, gradient clipping and an early stop on the approximate KL divergence. What differs, and why:

* **The actor is a deployable policy** (:class:`~training.policy.MLPPolicy` or the set policy): its output,
  the mean action, is already in the unit disc; a state-independent ``log_std`` adds the Gaussian exploration
  noise and the environment projects the sample onto the disc. So a trained actor is saved, exported and
  evaluated like a cloned one, and a cloned one is the natural initialisation (``init``).
* **A demonstration loss** (Rajeswaran et al., *DAPG*, RSS 2018; PPO with a behaviour-cloning term): with
  ``bc_coef > 0`` every minibatch adds ``bc_coef·‖μ(s) − a*(s)‖²`` on a minibatch of expert-labelled states,
  decayed by ``bc_decay`` per update, so fine-tuning starts from the expert's behaviour and keeps it where the
  reward does not say otherwise. The squared error is taken in ``bc_loss_space``, as behaviour cloning's
  (:func:`training.bc.action_error`): in the actions themselves, or with the symlog term that keeps the
  expert's small actions near the goal.
* **Shield distillation** (:mod:`training.rl.shield`): with ``shield_coef > 0`` every minibatch also adds
  ``shield_coef·‖μ(s) − f(s)‖²`` on the rollout states where the safety filter ``f`` changes the collecting
  actor's mean action, so the actor learns the filter's corrections and runs without it.
* **Reward scaling** by a running standard deviation of the discounted return (what SB3's ``VecNormalize``
  and CleanRL's ``NormalizeReward`` do), so the value targets stay O(1) whatever the reward's units.
* **Truncation** bootstraps: an episode cut by the time limit adds ``γ·V(s_T)`` of its final observation (the
  vector env's ``SAME_STEP`` autoreset returns it in ``infos["final_obs"]``).
* **Resumable**: every ``checkpoint_every`` updates the whole state (networks, optimiser, normaliser, random
  generators and the vector env itself) goes to ``last.pt`` atomically; ``resume`` continues from it and ends
  where an uninterrupted run would.

The critic is a separate MLP on the observation, normalised by statistics of the first rollout. With
``critic_partner`` it also reads which human model drives each sub-environment (a one-hot of the mix's blocks,
:func:`training.rl.envs.partner_onehot`): an asymmetric actor-critic (Pinto et al., *Asymmetric Actor Critic
for Image-Based Robot Learning*, RSS 2018), whose critic knows what the deployable actor cannot observe, so that
the values of episodes with a noisy follower and with a negotiating partner are not averaged into one.
"""

from __future__ import annotations

import csv
import math
import pickle
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from training.bc import action_error
from training.policy import AnyPolicy
from training.rl.envs import partner_onehot
from training.rl.ppo_config import PPOConfig
from training.rl.shield import ShieldTargets

EVAL_KEYS = ("eval_goal_reached", "eval_safe", "eval_collision", "eval_dropped", "eval_return")
"""The columns of an evaluation in ``log.csv`` (NaN on the updates without one)."""


class RunningStd:
    """Running variance of the discounted return per sub-environment (the reward scale)."""

    def __init__(self, num_envs: int, gamma: float) -> None:
        self.gamma, self.returns = gamma, np.zeros(num_envs)
        self.count, self.mean, self.var = 1e-4, 0.0, 1.0

    def scale(self, rewards: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Rewards divided by the running std of the discounted return."""
        self.returns = self.returns * self.gamma + rewards
        batch_mean, batch_var, n = float(self.returns.mean()), float(self.returns.var()), self.returns.size
        delta, total = batch_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total
        self.returns[done] = 0.0
        return rewards / math.sqrt(self.var + 1e-8)


class Critic(nn.Module):
    """V(s): an MLP on the observation, normalised by fixed statistics."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, obs_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        sizes = [obs_dim, *hidden, 1]
        layers: list[nn.Module] = []
        for i in range(len(sizes) - 1):
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
            if i < len(sizes) - 2:
                layers.append(nn.Tanh())
        self.net = nn.Sequential(*layers)
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("std", torch.ones(obs_dim))

    def set_normalization(self, obs: np.ndarray) -> None:
        """Statistics of ``obs`` (constant entries keep unit scale)."""
        x = torch.as_tensor(obs, dtype=torch.float32)
        std = x.std(0)
        self.mean.copy_(x.mean(0))
        self.std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Values ``(...,)``."""
        return self.net((obs - self.mean) / self.std).squeeze(-1)


@dataclass
class Demonstrations:
    """Expert-labelled states for the demonstration loss: ``observations (n, n_obs)``, ``actions (n, 2)``."""

    observations: np.ndarray
    actions: np.ndarray


@dataclass
class _State:
    """Everything a checkpoint holds."""

    update: int
    actor: dict[str, Any]
    log_std: torch.Tensor
    critic: dict[str, Any]
    optimizer: dict[str, Any]
    scaler: RunningStd
    torch_rng: torch.Tensor
    numpy_rng: Any
    env: bytes
    obs: np.ndarray
    returns: np.ndarray
    bc_coef: float


def _log_prob(actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    var = torch.exp(2 * log_std)
    return (-((actions - mean) ** 2) / (2 * var) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def _episodes(infos: dict[str, Any]) -> list[dict[str, float]]:
    """The metrics of the episodes that ended at this step (SAME_STEP: in ``final_info``)."""
    final = infos.get("final_info", {})
    metrics, mask = final.get("metrics"), final.get("_metrics")
    if not metrics or mask is None or not np.any(mask):
        return []
    rows = np.flatnonzero(mask)
    return [{key: float(np.asarray(values)[i]) for key, values in metrics.items() if not key.startswith("_")}
            for i in rows]  # fmt: skip


class PPO:
    """A PPO run: ``PPO(make_env, config, actor, out).train()``.

    Args:
        make_env: Builds the vector env (``num_envs`` sub-environments, ``SAME_STEP`` autoreset).
        config: The hyper-parameters.
        actor: The policy to train (from scratch or cloned); it is trained in place.
        out_dir: Where ``log.csv``, ``last.pt`` and the policy (``policy.pt``/``.ts``/``.npz``) go.
        demonstrations: Expert-labelled states for the demonstration loss (needed when ``bc_coef > 0``).
        on_update: Called after every update with the log row and the run (e.g. a curriculum).
        make_eval_env: Builds the evaluation env from a number of sub-environments (the full distribution, not
            the curriculum's stage); ``None`` evaluates on ``make_env``'s kind of env.
    """

    def __init__(
        self,
        make_env: Callable[[], Any],
        config: PPOConfig,
        actor: AnyPolicy,
        out_dir: str | Path,
        demonstrations: Demonstrations | None = None,
        on_update: Callable[[dict[str, float], PPO], None] | None = None,
        make_eval_env: Callable[[int], Any] | None = None,
    ) -> None:
        if config.bc_coef > 0 and demonstrations is None:
            raise ValueError("bc_coef > 0 needs demonstrations (expert-labelled states)")
        self.config, self.actor, self.out = config, actor, Path(out_dir)
        self.demos, self.on_update = demonstrations, on_update
        self._bc_error = action_error(config.bc_loss_space, config.bc_loss_scale)
        self.make_eval_env = make_eval_env
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.env = make_env()
        # the filter predicts with the env's own task (dt, limits, payload length, obstacle slots)
        self._shield = ShieldTargets(getattr(self.env, "config", None)) if config.shield_coef > 0 else None
        self.log_std = nn.Parameter(torch.full((2,), config.init_log_std), requires_grad=config.final_log_std is None)
        self._partner = partner_onehot(self.env) if config.critic_partner else np.zeros((config.num_envs, 0))
        self.critic = Critic(actor.obs_dim + self._partner.shape[1], config.critic_hidden)
        params = [*actor.parameters(), self.log_std, *self.critic.parameters()]
        self.optimizer = torch.optim.Adam(params, lr=config.lr, eps=1e-5)
        self.scaler = RunningStd(config.num_envs, config.gamma)
        self.update, self.bc_coef = 0, config.bc_coef
        self.obs, _ = self.env.reset(seed=config.seed)
        self._returns = np.zeros(config.num_envs)  # the running undiscounted return of each sub-env's episode
        self._normalised = False

    # ------------------------------------------------------------------------------------------ checkpoints
    def save(self) -> Path:
        """Write ``last.pt`` (the whole run) and the policy, atomically."""
        from training.deploy import save_deployment

        self.out.mkdir(parents=True, exist_ok=True)
        state = _State(
            self.update, self.actor.state_dict(), self.log_std.detach().clone(), self.critic.state_dict(),
            self.optimizer.state_dict(), self.scaler, torch.get_rng_state(), self.rng.bit_generator.state,
            pickle.dumps(self.env), self.obs, self._returns, self.bc_coef,
        )  # fmt: skip
        tmp = self.out / "last.pt.tmp"
        torch.save({"state": pickle.dumps(state), "config": asdict(self.config)}, tmp)
        tmp.replace(self.out / "last.pt")
        steps = self.update * self.config.batch
        self.actor.meta["rl"] = {"update": self.update, "steps": steps, **asdict(self.config)}
        path = save_deployment(self.actor.eval(), self.out)
        torch.set_rng_state(state.torch_rng)  # scripting the export draws from torch's generator: undo it
        return path

    def resume(self) -> bool:
        """Continue from ``last.pt`` if it exists; ``False`` if there is none."""
        path = self.out / "last.pt"
        if not path.is_file():
            return False
        payload = torch.load(path, weights_only=False)
        if payload["config"] != asdict(self.config):
            raise ValueError(f"{path}: the run was started with another config; use another out_dir")
        state: _State = pickle.loads(payload["state"])
        self.actor.load_state_dict(state.actor)
        with torch.no_grad():
            self.log_std.copy_(state.log_std)
        self.critic.load_state_dict(state.critic)
        self.optimizer.load_state_dict(state.optimizer)
        self.scaler, self.update, self.bc_coef = state.scaler, state.update, state.bc_coef
        torch.set_rng_state(state.torch_rng)
        self.rng.bit_generator.state = state.numpy_rng
        self.env.close()  # the fresh env of the constructor
        self.env, self.obs, self._returns = pickle.loads(state.env), state.obs, state.returns
        self._normalised = True
        return True

    # ------------------------------------------------------------------------------------------ the loop
    def _critic_input(self, obs: np.ndarray | torch.Tensor, envs: Any = slice(None)) -> torch.Tensor:
        """The critic's input for observations of sub-environments ``envs``.

        With ``critic_partner`` the observation and its partner's one-hot, else the observation.
        """
        obs = torch.as_tensor(obs)
        if not self._partner.shape[1]:
            return obs
        partner = torch.as_tensor(self._partner[envs], dtype=obs.dtype)
        return torch.cat([obs, partner], dim=-1)

    def _rollout(self) -> tuple[dict[str, torch.Tensor], list[dict[str, float]]]:
        cfg, T, B = self.config, self.config.rollout_steps, self.config.num_envs
        n_obs = self.obs.shape[1]
        buf = {
            "obs": np.zeros((T, B, n_obs), np.float32), "actions": np.zeros((T, B, 2), np.float32),
            "logp": np.zeros((T, B), np.float32), "rewards": np.zeros((T, B), np.float32),
            "dones": np.zeros((T, B), np.float32), "values": np.zeros((T, B), np.float32),
            "mean": np.zeros((T, B, 2), np.float32),
        }  # fmt: skip
        episodes: list[dict[str, float]] = []
        for t in range(T):
            obs = torch.as_tensor(self.obs)
            with torch.no_grad():
                mean = self.actor(obs)
                noise = torch.randn(mean.shape) * torch.exp(self.log_std)
                action = mean + noise
                buf["logp"][t] = _log_prob(action, mean, self.log_std).numpy()
                buf["values"][t] = self.critic(self._critic_input(obs)).numpy()
            buf["obs"][t], buf["actions"][t], buf["mean"][t] = self.obs, action.numpy(), mean.numpy()
            self.obs, reward, terminated, truncated, infos = self.env.step(action.numpy())
            reward = np.array(reward, dtype=np.float64)
            self._returns += reward
            cut = truncated & ~terminated
            if np.any(cut):  # bootstrap the time limit from the episode's last observation
                rows = np.flatnonzero(cut)
                final = np.stack([infos["final_obs"][i] for i in rows])
                with torch.no_grad():
                    value = self.critic(self._critic_input(final, rows)).numpy() * math.sqrt(self.scaler.var + 1e-8)
                reward[cut] += cfg.gamma * value  # in reward units: the critic learns scaled returns
            done = terminated | truncated
            ended = _episodes(infos)
            for row, i in zip(ended, np.flatnonzero(done), strict=True):
                row["return"] = float(self._returns[i])
            self._returns[done] = 0.0
            buf["rewards"][t] = self.scaler.scale(reward, done)
            buf["dones"][t] = done
            episodes += ended
        with torch.no_grad():
            next_value = self.critic(self._critic_input(self.obs)).numpy()
        advantages = np.zeros((T, B), np.float32)
        last = np.zeros(B, np.float32)
        for t in reversed(range(T)):
            value_next = next_value if t == T - 1 else buf["values"][t + 1]
            live = 1.0 - buf["dones"][t]
            delta = buf["rewards"][t] + cfg.gamma * value_next * live - buf["values"][t]
            last = delta + cfg.gamma * cfg.gae_lambda * live * last
            advantages[t] = last
        batch = {k: torch.as_tensor(v.reshape(T * B, *v.shape[2:])) for k, v in buf.items()}
        if self._shield is not None:
            targets, mask = self._shield(batch["obs"].numpy(), batch["mean"].numpy())
            batch["shield_target"], batch["shield_mask"] = torch.as_tensor(targets), torch.as_tensor(mask)
        batch["advantages"] = torch.as_tensor(advantages.reshape(-1))
        batch["returns"] = batch["advantages"] + batch["values"]
        return batch, episodes

    def _learn(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        cfg = self.config
        warming = self.update < cfg.critic_warmup  # the critic alone: the actor keeps its behaviour
        size = cfg.batch // cfg.minibatches
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "bc_loss": 0.0, "kl": 0.0, "clip_fraction": 0.0}
        if self._shield is not None:
            stats["shield_loss"] = 0.0
        count = 0
        for _ in range(cfg.epochs):
            order = torch.as_tensor(self.rng.permutation(cfg.batch))
            for start in range(0, cfg.batch, size):
                idx = order[start : start + size]
                mean = self.actor(batch["obs"][idx])
                logp = _log_prob(batch["actions"][idx], mean, self.log_std)
                ratio = torch.exp(logp - batch["logp"][idx])
                adv = batch["advantages"][idx]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                policy_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
                critic_input = self._critic_input(batch["obs"][idx], idx.numpy() % cfg.num_envs)  # rows t·B + b
                value_loss = 0.5 * ((self.critic(critic_input) - batch["returns"][idx]) ** 2).mean()
                entropy = (self.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
                loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy * entropy
                if warming:
                    loss = cfg.value_coef * value_loss
                elif self.bc_coef > 0 and self.demos is not None:
                    rows = self.rng.integers(0, len(self.demos.actions), cfg.bc_batch)
                    predicted = self.actor(torch.as_tensor(self.demos.observations[rows]))
                    bc_loss = self._bc_error(predicted, torch.as_tensor(self.demos.actions[rows])).mean()
                    loss = loss + self.bc_coef * bc_loss
                    stats["bc_loss"] += float(bc_loss.detach())
                if not warming and self._shield is not None:
                    shield_loss = self._shield_loss(mean, batch, idx)
                    loss = loss + cfg.shield_coef * shield_loss
                    stats["shield_loss"] += float(shield_loss.detach())
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_([*self.actor.parameters(), self.log_std, *self.critic.parameters()],
                                         cfg.max_grad_norm)  # fmt: skip
                self.optimizer.step()
                with torch.no_grad():
                    log_ratio = logp - batch["logp"][idx]
                    kl = float(((ratio - 1) - log_ratio).mean())
                stats["policy_loss"] += float(policy_loss.detach())
                stats["value_loss"] += float(value_loss.detach())
                stats["kl"] += kl
                stats["clip_fraction"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
                count += 1
            if cfg.target_kl is not None and kl > cfg.target_kl:
                break
        out = {k: v / max(count, 1) for k, v in stats.items()}
        if self._shield is not None:
            out["shield_fraction"] = float(batch["shield_mask"].float().mean())
        return out

    @staticmethod
    def _shield_loss(mean: torch.Tensor, batch: dict[str, torch.Tensor], idx: torch.Tensor) -> torch.Tensor:
        """``‖μ(s) − f(s)‖²`` averaged over the minibatch's states that the filter changed (0 if none)."""
        mask = batch["shield_mask"][idx]
        if not bool(mask.any()):
            return mean.sum() * 0.0
        return ((mean[mask] - batch["shield_target"][idx][mask]) ** 2).sum(-1).mean()

    def evaluate(self) -> dict[str, float]:
        """The deterministic actor (the mean action) on ``eval_envs`` episodes with fixed seeds.

        Returns:
            ``eval_goal_reached``, ``eval_safe``, ``eval_collision``, ``eval_dropped`` (rates) and ``eval_return``.
        """
        cfg = self.config
        env = self.make_eval_env(cfg.eval_envs) if self.make_eval_env is not None else None
        if env is None:
            return {}
        try:
            return self._evaluate(env)
        finally:
            env.close()  # e.g. the game human's worker processes

    def _evaluate(self, env: Any) -> dict[str, float]:
        cfg = self.config
        obs, _ = env.reset(seed=10**9 + cfg.seed)
        returns, open_ = np.zeros(cfg.eval_envs), np.ones(cfg.eval_envs, dtype=bool)
        outcomes: dict[str, np.ndarray] = {k: np.zeros(cfg.eval_envs) for k in ("goal_reached", "safe", "collision",
                                                                              "dropped")}  # fmt: skip
        while open_.any():
            with torch.no_grad():
                action = self.actor(torch.as_tensor(obs)).numpy()
            obs, reward, terminated, truncated, infos = env.step(action)
            returns += np.asarray(reward) * open_
            done = (terminated | truncated) & open_
            if done.any():
                metrics = infos["final_info"]["metrics"]
                for key, values in outcomes.items():
                    values[done] = np.asarray(metrics[key])[done]
                open_ &= ~done
        out = {f"eval_{key}": float(values.mean()) for key, values in outcomes.items()}
        out["eval_return"] = float(returns.mean())
        return out

    def train(self, max_updates: int | None = None) -> list[dict[str, float]]:
        """Run the remaining updates (at most ``max_updates`` in this call); returns the log rows (``log.csv``)."""
        cfg = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        if not self._normalised:  # critic statistics from the initial states; the actor keeps its own
            self.critic.set_normalization(self._critic_input(self.obs).numpy())
            self._normalised = True
        rows: list[dict[str, float]] = []
        log = self.out / "log.csv"
        stop = cfg.updates if max_updates is None else min(cfg.updates, self.update + max_updates)
        while self.update < stop:
            start = time.perf_counter()
            if cfg.anneal_lr:
                for group in self.optimizer.param_groups:
                    group["lr"] = cfg.lr * (1.0 - self.update / cfg.updates)
            scheduled = cfg.scheduled_log_std(self.update)
            if scheduled is not None:
                with torch.no_grad():
                    self.log_std.fill_(scheduled)
            self.actor.train()
            batch, episodes = self._rollout()
            stats = self._learn(batch)
            self.update += 1
            self.bc_coef *= cfg.bc_decay
            fps = cfg.batch / (time.perf_counter() - start)
            row = {"update": self.update, "steps": self.update * cfg.batch, "fps": fps, "episodes": len(episodes),
                   "log_std": float(self.log_std.detach().mean()), "bc_coef": self.bc_coef, **stats}  # fmt: skip
            for key in ("return", "steps", "goal_reached", "safe", "collision", "dropped"):
                values = [e[key] for e in episodes if key in e]
                row[f"episode_{key}"] = float(np.mean(values)) if values else math.nan
            row.update(dict.fromkeys(EVAL_KEYS, math.nan))
            if cfg.eval_every and (self.update % cfg.eval_every == 0 or self.update == cfg.updates):
                row.update(self.evaluate())
            rows.append(row)
            write_header = not log.exists()
            with log.open("a", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(row))
                if write_header:
                    writer.writeheader()
                writer.writerow(row)
            if self.on_update is not None:
                self.on_update(row, self)
            if self.update % cfg.checkpoint_every == 0 or self.update == cfg.updates:
                self.save()
        return rows
