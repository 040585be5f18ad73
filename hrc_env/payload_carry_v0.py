"""PettingZoo environment ``payload_carry_v0``: a human and a robot carry a rigid payload past obstacles.

Use ``parallel_env(**kwargs)`` (native parallel API), ``env(**kwargs)`` (AEC, through PettingZoo's
conversion, with the order-enforcing wrapper) or ``raw_env(**kwargs)`` (the AEC env without wrappers).

Each agent is a planar double integrator (docs/formulation.md §1). Agents: ``"human"`` and ``"robot"``.

## Action Space
``Box(-1, 1, (2,), float32)`` per agent: a normalized acceleration ``u``; the applied acceleration is
``a = a_max · u``. A ``u`` outside the unit disc is projected radially onto it (so ``‖a‖ ≤ a_max``, the disc
of ``docs/formulation.md`` §1). NaN or infinite actions raise ``ValueError``. Speeds above ``v_max`` after a
step are scaled back to ``v_max``.

## Observation Space
``Box(float32, (16 + 4K,))`` per agent; K = ``config.max_obstacles`` (default 3, so 28 entries). The table
(index, meaning, unit, bounds) is in :mod:`hrc_env.observation`: own position and velocity, the partner's
relative position and velocity, own and partner targets relative to the own position, the payload distance
error, the K nearest obstacles (relative centre, radius, presence mask), α, β and the fraction of the episode
left. ``state()`` / ``state_space`` give the global state (absolute positions, velocities, targets, obstacle
slots, α, β, time left), and ``unwrapped.situation()`` the exact float64 situation an expert solves from.

## Rewards
Per player, the negative stage cost of its objective (``docs/formulation.md`` §1) at the step, ``−‖x_i(k+1) −
x_i,f‖² − λ_a‖a_i(k)‖²``; the robot also pays ``λ_s s²`` with ``s`` the least slack that puts the payload on the
band. Both players then lose ``band_penalty`` (default 1.0) on every step with ``|‖x_1 − x_2‖ − d| > ε``,
``collision_penalty`` (default 100) on a step the payload penetrates an obstacle and ``drop_penalty`` (default
100) on a step it is dropped. Weights and penalties come from ``TaskConfig.cost`` and ``TaskConfig.reward``
(defaults λ_a = 0.1, λ_s = 1e3).

## Episode End
* Terminated, success: both players are within ``goal_tolerance`` (0.05 m) of their targets.
* Terminated, failure: the payload *segment* penetrates an obstacle (exact segment–disc distance below the
  radius), or the payload is dropped (``|‖x_1 − x_2‖ − d|`` above ``drop_threshold``, default 10·ε). Either
  can be turned into a non-terminal event with ``terminate_on_collision`` / ``terminate_on_drop``.
* Truncated: after ``min(T_f / dt, max_cycles)`` steps (default 100).

``infos[agent]`` carry ``distance_error`` [m], ``min_clearance`` [m] (exact, ``inf`` without obstacles),
``collision``, ``dropped``, ``success`` and the step ``t``; at the end of an episode also ``episode``, the
metrics of the run (``docs/formulation.md`` §4, :func:`hrc_env.metrics.episode_metrics`).

## Arguments
* ``scenario``: a :class:`~hrc_env.scenarios.Scenario`, a paper scenario number (1, 2, 3), a sampler
  ``rng -> Scenario`` (e.g. :class:`~hrc_env.scenarios.ScenarioSampler`), or ``None`` for random feasible
  scenarios. ``reset(options={"scenario": ...})`` overrides it for one episode.
* ``config``: a :class:`~hrc_env.config.TaskConfig`.
* ``alpha``, ``beta``: responsibility weights in (0, 1) shown in the observations (default 0.05; β = α when
  ``None``), or ``(low, high)`` ranges drawn per episode; ``reset`` options ``alpha`` / ``beta`` override.
* ``render_mode``: ``"rgb_array"`` or ``"human"``.
* ``max_cycles``: truncation step budget.

## Version History
* v0: initial release.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from hrc_env.envs.parallel import PayloadCarryParallelEnv

__all__ = ["PayloadCarryParallelEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> PayloadCarryParallelEnv:
    """The native parallel environment (keyword arguments: see the module docstring)."""
    return PayloadCarryParallelEnv(**kwargs)


def raw_env(**kwargs: Any) -> Any:
    """The AEC environment converted from the parallel one, without wrappers."""
    return parallel_to_aec_wrapper(parallel_env(**kwargs))


def env(**kwargs: Any) -> Any:
    """The AEC environment with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))
