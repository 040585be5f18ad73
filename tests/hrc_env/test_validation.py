"""Bad input is refused with an error that names it; valid input keeps the state finite and within its limits.

Property-based (Hypothesis, derandomized so every run draws the same examples) at every boundary where a user
hands data to the task: actions, reset options, scenarios, configs and the environment constructors.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc_env import ENV_ID, Scenario, TaskConfig, paper_scenario, payload_carry_v0
from hrc_env.config import MAX_EPISODE_STEPS

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])


def bad_actions() -> st.SearchStrategy:
    """Actions that are not two finite numbers."""
    return st.one_of(
        st.none(),
        st.text(max_size=4),
        st.just({"x": 1.0}),
        st.lists(finite, min_size=0, max_size=1).map(np.array),  # too short
        st.lists(finite, min_size=3, max_size=5).map(np.array),  # too long
        st.lists(finite, min_size=4, max_size=4).map(lambda v: np.array(v).reshape(2, 2)),
        st.tuples(finite, non_finite).map(np.array),
        st.tuples(non_finite, finite),
    )


@SETTINGS
@given(action=bad_actions(), agent=st.sampled_from(["human", "robot"]))
def test_a_malformed_action_is_refused_and_the_state_is_left_alone(action, agent):
    env = payload_carry_v0.parallel_env(scenario=2)
    env.reset(seed=0)
    before = env.state().copy()
    with pytest.raises((TypeError, ValueError), match=f"actions\\[{agent}\\]"):
        env.step({agent: action})
    np.testing.assert_array_equal(env.state(), before)


@SETTINGS
@given(human=st.tuples(finite, finite), robot=st.tuples(finite, finite), steps=st.integers(1, 5))
def test_finite_actions_of_any_size_keep_the_state_within_its_limits(human, robot, steps):
    """Oversized actions are projected onto the unit disc: accelerations stay within a_max, speeds within v_max."""
    config = TaskConfig(terminate_on_collision=False, terminate_on_drop=False)
    env = payload_carry_v0.parallel_env(scenario=None, config=config)
    env.reset(seed=1)
    for _ in range(steps):
        env.step({"human": np.array(human), "robot": list(robot)})
    core = env.core
    a = np.linalg.norm(core.accelerations[: core.t], axis=-1)
    v = np.linalg.norm(core.velocities[: core.t + 1], axis=-1)
    assert np.all(np.isfinite(core.positions[: core.t + 1])) and np.all(np.isfinite(env.state()))
    assert np.all(a <= config.a_max_array + 1e-9) and np.all(v <= config.v_max_array + 1e-9)


def test_a_misspelled_agent_or_a_non_dict_is_refused():
    env = payload_carry_v0.parallel_env(scenario=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown agents \['Robot'\]"):
        env.step({"Robot": np.zeros(2)})
    with pytest.raises(TypeError, match="dict"):
        env.step([np.zeros(2), np.zeros(2)])


def test_strings_are_not_actions():
    env = gym.make(ENV_ID, scenario=2, human="goal_seeking")
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"actions\[robot\]"):
        env.step("12")


def test_the_gymnasium_env_refuses_to_step_a_finished_episode():
    env = gym.make(ENV_ID, scenario=2, human="goal_seeking", max_cycles=3).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))  # before the first reset
    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
    assert terminated or truncated
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))
    env.reset(seed=1)
    env.step(np.zeros(2, dtype=np.float32))  # a new episode steps again


@pytest.mark.parametrize("make", [payload_carry_v0.parallel_env, lambda **kw: gym.make(ENV_ID, **kw).unwrapped])
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"alpha": None}, TypeError, "alpha must be a weight"),
        ({"alpha": "0.1"}, TypeError, "alpha"),
        ({"alpha": 1.5}, ValueError, r"alpha must be in \(0.0, 1.0\)"),
        ({"alpha": (0.4, 0.2)}, ValueError, "low <= high"),
        ({"alpha": (0.1, 0.2, 0.3)}, TypeError, "range"),
        ({"beta": math.nan}, ValueError, "beta must be a finite number"),
        ({"scenario": 7}, ValueError, "number must be in"),
        ({"scenario": "2"}, ValueError, "scenario must be"),
        ({"config": "default"}, ValueError, "config must be a TaskConfig"),
        ({"max_cycles": 0}, ValueError, r"max_cycles must be an integer in \[1, inf\)"),
        ({"render_mode": "video"}, ValueError, "render_mode must be one of"),
    ],
)
def test_bad_constructor_arguments_fail_at_construction(make, kwargs, error, match):
    with pytest.raises(error, match=match):
        make(**kwargs)


def test_unknown_or_bad_reset_options_are_refused():
    env = payload_carry_v0.parallel_env()
    with pytest.raises(ValueError, match=r"unknown keys \['seed'\]"):
        env.reset(options={"seed": 3})
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(options=[("alpha", 0.1)])
    with pytest.raises(ValueError, match="alpha"):
        env.reset(options={"alpha": 0.0})


# ------------------------------------------------------------------------------------------------ scenarios
BASE = paper_scenario(2)


@SETTINGS
@given(
    shape=st.sampled_from([(3, 2), (2, 2), (1, 4), (3,), (2, 3, 3), (4, 1)]),
    fill=st.floats(0.1, 5.0),
)
def test_obstacles_of_the_wrong_shape_are_refused_not_reinterpreted(shape, fill):
    with pytest.raises(ValueError, match=r"obstacles must have shape \(M, 3\)"):
        Scenario(BASE.human_start, BASE.robot_start, BASE.human_target, 0.0, obstacles=np.full(shape, fill))


@SETTINGS
@given(
    field=st.sampled_from(["human_start", "robot_start", "human_target"]),
    value=st.one_of(
        st.text(min_size=1, max_size=3),
        st.lists(finite, min_size=5, max_size=6),
        st.lists(finite, min_size=1, max_size=1),
        st.just([[0.0, 1.0], [2.0, 3.0]]),
        st.lists(non_finite, min_size=4, max_size=4),
    ),
)
def test_malformed_scenario_vectors_are_refused(field, value):
    values = {"human_start": BASE.human_start, "robot_start": BASE.robot_start, "human_target": BASE.human_target}
    values[field] = value
    with pytest.raises((TypeError, ValueError), match=field):
        Scenario(**values, final_heading=0.0)


def test_non_finite_or_string_obstacles_and_headings_are_refused():
    with pytest.raises(ValueError, match="obstacles must be finite"):
        Scenario(BASE.human_start, BASE.robot_start, BASE.human_target, 0.0, obstacles=[[0.0, math.nan, 1.0]])
    with pytest.raises(TypeError, match="obstacles must hold numbers"):
        Scenario(BASE.human_start, BASE.robot_start, BASE.human_target, 0.0, obstacles=[["0", "4", "1"]])
    with pytest.raises(TypeError, match="final_heading"):
        Scenario(BASE.human_start, BASE.robot_start, BASE.human_target, "north")


# ------------------------------------------------------------------------------------------------ configs
NUMERIC_FIELDS = ["dt", "payload_length", "band_tolerance", "episode_length", "goal_tolerance", "workspace_bound"]


@SETTINGS
@given(
    field=st.sampled_from(NUMERIC_FIELDS),
    value=st.one_of(
        st.floats(max_value=0.0), non_finite, st.none(), st.text(max_size=3), st.booleans(), st.just([0.1])
    ),
)
def test_a_bad_config_value_names_its_field(field, value):
    with pytest.raises((TypeError, ValueError), match=field):
        TaskConfig(**{field: value})


def test_a_step_budget_above_the_cap_is_refused_at_construction():
    TaskConfig(episode_length=MAX_EPISODE_STEPS * 0.1)  # the cap itself is allowed
    with pytest.raises(ValueError, match=f"episode_length must be at most MAX_EPISODE_STEPS.*{MAX_EPISODE_STEPS}"):
        TaskConfig(episode_length=1e7)
    with pytest.raises(ValueError, match="episode_length"):
        TaskConfig(dt=1e-6)  # 10 s at 1 µs: 10⁷ steps


@pytest.mark.parametrize("field", ["v_max", "a_max"])
@pytest.mark.parametrize("value", ["1", None, (1.0, 2.0, 3.0), (1.0, -2.0), (math.nan, 1.0), ()])
def test_bad_limits_name_their_field(field, value):
    with pytest.raises((TypeError, ValueError), match=field):
        TaskConfig(**{field: value})
