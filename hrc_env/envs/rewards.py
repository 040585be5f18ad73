"""The reward of every version, each written once for plain floats and for numpy batches.

The single environments call these functions with floats on their hot path; the vector environments call
them with ``(B,)`` arrays. A version's reward lives here and nowhere else, so a new version changes the
reward in one place (the versioned modules document it).

* :func:`stage_costs`: the game's own stage cost of each player (docs/formulation.md §1); v1 reports it in
  ``info["stage_cost"]``.
* :func:`v0_rewards`: the negative stage cost plus the v0 penalties.
* :func:`potential`, :func:`v1_shared_reward`: the v1 learning reward (potential-based progress, success
  bonus, normalized band cost, an optional obstacle-clearance cost, failure penalty); each agent then pays its
  own :func:`control_cost`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hrc_env import dynamics
from hrc_env.config import RewardV1Config, TaskConfig


def _minimum(a: Any, b: float) -> Any:
    return min(a, b) if isinstance(a, float) else np.minimum(a, b)


def _sqrt(x: Any) -> Any:
    return math.sqrt(x) if isinstance(x, float) else np.sqrt(x)


def stage_costs(x1: Any, x2: Any, t1: Any, t2: Any, a1: Any, a2: Any, config: TaskConfig) -> tuple[Any, Any]:
    """Each player's stage cost at a step: ``‖x_i⁺ − x_i,f‖² + λ_a‖a_i‖²``, the robot plus ``λ_s s²``.

    Args:
        x1: Human position after the step [m].
        x2: Robot position after the step [m].
        t1: Human target [m].
        t2: Robot target [m].
        a1: Human acceleration applied over the step [m/s²].
        a2: Robot acceleration applied over the step [m/s²].
        config: The task (weights ``config.cost``, band ``d ± ε``).

    Returns:
        ``(human cost, robot cost)``, floats or arrays like the inputs.
    """
    lam = config.cost.lambda_a
    c1 = dynamics.tracking_cost(x1, t1) + dynamics.effort_cost(a1, lam)
    c2 = dynamics.tracking_cost(x2, t2) + dynamics.effort_cost(a2, lam)
    slack = dynamics.band_violation(x1, x2, config.payload_length, config.band_tolerance)
    c2 += config.cost.lambda_s * slack * slack
    return c1, c2


def v0_rewards(
    costs: tuple[Any, Any], distance_error: Any, collision: Any, dropped: Any, config: TaskConfig
) -> tuple[Any, Any]:
    """The v0 rewards: minus each player's stage cost, minus the shared penalties of ``config.reward``."""
    rew = config.reward
    penalty = rew.band_penalty * (abs(distance_error) > config.band_tolerance)
    penalty += rew.collision_penalty * collision + rew.drop_penalty * dropped
    return -costs[0] - penalty, -costs[1] - penalty


def potential(x1: Any, x2: Any, t1: Any, t2: Any, reward: RewardV1Config) -> Any:
    """The v1 potential ``Φ = −min(D, D_max)/L``, D the mean of both players' distances to their targets [-]."""
    mean = 0.5 * (_sqrt(dynamics.squared_distance(x1, t1)) + _sqrt(dynamics.squared_distance(x2, t2)))
    return -_minimum(mean, reward.max_distance) / reward.progress_scale


def clearance_cost(clearance: Any, reward: RewardV1Config) -> Any:
    """``w_c·max(0, 1 − c/c_m)²`` of the least payload clearance c [m] (``inf`` without obstacles), in ``[0, w_c]``.

    It is 0 from the margin c_m on and grows to w_c as the payload touches an obstacle, so a policy learns to
    keep a margin that its own action errors and its partner's cannot close; a penetrating step fails and pays
    the failure penalty instead.
    """
    if isinstance(clearance, float):
        gap = max(0.0, 1.0 - max(clearance, 0.0) / reward.clearance_margin)
    else:
        gap = np.maximum(0.0, 1.0 - np.maximum(clearance, 0.0) / reward.clearance_margin)
    return reward.clearance_weight * gap * gap


def control_cost(u_squared: Any, reward: RewardV1Config) -> Any:
    """``w_u·‖u‖²`` of one agent's normalized (projected) action, ``u_squared = ‖u‖² ≤ 1``."""
    return reward.control_weight * u_squared


def v1_shared_reward(
    phi: Any,
    phi_next: Any,
    distance_error: Any,
    goal_reached: Any,
    failed: Any,
    steps_left: Any,
    reward: RewardV1Config,
    config: TaskConfig,
    clearance: Any = math.inf,
) -> Any:
    """The part of the v1 reward both agents share; a failing step gets ``−P(k)`` and nothing else.

    Args:
        phi: Potential before the step.
        phi_next: Potential after the step.
        distance_error: ``‖x_1 − x_2‖ − d`` after the step [m].
        goal_reached: Both players within ``goal_tolerance`` of their targets after the step.
        failed: The payload penetrates an obstacle or is dropped after the step.
        steps_left: ``T − k`` for step k (0-based), the steps from this one to the end of the horizon.
        reward: The v1 weights.
        config: The task (``ε``, the drop distance and the bounds of ``c_max``).
        clearance: Least clearance of the payload segment from the obstacles after the step [m] (``inf``
            without obstacles); read only when ``reward.clearance_weight`` > 0.

    Returns:
        The shared reward; the caller subtracts each agent's :func:`control_cost` where ``failed`` is false.
    """
    relative = distance_error / config.drop_distance
    band = reward.band_weight * _minimum(relative * relative, 1.0)
    band += reward.out_of_band_weight * (abs(distance_error) > config.band_tolerance)
    shared = reward.gamma * phi_next - phi - band + reward.success_bonus * goal_reached
    if reward.clearance_weight > 0.0:
        shared = shared - clearance_cost(clearance, reward)
    penalty = reward.failure_penalty + reward.step_cost_bound(config) * steps_left
    if isinstance(shared, float):
        return -penalty if failed else shared
    return np.where(failed, -penalty, shared)


def v1_rewards(shared: Any, u_squared: tuple[Any, Any], failed: Any, reward: RewardV1Config) -> tuple[Any, Any]:
    """Both agents' v1 rewards: the shared part minus the agent's own control cost (none on a failing step)."""
    human, robot = (shared - control_cost(u2, reward) * (1 - failed) for u2 in u_squared)
    return human, robot
