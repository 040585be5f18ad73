"""Bad input to the game, the expert and the safety filter is refused by name; valid input never crashes.

Property-based (Hypothesis, derandomized). The game runs with interpreted kernels (``codegen=False``) so that
each example costs milliseconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experts import GNEExpert, solve_game
from experts.mcp import MCPStatus, SolverConfig
from experts.safety import SafetyFilter, SafetyFilterConfig
from hrc_env import TaskConfig, paper_scenario, payload_carry_v0, random_scenario

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)
QUICK = SolverConfig(codegen=False, max_iter=60)
S2 = paper_scenario(2)
GOOD = {"x0": S2.initial_state(), "targets": S2.targets(3.0), "obstacles": S2.obstacles}
finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])


@pytest.mark.parametrize(
    ("overrides", "error", "match"),
    [
        ({"alpha": None}, TypeError, "alpha must be a real number"),
        ({"alpha": "0.1"}, TypeError, "alpha must be a real number"),
        ({"alpha": 1.0}, ValueError, r"alpha must be in \(0.0, 1.0\)"),
        ({"beta": math.nan}, ValueError, "beta must be a finite number"),
        ({"x0": np.zeros((2, 3))}, ValueError, "x0"),
        ({"x0": np.full((2, 4), math.inf)}, ValueError, "x0"),
        ({"targets": [[0.0, 0.0]]}, ValueError, "targets"),
        ({"obstacles": [[0.0, 4.0]]}, ValueError, "obstacles"),
        ({"obstacles": [[0.0, 4.0, -0.5]]}, ValueError, "obstacles"),
        ({"dt": 0.0}, ValueError, "dt"),
        ({"payload_length": "3"}, TypeError, "payload_length"),
        ({"config": "task"}, TypeError, "config must be a TaskConfig"),
        ({"horizon": 0}, ValueError, "horizon"),
        ({"segment_samples": 0}, ValueError, "segment_samples"),
        ({"speed": 1.0}, TypeError, "unexpected keyword"),
    ],
)
def test_bad_game_arguments_name_themselves(overrides, error, match):
    kwargs = {**GOOD, "alpha": 0.1, "solver": QUICK, **overrides}
    with pytest.raises(error, match=match):
        solve_game(**kwargs)


@SETTINGS
@given(
    seed=st.integers(0, 10_000),
    alpha=st.floats(0.01, 0.99),
    beta=st.floats(0.01, 0.99),
    speed=st.tuples(finite, finite).map(lambda v: np.clip(np.array(v) / 30.0, -1.0, 1.0)),
    obstacles=st.integers(0, 2),
)
def test_any_valid_game_returns_a_status_and_finite_values(seed, alpha, beta, speed, obstacles):
    """A solve never raises on valid input; it returns a status and finite trajectories and residuals (the
    start velocity may make the game infeasible: that is a status too)."""
    scenario = random_scenario(np.random.default_rng(seed), obstacles)
    x0 = scenario.initial_state()
    x0[1, 2:] = speed
    solution = solve_game(x0, scenario.targets(3.0), scenario.obstacles, alpha, beta, solver=QUICK, max_obstacles=2)
    assert isinstance(solution.status, MCPStatus)
    assert np.all(np.isfinite(solution.positions)) and math.isfinite(solution.residual)
    assert solution.converged == (solution.status is MCPStatus.CONVERGED)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"players": "robots"}, ValueError, "players must be one of"),
        ({"segment_samples": 0}, ValueError, r"segment_samples must be an integer in \[1, 100\]"),
        ({"segment_samples": 2.5}, ValueError, "segment_samples"),
        ({"horizon": 0}, ValueError, r"horizon must be an integer in \[1, 100\]"),
        ({"horizon": 10_000}, ValueError, "horizon"),
        ({"config": {"dt": 0.1}}, TypeError, "config must be a TaskConfig"),
        ({"margin": -0.1}, ValueError, "margin"),
        ({"alpha": 2.0}, ValueError, "alpha"),
        ({"solver": {"max_iter": 3}}, TypeError, "solver must be a SolverConfig"),
    ],
)
def test_bad_expert_arguments_fail_at_construction(kwargs, error, match):
    with pytest.raises(error, match=match):
        GNEExpert(**kwargs)


def test_the_expert_refuses_an_observation_of_the_wrong_size():
    with pytest.raises(ValueError, match=r"obs must have shape \(28,\)"):
        GNEExpert("robot").act(np.zeros(27, dtype=np.float32))


# ------------------------------------------------------------------------------------------------ safety filter
def robot_observations() -> list[np.ndarray]:
    """Robot observations of a few random episodes near obstacles (random actions)."""
    config = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)
    env = payload_carry_v0.parallel_env(config=config)
    rng = np.random.default_rng(0)
    out = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        for _ in range(15):
            out.append(obs["robot"])
            obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    return out


OBSERVATIONS = robot_observations()


@SETTINGS
@given(index=st.integers(0, len(OBSERVATIONS) - 1), proposal=st.tuples(finite, finite))
def test_the_filter_returns_a_finite_action_in_the_unit_disc_for_any_finite_proposal(index, proposal):
    shield = SafetyFilter()
    action = shield.filter(OBSERVATIONS[index], np.array(proposal))
    assert action.shape == (2,) and np.all(np.isfinite(action))
    if shield.last_status != 0:
        assert np.hypot(*action) <= 1.0 + 1e-9


@SETTINGS
@given(
    proposal=st.one_of(
        st.tuples(non_finite, finite).map(np.array),
        st.lists(finite, min_size=3, max_size=4).map(np.array),
        st.lists(finite, min_size=1, max_size=1),
        st.none(),
        st.text(max_size=3),
    )
)
def test_the_filter_refuses_a_malformed_proposal(proposal):
    with pytest.raises((TypeError, ValueError), match=r"actions\[proposal\]"):
        SafetyFilter().filter(OBSERVATIONS[0], proposal)


def test_the_filter_refuses_a_malformed_observation():
    shield = SafetyFilter()
    with pytest.raises(ValueError, match=r"obs must have shape \(28,\)"):
        shield.filter(np.zeros(31), np.zeros(2))
    bad = OBSERVATIONS[0].copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="obs must be finite"):
        shield.filter(bad, np.zeros(2))
    with pytest.raises(ValueError, match="margin"):
        SafetyFilterConfig(margin=-0.01)
