"""Behaviour cloning into a stable-baselines3 PPO actor, for RL fine-tuning on ``hrc_env/PayloadCarry-v0``.

:func:`bc_ppo` builds a PPO whose policy sees the observation through :class:`NormalizedObservation` (the
same feature selection and normalisation as :class:`~training.policy.MLPPolicy`, stored in the policy's
kwargs, so ``PPO.load`` restores it) and trains the actor on the demonstrations. The usual pitfalls are
handled:

* the loss is on the Gaussian's **mean** action (``get_distribution(obs).distribution.mean``), never on
  sampled actions, and only the actor's parameters move (the critic and ``log_std`` are left alone);
* ``log_std`` starts small (``log_std_init=-2``, σ ≈ 0.14 of the unit action), so the first PPO rollouts
  stay close to the cloned behaviour instead of drowning it in exploration noise;
* the action space is the env's ``Box(-1, 1, (2,))``: PPO clips to it, the env projects onto the unit disc,
  and the expert's labels already lie in the disc.

The result is an ordinary PPO: ``model.save(path)``, ``PPO.load(path, env=env)`` and ``model.learn(n)``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from tqdm.auto import trange

from training.data import Demonstrations
from training.policy import PolicyConfig, feature_index


class NormalizedObservation(BaseFeaturesExtractor):
    """Select and standardise observation entries (fixed statistics from the demonstrations).

    Args:
        observation_space: The env's observation space.
        index: Observation entries the policy sees.
        mean: Their means.
        std: Their standard deviations.
    """

    index: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, observation_space: gym.Space, index: list[int], mean: list[float], std: list[float]) -> None:
        super().__init__(observation_space, features_dim=len(index))
        self.register_buffer("index", torch.tensor(index, dtype=torch.long))
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Standardised features."""
        return (torch.index_select(observations, -1, self.index) - self.mean) / self.std


def normalization(demos: Demonstrations, exclude: tuple[str, ...]) -> dict[str, list]:
    """The :class:`NormalizedObservation` kwargs of ``demos``."""
    index = feature_index(demos.obs_dim, exclude)
    x = demos.observations[:, index].astype(np.float64)
    std = x.std(axis=0)
    return {"index": index, "mean": x.mean(axis=0).tolist(), "std": np.where(std > 1e-6, std, 1.0).tolist()}


def make_ppo(
    env: gym.Env | Any,
    demos: Demonstrations,
    *,
    policy_config: PolicyConfig | None = None,
    log_std_init: float = -2.0,
    seed: int = 0,
    **ppo_kwargs: Any,
) -> PPO:
    """A PPO with the normalising extractor and an MLP actor and critic of ``policy_config.hidden``."""
    policy_config = policy_config or PolicyConfig()
    activations = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}
    hidden = list(policy_config.hidden)
    policy_kwargs = {
        "features_extractor_class": NormalizedObservation,
        "features_extractor_kwargs": normalization(demos, policy_config.exclude),
        "net_arch": {"pi": hidden, "vf": hidden},
        "activation_fn": activations[policy_config.activation],
        "log_std_init": log_std_init,
    }
    return PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, **ppo_kwargs)


def actor_parameters(model: PPO) -> list[nn.Parameter]:
    """The parameters that shape the mean action (extractor, actor MLP, action head), not the critic or σ."""
    policy = model.policy
    modules = [policy.mlp_extractor.policy_net, policy.action_net]
    if not policy.share_features_extractor:
        modules.append(policy.pi_features_extractor)
    return [p for module in modules for p in module.parameters()]


def mean_actions(model: PPO, observations: torch.Tensor) -> torch.Tensor:
    """The Gaussian's mean action for a batch of observations (differentiable)."""
    distribution = model.policy.get_distribution(observations).distribution
    assert isinstance(distribution, torch.distributions.Distribution)  # a Box action: one diagonal Gaussian
    return distribution.mean


def bc_actor(
    model: PPO,
    demos: Demonstrations,
    *,
    epochs: int = 50,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = True,
) -> list[float]:
    """Train the PPO actor's mean action on the demonstrations (MSE); returns the loss of each epoch."""
    device = model.policy.device
    x = torch.as_tensor(demos.observations, device=device)
    y = torch.as_tensor(demos.actions, device=device)
    optimizer = torch.optim.Adam(actor_parameters(model), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    model.policy.set_training_mode(True)
    for _ in trange(epochs, disable=not progress, desc="BC of the PPO actor"):
        order = torch.randperm(len(x), generator=generator).to(device)
        total = 0.0
        for i in range(0, len(x), batch_size):
            index = order[i : i + batch_size]
            loss = ((mean_actions(model, x[index]) - y[index]) ** 2).sum(dim=-1).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(index)
        losses.append(total / len(x))
    model.policy.set_training_mode(False)
    return losses


def bc_ppo(
    env: gym.Env | Any,
    demos: Demonstrations,
    *,
    policy_config: PolicyConfig | None = None,
    epochs: int = 50,
    lr: float = 1e-3,
    log_std_init: float = -2.0,
    seed: int = 0,
    progress: bool = True,
    **ppo_kwargs: Any,
) -> PPO:
    """A PPO on ``env`` whose actor is behaviour-cloned from ``demos`` (ready for ``save`` and ``learn``)."""
    if demos.obs_dim != int(np.prod(env.observation_space.shape or ())):
        raise ValueError(
            f"demonstrations have {demos.obs_dim} observation entries, the env has {env.observation_space.shape}"
        )
    model = make_ppo(env, demos, policy_config=policy_config, log_std_init=log_std_init, seed=seed, **ppo_kwargs)
    bc_actor(model, demos, epochs=epochs, lr=lr, seed=seed, progress=progress)
    return model


class SB3Policy:
    """``act(obs)`` of a stable-baselines3 model: its deterministic (mean) action."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def reset(self) -> None:
        """Stateless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The mean action, clipped to the action box as PPO does."""
        action, _ = self.model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return np.asarray(action, dtype=float)
