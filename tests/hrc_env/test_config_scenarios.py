"""Task configuration and scenarios: values, derived quantities, feasibility and every bad input."""

import math

import numpy as np
import pytest

from hrc_env import (
    CostConfig,
    RewardConfig,
    Scenario,
    ScenarioSampler,
    TaskConfig,
    dynamics,
    paper_scenario,
    random_scenario,
)


def test_defaults_are_the_paper_parameters():
    cfg = TaskConfig()
    assert (cfg.dt, cfg.payload_length, cfg.band_tolerance) == (0.1, 3.0, 0.05)
    assert cfg.v_max == (1.5, 3.0) and cfg.a_max == (5.0, 25.0)
    assert cfg.episode_length == 10.0 and cfg.goal_tolerance == 0.05
    assert cfg.drop_distance == pytest.approx(0.5) and cfg.max_steps == 100
    assert TaskConfig(drop_threshold=0.2).drop_distance == 0.2
    assert TaskConfig(v_max=2.0).v_max == (2.0, 2.0)
    with pytest.raises(AttributeError):
        cfg.dt = 0.2  # frozen


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"payload_length": -1.0}, "payload_length"),
        ({"band_tolerance": 3.0}, "band_tolerance"),
        ({"band_tolerance": 0.0}, "band_tolerance"),
        ({"v_max": (1.5, -3.0)}, r"v_max\[robot\]"),
        ({"a_max": (0.0, 25.0)}, r"a_max\[human\]"),
        ({"a_max": (1.0, 2.0, 3.0)}, "a_max"),
        ({"episode_length": 0.05}, "episode_length"),
        ({"goal_tolerance": float("inf")}, "goal_tolerance"),
        ({"drop_threshold": 0.01}, "drop_threshold"),
        ({"max_obstacles": -1}, "max_obstacles"),
        ({"max_obstacles": 1.5}, "max_obstacles"),
        ({"workspace_bound": 0.0}, "workspace_bound"),
        ({"cost": "x"}, "cost"),
    ],
)
def test_bad_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TaskConfig(**kwargs)


@pytest.mark.parametrize(
    ("cls", "kwargs", "field"),
    [
        (CostConfig, {"lambda_a": 0.0}, "lambda_a"),
        (CostConfig, {"lambda_s": float("nan")}, "lambda_s"),
        (RewardConfig, {"band_penalty": -1.0}, "band_penalty"),
        (RewardConfig, {"collision_penalty": float("nan")}, "collision_penalty"),
    ],
)
def test_bad_weights_name_the_field(cls, kwargs, field):
    with pytest.raises(ValueError, match=field):
        cls(**kwargs)


def test_paper_scenarios_match_spec():
    for number in (1, 2, 3):
        s = paper_scenario(number)
        s.validate(TaskConfig())
        np.testing.assert_allclose(s.human_start, [-1.5, 6.5, 0, 0])
        np.testing.assert_allclose(s.robot_start, [-3.62132, 4.37868, 0, 0], atol=1e-5)  # paper: (-3.62, 4.38)
        np.testing.assert_allclose(s.targets(3.0), [[8.0, 2.0], [8.0, 5.0]], atol=1e-12)
        assert s.n_obstacles == (0 if number == 1 else 1)
    np.testing.assert_allclose(paper_scenario(2).obstacles, [[0.0, 4.0, 0.5]])
    with pytest.raises(ValueError, match="number"):
        paper_scenario(4)


def _scenario(**overrides):
    base = {
        "human_start": [0.0, 0.0, 0.0, 0.0],
        "robot_start": [3.0, 0.0, 0.0, 0.0],
        "human_target": [5.0, 5.0],
        "final_heading": 0.0,
        "obstacles": [[1.5, 3.0, 0.5]],
    }
    base.update(overrides)
    return Scenario(**base)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"human_start": [0.0, 0.0, 0.0]}, "human_start"),
        ({"robot_start": [np.nan, 0.0, 0.0, 0.0]}, "robot_start"),
        ({"human_target": [1.0]}, "human_target"),
        ({"final_heading": float("inf")}, "final_heading"),
        ({"obstacles": [[1.0, 1.0, -0.5]]}, "radius"),
    ],
)
def test_bad_scenario_values(overrides, field):
    with pytest.raises(ValueError, match=field):
        _scenario(**overrides)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"robot_start": [3.2, 0.0, 0.0, 0.0]}, "on the band"),
        ({"obstacles": [[1.5, 0.2, 0.5]]}, "start pose"),  # the start payload crosses the disc
        ({"obstacles": [[6.5, 5.0, 0.3]]}, "goal pose"),
        ({"human_start": [0.0, 0.0, 2.0, 0.0]}, "start speed"),
        ({"obstacles": [[9.0, 9.0, 0.1]] * 4}, "max_obstacles"),
        ({"human_target": [500.0, 0.0]}, "workspace_bound"),
    ],
)
def test_infeasible_scenarios_are_rejected(overrides, message):
    s = _scenario(**overrides)
    with pytest.raises(ValueError, match=message):
        s.validate(TaskConfig())


def test_random_scenarios_are_feasible_and_seeded():
    cfg = TaskConfig()
    sampler = ScenarioSampler(config=cfg)
    counts = set()
    for seed in range(300):
        s = random_scenario(np.random.default_rng(seed), sampler=sampler)
        s.validate(cfg)
        counts.add(s.n_obstacles)
        start = s.initial_state()
        assert dynamics.distance_error(start[0, :2], start[1, :2], 3.0) == pytest.approx(0.0, abs=1e-12)
        goal = s.targets(3.0)
        for x1, x2 in ((start[0, :2], start[1, :2]), (goal[0], goal[1])):
            for cx, cy, r in s.obstacles:
                assert dynamics.segment_clearance(x1, x2, np.array([cx, cy]), r) >= sampler.margin - 1e-12
        x_min, x_max, y_min, y_max = sampler.workspace
        for p in (start[0, :2], start[1, :2], goal[0], goal[1]):
            assert x_min <= p[0] <= x_max and y_min <= p[1] <= y_max
        travel = np.linalg.norm(goal[0] - start[0, :2])
        assert sampler.travel[0] - 1e-9 <= travel <= sampler.travel[1] + 1e-9
    assert counts == {0, 1, 2, 3}
    a = random_scenario(np.random.default_rng(7), n_obstacles=2)
    b = random_scenario(np.random.default_rng(7), n_obstacles=2)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    np.testing.assert_array_equal(a.robot_start, b.robot_start)
    assert a.final_heading == b.final_heading
    assert random_scenario(np.random.default_rng(8), n_obstacles=2).final_heading != a.final_heading


def test_sampler_validation():
    with pytest.raises(ValueError, match="n_obstacles"):
        ScenarioSampler(n_obstacles=5)
    with pytest.raises(ValueError, match="travel"):
        ScenarioSampler(travel=(5.0, 1.0))
    with pytest.raises(ValueError, match="n_obstacles"):
        random_scenario(np.random.default_rng(0), n_obstacles=9)


def test_robot_target_follows_heading():
    s = _scenario(final_heading=math.pi / 2, obstacles=[])
    np.testing.assert_allclose(s.targets(2.0)[1], [5.0, 7.0])


def test_max_count_caps_the_random_obstacle_count_and_the_default_is_unchanged():
    import numpy as np

    from hrc_env.sampling import sample_scenarios

    capped = ScenarioSampler(max_count=1)
    counts = [random_scenario(np.random.default_rng(s), sampler=capped).n_obstacles for s in range(40)]
    assert set(counts) == {0, 1}
    assert set(sample_scenarios(np.random.default_rng(0), 200, capped).n_obstacles) == {0, 1}
    assert ScenarioSampler().count_limit == 3
    with pytest.raises(ValueError, match="max_count"):
        ScenarioSampler(max_count=4)


def test_count_weights_set_the_obstacle_count_frequencies_in_both_samplers():
    from hrc_env.sampling import sample_scenarios

    weighted = ScenarioSampler(count_weights=(1.0, 0.0, 1.0, 2.0))
    np.testing.assert_allclose(weighted.count_probabilities(), [0.25, 0.0, 0.25, 0.5])
    counts = sample_scenarios(np.random.default_rng(0), 4000, weighted).n_obstacles
    np.testing.assert_allclose(np.bincount(counts, minlength=4) / 4000, [0.25, 0.0, 0.25, 0.5], atol=0.03)
    singles = [random_scenario(np.random.default_rng(s), sampler=weighted).n_obstacles for s in range(300)]
    assert 1 not in singles and 0.4 < np.mean(np.array(singles) == 3) < 0.6
    # a shorter tuple gives the missing counts weight 0; max_count renormalises over the counts it allows
    np.testing.assert_allclose(ScenarioSampler(count_weights=(1.0, 3.0)).count_probabilities(), [0.25, 0.75, 0, 0])
    np.testing.assert_allclose(ScenarioSampler(max_count=2, count_weights=(1, 1, 2, 9)).count_probabilities(),
                               [0.25, 0.25, 0.5])  # fmt: skip


def test_without_count_weights_the_counts_keep_their_stream():
    from hrc_env.sampling import sample_scenarios

    rng = np.random.default_rng(5)
    expected = rng.integers(0, 4, 64)
    np.testing.assert_array_equal(sample_scenarios(np.random.default_rng(5), 64).n_obstacles, expected)
    assert random_scenario(np.random.default_rng(5)).n_obstacles == int(np.random.default_rng(5).integers(0, 4))
    np.testing.assert_allclose(ScenarioSampler().count_probabilities(), [0.25] * 4)


@pytest.mark.parametrize(
    ("weights", "match"),
    [((1.0,) * 5, "1 to max_obstacles"), ((), "1 to max_obstacles"), ((1.0, -1.0), r"\[0, inf\)"),
     ((1.0, math.nan), r"\[0, inf\)"), ((0.0, 0.0, 0.0, 0.0), "must not all be 0")],
)  # fmt: skip
def test_count_weights_validation_names_the_field(weights, match):
    with pytest.raises(ValueError, match=f"count_weights.*{match}|{match}.*count_weights"):
        ScenarioSampler(count_weights=weights)
    with pytest.raises(ValueError, match="count_limit=1"):
        ScenarioSampler(max_count=1, count_weights=(0.0, 0.0, 1.0))


def _signed_turn(start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    return (np.asarray(goal) - np.asarray(start) + math.pi) % (2 * math.pi) - math.pi


def test_heading_change_bounds_the_payload_turn_in_both_samplers_and_draws_both_signs():
    from hrc_env.sampling import sample_scenarios

    approach = ScenarioSampler(travel=(0.01, 0.2), heading_change=(0.02, 0.12))
    singles = [random_scenario(np.random.default_rng(s), sampler=approach) for s in range(80)]
    start = [math.atan2(*(s.robot_start[:2] - s.human_start[:2])[::-1]) for s in singles]
    batch = sample_scenarios(np.random.default_rng(0), 800, approach)
    offset = batch.x0[:, 1, :2] - batch.x0[:, 0, :2]
    for turn in (_signed_turn(start, [s.final_heading for s in singles]),
                 _signed_turn(np.arctan2(offset[:, 1], offset[:, 0]), batch.final_heading)):  # fmt: skip
        assert np.all((np.abs(turn) >= 0.02 - 1e-9) & (np.abs(turn) <= 0.12 + 1e-9))
        assert 0.35 < np.mean(turn > 0) < 0.65
    gap = np.linalg.norm(batch.targets[:, 1] - batch.x0[:, 1, :2], axis=1)
    assert gap.max() <= 0.2 + 3.0 * 0.12 and np.median(gap) > 0.1  # the robot starts decimetres from its target
    free = sample_scenarios(np.random.default_rng(0), 800, ScenarioSampler())
    offset = free.x0[:, 1, :2] - free.x0[:, 0, :2]
    assert np.abs(_signed_turn(np.arctan2(offset[:, 1], offset[:, 0]), free.final_heading)).max() > 3.0


def test_without_heading_change_the_goal_heading_is_the_uniform_draw():
    draws = np.random.default_rng(1).uniform(-math.pi, math.pi, 50)
    assert ScenarioSampler().goal_heading(0.7, draws) is draws  # the default distribution's stream is unchanged
    turned = ScenarioSampler(heading_change=(0.5, 0.5)).goal_heading(0.7, draws)
    np.testing.assert_allclose(np.abs(turned - 0.7), 0.5)


@pytest.mark.parametrize("bad", [(0.2, 0.1), (-0.1, 0.1), (1.0, 4.0)])
def test_heading_change_validation_names_the_field(bad):
    with pytest.raises(ValueError, match=r"heading_change must satisfy 0 <= min <= max <= pi"):
        ScenarioSampler(heading_change=bad)
