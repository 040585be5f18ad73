"""Closed-loop rollout of the PettingZoo environment with one ``act(obs)`` controller per agent."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from hrc_env.metrics import Trajectory
from hrc_env.protocol import Policy, reset_if_stateful


def rollout_parallel(
    env: Any,
    policies: Mapping[str, Policy],
    *,
    seed: int | None = None,
    options: dict | None = None,
    label: str = "",
    on_step: Callable[[], None] | None = None,
) -> tuple[Trajectory, dict[str, float]]:
    """Run one episode of the PettingZoo parallel env with one policy per agent.

    Args:
        env: A ``payload_carry_v0`` or ``payload_carry_v1`` parallel env.
        policies: ``act(obs)`` policy per agent name.
        seed: Passed to ``reset``.
        options: Passed to ``reset``.
        label: Label of the returned trajectory.
        on_step: Called after the reset and after every step (e.g. to grab a frame).

    Returns:
        The trajectory and the episode metrics from the final ``infos`` (v1's ``metrics``, v0's ``episode``).
    """
    obs, infos = env.reset(seed=seed, options=options)
    for policy in policies.values():
        reset_if_stateful(policy)
    if on_step is not None:
        on_step()
    while env.agents:
        actions = {agent: policies[agent].act(obs[agent]) for agent in env.agents}
        obs, _, _, _, infos = env.step(actions)
        if on_step is not None:
            on_step()
    final = infos["robot"]
    return env.core.trajectory(label), final["metrics"] if "metrics" in final else final["episode"]  # v1 | v0
