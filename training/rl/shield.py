"""Shield distillation: a loss that teaches the actor the safety filter's corrections, so that it needs no filter.

A fine-tuned robot collides where its mean action ``μ(s)`` misses the sharp correction that the expert's
plans make at the obstacle boundaries. The safety filter of :mod:`experts.safety` computes exactly such a
correction from the robot's own observation: the nearest action ``f(s, μ(s))`` that keeps the predicted payload
clear (a two-variable QP, no iterations). Behind the filter the shipped network is as safe as the expert, but
the filter is then part of the controller. Here it is a teacher instead (shielded RL, Alshiekh et al., *Safe
Reinforcement Learning via Shielding*, AAAI 2018, with the shield's actions distilled into the policy as in
policy distillation, Rusu et al., ICLR 2016):

    L_shield = mean over {s in the rollout : f(s, μ_old(s)) ≠ μ_old(s)} of ‖μ(s) − f(s, μ_old(s))‖²,

added to the PPO loss with weight ``shield_coef``. ``μ_old`` is the actor that collected the rollout, so the
targets are fixed during an update; the states are the rollout's own, so the loss acts where the actor goes,
not where the expert went. Where the filter passes the action the loss is zero: it changes the actor only
where the actor would otherwise leave the filter's safe set. The deployed actor and its exports are
unchanged in form and run bare.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from experts.safety import PASSED, SafetyFilter, SafetyFilterConfig


class ShieldTargets:
    """The safety filter's action for every state of a rollout.

    Args:
        task: The task of the env (``None``: the defaults), which the filter's predictions use.
        config: The filter's settings (``None``: :class:`~experts.safety.SafetyFilterConfig`'s defaults, the
            ones ``hrc evaluate --safety-filter`` runs).
    """

    def __init__(self, task: Any = None, config: SafetyFilterConfig | None = None) -> None:
        self.filter = SafetyFilter(None, config, task)

    def __call__(self, obs: np.ndarray, mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filtered actions ``(N, 2)`` and the mask ``(N,)`` of the states where the filter changed ``mean``.

        Args:
            obs: ``(N, obs_dim)`` robot observations.
            mean: ``(N, 2)`` the actor's mean actions at them (normalized, in the unit disc).
        """
        obs, mean = np.asarray(obs, dtype=np.float64), np.asarray(mean, dtype=np.float64)
        if obs.ndim != 2 or mean.shape != (obs.shape[0], 2):
            raise ValueError(f"obs must be (N, obs_dim) and mean (N, 2), got {obs.shape} and {mean.shape}")
        targets = mean.copy()
        mask = np.zeros(obs.shape[0], dtype=bool)
        for i in range(obs.shape[0]):
            action = self.filter.filter(obs[i], mean[i])
            if self.filter.last_status != PASSED:
                targets[i], mask[i] = action, True
        return targets.astype(np.float32), mask
