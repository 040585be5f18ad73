"""The safety filter: its QP solver, its gradient, its next-step guarantee in the real env core, bad input."""

import math

import numpy as np
import pytest

from experts.safety import (
    INFEASIBLE,
    PASSED,
    PROJECTED,
    SafetyFilter,
    SafetyFilterConfig,
    segment_distance_and_gradient,
    solve_qp2,
)
from hrc_env import dynamics
from hrc_env.config import TaskConfig
from hrc_env.envs.core import PayloadCore
from hrc_env.scenarios import Scenario

CONFIG = TaskConfig()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("margin", -0.1),
        ("margin", 2.0),
        ("horizon", 0),
        ("horizon", 1.5),
        ("band_fraction", 1.5),
        ("agent", 2),
        ("tolerance", -0.01),
        ("tolerance", float("nan")),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SafetyFilterConfig(**{field: value})


def test_default_margin_covers_the_humans_one_step_deviation():
    # The docstring's 0.025 m and the default margin's reason.
    deviation = 0.5 * CONFIG.a_max[0] * CONFIG.dt**2
    assert deviation == pytest.approx(0.025)
    assert SafetyFilterConfig().margin > deviation


def test_gradient_matches_finite_differences_of_the_shared_model():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        q, p, o = rng.normal(size=2) * 2, rng.normal(size=2) * 2, rng.normal(size=2) * 2
        distance, gx, gy = segment_distance_and_gradient(*q, *p, *o)
        assert distance == pytest.approx(float(dynamics.segment_point_distance(q, p, o)), abs=1e-12)
        if distance < 1e-3:
            continue
        h = 1e-6
        fd = [
            (dynamics.segment_point_distance(q, p + h * e, o) - dynamics.segment_point_distance(q, p - h * e, o))
            / (2 * h)
            for e in np.eye(2)
        ]
        np.testing.assert_allclose([gx, gy], fd, atol=1e-5)
        checked += 1
    assert checked > 150


def _grid_optimum(u, rows, n=801):
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    ok = x * x + y * y <= 1.0
    for gx, gy, b in rows:
        ok &= gx * x + gy * y >= b
    if not ok.any():
        return None
    d2 = (x - u[0]) ** 2 + (y - u[1]) ** 2
    return float(np.sqrt(d2[ok].min()))


def test_qp2_is_exact_against_a_dense_grid():
    rng = np.random.default_rng(1)
    statuses = {PASSED: 0, PROJECTED: 0, INFEASIBLE: 0}
    for _ in range(150):
        u = rng.uniform(-1.2, 1.2, size=2)
        rows = [(*rng.normal(size=2), rng.uniform(-0.8, 0.8)) for _ in range(rng.integers(1, 5))]
        x, y, status = solve_qp2(float(u[0]), float(u[1]), rows)
        statuses[status] += 1
        assert x * x + y * y <= 1 + 1e-9  # always inside the disc
        grid = _grid_optimum(u, rows)
        if status == INFEASIBLE:
            # the grid may find a sliver the exact solver calls empty only within the grid's resolution
            assert grid is None or all(gx * x + gy * y >= b - 5e-3 for gx, gy, b in rows)
            continue
        assert all(gx * x + gy * y >= b - 1e-9 for gx, gy, b in rows)  # feasible
        distance = math.hypot(x - u[0], y - u[1])
        if status == PASSED:
            assert (x, y) == (u[0], u[1])
        assert grid is not None
        assert distance <= grid + 1e-9  # no grid point is nearer: optimal
        assert distance >= grid - 2 * 2.0 / 800  # and the grid finds a point about as near
    assert min(statuses.values()) > 5, statuses  # every branch was exercised


def test_qp2_reports_infeasible_rows_and_stays_in_the_disc():
    x, y, status = solve_qp2(0.2, 0.0, [(1.0, 0.0, 0.5), (-1.0, 0.0, 0.5)])
    assert status == INFEASIBLE
    assert x * x + y * y <= 1 + 1e-12
    x, y, status = solve_qp2(0.0, 0.0, [(1.0, 0.0, 2.0)])  # only reachable outside the disc
    assert status == INFEASIBLE and (x, y) == pytest.approx((1.0, 0.0))


def _near_obstacle_scenario(rng):
    """A random state whose payload passes 0.03–0.2 m from an obstacle nearer its robot end, both moving."""
    d = CONFIG.payload_length
    heading = rng.uniform(0, 2 * np.pi)
    human = rng.uniform(-2, 2, size=2)
    robot = human + d * np.array([np.cos(heading), np.sin(heading)]) * (1 + rng.uniform(-0.01, 0.01))
    c = rng.uniform(0.0, 0.6)
    point = c * human + (1 - c) * robot
    normal = np.array([-np.sin(heading), np.cos(heading)]) * rng.choice([-1, 1])
    radius = rng.uniform(0.3, 0.8)
    centre = point + normal * (radius + rng.uniform(0.03, 0.2))
    speed_h = rng.uniform(0, CONFIG.v_max[0]) * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
    speed_r = rng.uniform(0, CONFIG.v_max[1]) * np.array([np.cos(b := rng.uniform(0, 2 * np.pi)), np.sin(b)])
    scenario = Scenario(
        human_start=np.r_[human, speed_h],
        robot_start=np.r_[robot, speed_r],
        human_target=human + 5.0,
        final_heading=heading,
        obstacles=[[*centre, radius]],
    )
    return scenario, normal


@pytest.mark.parametrize("horizon", [1, 2])
def test_filtered_step_never_collides_whatever_the_human_does(horizon):
    """The module's guarantee, checked in the env's own core with worst-case-ish human actions."""
    rng = np.random.default_rng(2 + horizon)
    core = PayloadCore(CONFIG)
    shield = SafetyFilter(None, SafetyFilterConfig(horizon=horizon, band_fraction=0.0), CONFIG)
    human_actions = [np.array([math.cos(t), math.sin(t)]) for t in np.linspace(0, 2 * np.pi, 16, endpoint=False)]
    human_actions.append(np.zeros(2))
    unfiltered_collisions = projected = guaranteed = 0
    for _ in range(150):
        scenario, normal = _near_obstacle_scenario(rng)
        core.reset(scenario, 0.05, 0.05)
        obs = core.observations()[1]
        # a proposal that pushes the payload at the obstacle: what an imitator near the boundary gets wrong
        proposal = normal * rng.uniform(0.3, 1.0)
        action = shield.filter(obs, proposal)
        status = shield.last_status
        projected += status == PROJECTED
        for human in human_actions:
            core.reset(scenario, 0.05, 0.05)
            core.step(human, proposal)
            unfiltered_collisions += core.collision
            if status == INFEASIBLE:
                continue
            core.reset(scenario, 0.05, 0.05)
            core.step(human, action)
            assert not core.collision, (scenario, action, human)
            assert core.min_clearance >= shield.config.margin - 0.5 * CONFIG.a_max[0] * CONFIG.dt**2 - 1e-6
            guaranteed += 1
    assert unfiltered_collisions > 100  # the proposals do collide: the test can fail
    assert projected > 25 and guaranteed > 1000


def test_band_row_keeps_the_payload_length():
    core = PayloadCore(CONFIG)
    scenario = Scenario(
        human_start=[0.0, 0.0, 0.0, 0.0],
        robot_start=[CONFIG.payload_length, 0.0, 0.0, 0.0],
        human_target=[5.0, 0.0],
        final_heading=0.0,
    )
    core.reset(scenario, 0.05, 0.05)
    obs = core.observations()[1]
    shield = SafetyFilter(None, SafetyFilterConfig(band_fraction=0.1), CONFIG)
    bound = 0.1 * CONFIG.drop_distance
    # Full acceleration away from the human would stretch the payload by 0.125 m > bound in one step.
    assert 0.5 * CONFIG.a_max[1] * CONFIG.dt**2 > bound
    action = shield.filter(obs, np.array([1.0, 0.0]))
    assert shield.last_status == PROJECTED
    core.step(np.zeros(2), action)
    assert abs(core.distance_error) <= bound + 1e-9
    # Far from obstacles and inside the band, an action passes untouched.
    core.reset(scenario, 0.05, 0.05)
    same = shield.filter(core.observations()[1], np.array([0.0, 0.3]))
    assert shield.last_status == PASSED and same.tolist() == [0.0, 0.3]


def test_wrapper_counts_and_rejects_bad_input():
    class Constant:
        def __init__(self):
            self.meta = {"name": "constant"}
            self.resets = 0

        def act(self, obs):
            return np.array([0.0, 1.0])

        def reset(self):
            self.resets += 1

    inner = Constant()
    shield = SafetyFilter(inner, task=CONFIG)
    assert shield.meta["name"] == "constant" and shield.meta["safety_filter"]["margin"] == 0.03
    core = PayloadCore(CONFIG)
    core.reset(
        Scenario([0.0, 0.0, 0, 0], [CONFIG.payload_length, 0.0, 0, 0], [5.0, 0.0], 0.0, [[1.5, 0.75, 0.5]]), 0.1, 0.1
    )
    action = shield.act(core.observations()[1])
    assert shield.stats.steps == 1 and shield.stats.projected + shield.stats.infeasible == 1
    assert action[1] < 1.0
    shield.reset()
    assert shield.stats.steps == 0 and shield.stats.total["steps"] == 1 and inner.resets == 1
    with pytest.raises(ValueError, match="obs must have"):
        shield.filter(np.zeros(5), np.zeros(2))
    with pytest.raises(ValueError, match="wrapped controller"):
        SafetyFilter(None, task=CONFIG).act(core.observations()[1])


def _swing_into_obstacle(env):
    """A reckless robot swings the payload around the human into an obstacle; collision flag and statuses."""
    scenario = Scenario([0, 0, 0, 0], [CONFIG.payload_length, 0, 0, 0], [-1, 0], 0.0, [[1.6, 1.4, 0.3]])
    obs, _ = env.reset(seed=0, options={"scenario": scenario})
    statuses, collided, clearance = [], False, np.inf
    for _ in range(100):
        rel = -obs[4:6]  # the robot relative to the human
        distance = np.linalg.norm(rel)
        radial = rel / distance
        tangent = np.array([-radial[1], radial[0]])
        u = 0.6 * tangent + (-2.0 * (distance - CONFIG.payload_length) + 0.2 * (radial @ obs[6:8])) * radial
        obs, _, terminated, truncated, info = env.step(u.astype(np.float32))
        statuses.append(info.get("safety_filter"))
        collided = collided or bool(info["collision"])
        clearance = min(clearance, info["min_clearance"])
        if terminated or truncated:
            break
    return collided, statuses, clearance


def test_gym_wrapper_keeps_a_reckless_robot_out_of_the_obstacle():
    import gymnasium as gym

    from experts.safety import SafetyFilterWrapper
    from hrc_env import ENV_ID

    collided, _, _ = _swing_into_obstacle(gym.make(ENV_ID, human="goal_seeking"))
    assert collided  # the test can fail: unfiltered, this robot hits the obstacle within a few steps
    env = SafetyFilterWrapper(gym.make(ENV_ID, human="goal_seeking"))
    collided, statuses, clearance = _swing_into_obstacle(env)
    # held off for the whole episode (the robot tunnels through in one step at full speed without the
    # re-linearisation on the current side), at the filter's margin less the human's one-step deviation
    assert not collided and len(statuses) == 100 and statuses.count(PROJECTED) > 20
    assert clearance >= SafetyFilterConfig().margin - 0.5 * CONFIG.a_max[0] * CONFIG.dt**2
    with pytest.raises(ValueError, match="agent"):
        SafetyFilterWrapper(gym.make(ENV_ID), SafetyFilterConfig(agent=0))
    with pytest.raises(RuntimeError, match="reset"):
        SafetyFilterWrapper(gym.make(ENV_ID)).step(np.zeros(2, dtype=np.float32))


def test_qp2_infeasible_tolerance_keeps_the_proposal_where_acting_gains_nothing():
    """A row the agent barely moves (an obstacle at the partner's end) must not make it slam."""
    rows = [(1e-4, 0.0, 0.003)]  # violated at any action of the disc; a full action gains 0.1 mm
    x, y, status = solve_qp2(0.1, 0.2, rows)
    assert status == INFEASIBLE and (x, y) == pytest.approx((1.0, 0.0))  # tolerance 0: the least violation
    x, y, status = solve_qp2(0.1, 0.2, rows, tolerance=0.005)
    assert status == INFEASIBLE and (x, y) == pytest.approx((0.1, 0.2))  # the proposal itself
    x, y, status = solve_qp2(0.0, 0.0, [(1.0, 0.0, 2.0)], tolerance=0.005)  # real authority: it still acts
    assert status == INFEASIBLE and (x, y) == pytest.approx((0.995, 0.0))

    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(300):
        u = rng.uniform(-1.0, 1.0, size=2)
        rows = [(*rng.normal(size=2), rng.uniform(0.3, 1.5)) for _ in range(rng.integers(2, 5))]
        x0, y0, status = solve_qp2(float(u[0]), float(u[1]), rows)
        if status != INFEASIBLE:
            continue
        checked += 1
        least = min(gx * x0 + gy * y0 - b for gx, gy, b in rows)
        x, y, status = solve_qp2(float(u[0]), float(u[1]), rows, tolerance=0.05)
        assert status == INFEASIBLE and x * x + y * y <= 1 + 1e-9
        assert min(gx * x + gy * y - b for gx, gy, b in rows) >= least - 0.05 - 1e-9  # within the tolerance
        assert math.hypot(x - u[0], y - u[1]) <= math.hypot(x0 - u[0], y0 - u[1]) + 1e-9  # and no farther
    assert checked > 50
    settings = SafetyFilterConfig(tolerance=0.01)  # evaluation stores rebuild the filter from to_dict()
    assert SafetyFilterConfig(**settings.to_dict()) == settings
