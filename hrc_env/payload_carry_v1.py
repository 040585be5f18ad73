"""PettingZoo environment ``payload_carry_v1``: ``payload_carry_v0`` with a reward designed for learning.

Use ``parallel_env(**kwargs)`` (native parallel API), ``env(**kwargs)`` (AEC, through PettingZoo's
conversion, with the order-enforcing wrapper), ``raw_env(**kwargs)`` (the AEC env without wrappers) or
``vector_parallel_env(num_envs=B, **kwargs)`` (B sub-environments as numpy batches, PettingZoo's per-agent
dicts of ``(B, ...)`` arrays, Gymnasium's autoreset; :mod:`hrc_env.envs.vector_parallel`). The robot's side
is the Gymnasium env ``hrc_env/PayloadCarry-v1`` (:class:`~hrc_env.envs.v1.PayloadCarryRobotEnvV1`), and
``gym.make_vec("hrc_env/PayloadCarry-v1", num_envs=B, vectorization_mode="vector_entry_point")`` its native
vector env (:mod:`hrc_env.envs.vector`).

The task, the physics, the observations and the episode ends are v0's; only the reward, the info names and
the scenario sampler change. Agents: ``"human"`` and ``"robot"``, planar double integrators.

## Action Space
``Box(-1, 1, (2,), float32)`` per agent: a normalized acceleration ``u``; the applied acceleration is
``a = a_max · u``. A ``u`` outside the unit disc is projected radially onto it. NaN or infinite actions raise
``ValueError``. Speeds above ``v_max`` after a step are scaled back to ``v_max``.

## Observation Space
``Box(float32, (16 + 4K,))`` per agent, K = ``config.max_obstacles`` (default 3, so 28 entries): v0's layout,
the table of :mod:`hrc_env.observation`, so policies trained on v0 run unchanged.

## Rewards
A cooperative task: both agents get the same shared terms, and each pays for its own action. With D the mean
of both players' distances to their targets, ``Φ = −min(D, D_max)/L`` (``max_distance`` D_max = 15 m,
``progress_scale`` L = 1 m), e the payload distance error ``‖x_1 − x_2‖ − d`` and e_drop the drop distance,
the reward of agent i on step k (0-based, from state s to s′) is

``r_i = γΦ(s′) − Φ(s) − w_b·min(1, (e/e_drop)²) − w_o·[|e| > ε] − w_u·‖u_i‖² + B·[goal reached]``

with ``gamma`` γ = 0.99, ``band_weight`` w_b = 1.0, ``out_of_band_weight`` w_o = 0.1, ``control_weight``
w_u = 0.05 (u_i the projected normalized action) and ``success_bonus`` B = 10. On a step that ends in a
failure (the payload penetrates an obstacle or is dropped) both agents get ``−P(k)`` instead, with
``P(k) = P0 + c_max·(T − k)``, ``failure_penalty`` P0 = 10 and T the step budget (100).

With ``clearance_weight`` w_c > 0 the shared part also pays the obstacle-clearance cost
``w_c·max(0, 1 − c/c_m)²`` of the least payload clearance c after the step (``clearance_margin`` c_m = 0.1 m):
a cost for riding the obstacle boundaries that leaves no margin for the partner's or the own action errors.
By default w_c = 0 and the term is absent.

* Progress is potential-based shaping (Ng, Harada & Russell, 1999): Φ depends on the state alone, so the
  shaping changes no optimal policy of the γ-discounted task; set γ to the learner's discount. Its
  discounted sum telescopes; an undiscounted return (what ``Monitor`` reports) keeps ``−(1 − γ)·Φ`` of every
  step, at most ``(1 − γ)·D_max/L`` (0.15) per step.
* Every step that does not fail loses at most ``c_max = w_b + w_o + w_u + w_c + γ·Δ_max/L`` (1.447 with the
  defaults), Δ_max = ``mean_i(v_max,i·dt + ½·a_max,i·dt²)`` (0.3 m) being the most D moves in a step; and
  gains at most ``B + γ·Δ_max/L + (1 − γ)·D_max/L`` (10.447).
* Failing early never pays. Take two runs with the same first k steps (rewards summing to S). One fails on
  step k: it scores ``S − P0 − c_max·(T − k)``. The other carries on with any actions and does not fail: its
  T − k remaining steps each lose at most c_max, so it scores at least ``S − c_max·(T − k)``, P0 more. If it
  instead fails later, on step m > k, it scores at least ``S − c_max·(m − k) − P0 − c_max·(T − m)``, exactly
  the early failure's score, and more unless every step in between is the worst case of every term at once.
* Bound: ``|r| ≤ max(P0 + c_max·T, gain bound)`` on every step (154.7 with the defaults), under any action.
* Typical returns: about +5 to +20 for a carry that reaches the goal (progress D_0/L plus B), around −140
  for an early drop; the ordering expert > behaviour cloning > zero action > yanking the payload is tested
  in ``tests/training/test_v1_reward_ordering.py``.

The weights are :class:`~hrc_env.config.RewardV1Config` (argument ``reward``); v1 does not read
``TaskConfig.reward`` (v0's penalties). ``infos[agent]["stage_cost"]`` keeps the game's own stage cost of that
agent (docs/formulation.md §1, ``‖x_i⁺ − x_i,f‖² + λ_a‖a_i‖²``, the robot plus ``λ_s s²``; minus v0's reward
before its penalties), for the expert and the metrics.

## Episode End
As v0:

* Terminated, success: both players are within ``goal_tolerance`` (0.05 m) of their targets.
* Terminated, failure: the payload segment penetrates an obstacle, or the payload is dropped
  (``|e| > drop_threshold``, default 10·ε). ``terminate_on_collision`` / ``terminate_on_drop`` make them
  non-terminal; ``−P(k)`` is then paid on every failing step.
* Truncated: after ``min(T_f / dt, max_cycles)`` steps (default 100).

``infos[agent]`` carry ``distance_error`` [m], ``min_clearance`` [m] (exact, ``inf`` without obstacles), the
outcome flags ``goal_reached``, ``collision``, ``dropped`` and ``safe`` (no collision and no drop so far),
``t`` and ``stage_cost``; at the end of an episode also ``metrics`` (:data:`~hrc_env.envs.v1.METRICS`: the
run metrics of :func:`hrc_env.metrics.episode_metrics` under the same flag names). ``metrics`` is a key no
standard wrapper writes: SB3's ``Monitor`` and Gymnasium's ``RecordEpisodeStatistics`` own ``episode``.

## Arguments
* ``scenario``: a :class:`~hrc_env.scenarios.Scenario`, a paper scenario number (1, 2, 3), a
  :class:`~hrc_env.scenarios.ScenarioSampler`, a sampler ``rng -> Scenario``, or ``None`` for random feasible
  scenarios. Random scenarios come from :func:`~hrc_env.sampling.sample_scenarios` (the vector envs'
  sampler; the same distribution as v0's :func:`~hrc_env.scenarios.random_scenario`, another stream).
  ``reset(options={"scenario": ...})`` overrides it for one episode.
* ``config``: a :class:`~hrc_env.config.TaskConfig`.
* ``alpha``, ``beta``: responsibility weights in (0, 1) (default 0.05; β = α when ``None``), or ``(low, high)``
  ranges drawn per episode.
* ``reward``: a :class:`~hrc_env.config.RewardV1Config`.
* ``render_mode``: ``"rgb_array"`` or ``"human"``.
* ``max_cycles``: truncation step budget.

## Version History
* v1: the learning reward (bounded, potential-based progress, failure never pays), the outcome names
  ``goal_reached``/``collision``/``dropped``/``safe``, metrics under ``metrics``, the game's cost in
  ``stage_cost``, batched scenario sampling, native vector envs.
* v0: initial release (the negative game stage cost plus penalties).
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from hrc_env.envs.v1 import PayloadCarryParallelEnvV1
from hrc_env.envs.vector_parallel import PayloadCarryVectorParallelEnv

__all__ = [
    "PayloadCarryParallelEnvV1",
    "PayloadCarryVectorParallelEnv",
    "env",
    "parallel_env",
    "raw_env",
    "vector_parallel_env",
]


def parallel_env(**kwargs: Any) -> PayloadCarryParallelEnvV1:
    """The native parallel environment (keyword arguments: see the module docstring)."""
    return PayloadCarryParallelEnvV1(**kwargs)


def raw_env(**kwargs: Any) -> Any:
    """The AEC environment converted from the parallel one, without wrappers."""
    return parallel_to_aec_wrapper(parallel_env(**kwargs))


def env(**kwargs: Any) -> Any:
    """The AEC environment with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))


def vector_parallel_env(num_envs: int = 1, **kwargs: Any) -> PayloadCarryVectorParallelEnv:
    """``num_envs`` parallel envs batched as numpy arrays (see :mod:`hrc_env.envs.vector_parallel`)."""
    return PayloadCarryVectorParallelEnv(num_envs=num_envs, **kwargs)
