"""How a policy's outcomes change under Gaussian action noise: the exploration noise a PPO fine-tuning can afford.

PPO explores with a Gaussian ``a = μ(s) + σ·ξ``, and the goal bonus it learns from is only paid on episodes in which
the *noisy* policy reaches the goal. :func:`noise_sensitivity` rolls a deterministic policy out on the RL runs' vector
env with that noise added, for several σ, on the same episodes (one seed for the scenarios and humans, another for the
noise), and reports the goal and safety rates: a σ under which the goal is rarely reached starves the learner of
the bonus. ``scripts/rl_noise.py`` prints the table.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from training.rl.envs import RLEnvConfig, make_vector_env

OUTCOMES = ("goal_reached", "safe", "collision", "dropped")
"""The episode outcomes counted (the vector env's ``metrics``)."""


def noisy_rollout(
    policy: Callable[[torch.Tensor], torch.Tensor],
    std: float,
    *,
    env: RLEnvConfig | None = None,
    episodes: int = 512,
    seed: int = 0,
) -> dict[str, float]:
    """One episode per sub-environment of ``policy``'s mean action plus ``N(0, std²)`` noise per component.

    Args:
        policy: Observations ``(B, obs_dim)`` → mean actions ``(B, 2)`` (a loaded policy module).
        std: Noise standard deviation in normalized action units, in ``[0, 10]``.
        env: The episodes (``None``: the RL runs' default :class:`RLEnvConfig`).
        episodes: Sub-environments, each running one episode, in ``[1, 10⁶]``.
        seed: Seed of the episodes (``reset(seed=)``); the noise uses ``seed + 1``.

    Returns:
        The rate of each of :data:`OUTCOMES` over the episodes, and ``std``.

    Raises:
        ValueError: ``std`` or ``episodes`` out of range.
    """
    if not (isinstance(std, float | int) and 0.0 <= std <= 10.0):
        raise ValueError(f"std must be in [0, 10], got {std!r}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= 10**6:
        raise ValueError(f"episodes must be an integer in [1, 1e6], got {episodes!r}")
    vector = make_vector_env(env or RLEnvConfig(), episodes)
    rng = np.random.default_rng(seed + 1)
    obs, _ = vector.reset(seed=seed)
    open_ = np.ones(episodes, dtype=bool)
    outcomes = {key: np.zeros(episodes) for key in OUTCOMES}
    while open_.any():
        with torch.no_grad():
            action = policy(torch.as_tensor(obs)).numpy()
        action = (action + std * rng.standard_normal(action.shape)).astype(np.float32)
        obs, _, terminated, truncated, infos = vector.step(action)
        done = (terminated | truncated) & open_
        if done.any():
            metrics = infos["final_info"]["metrics"]
            for key, values in outcomes.items():
                values[done] = np.asarray(metrics[key])[done]
            open_ &= ~done
    return {"std": float(std), **{key: float(values.mean()) for key, values in outcomes.items()}}


def noise_sensitivity(
    policy: Callable[[torch.Tensor], torch.Tensor], stds: Sequence[float], **kwargs: Any
) -> list[dict[str, float]]:
    """:func:`noisy_rollout` for every ``std`` on the same episodes (keyword arguments are passed on)."""
    return [noisy_rollout(policy, float(std), **kwargs) for std in stds]


def markdown(rows: Sequence[dict[str, float]]) -> str:
    """The rows as a markdown table (σ, the log σ PPO's ``--init-log-std`` takes, and the rates in %)."""
    lines = ["| σ | log σ | goal reached [%] | safe [%] | collision [%] | dropped [%] |", "|---|---|---|---|---|---|"]
    for row in rows:
        log_std = f"{np.log(row['std']):.1f}" if row["std"] > 0 else "–"
        rates = " | ".join(f"{100 * row[key]:.1f}" for key in OUTCOMES)
        lines.append(f"| {row['std']:.3f} | {log_std} | {rates} |")
    return "\n".join(lines)
