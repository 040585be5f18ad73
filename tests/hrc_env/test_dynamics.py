"""The one model: closed forms, geometry cases, and numpy/CasADi/float agreement."""

import math

import casadi as ca
import numpy as np
import pytest

from hrc_env import dynamics


def test_step_matches_closed_form_over_many_steps():
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=2), rng.normal(size=2)
    a = rng.normal(size=2)  # constant input: x(t) = x0 + v0 t + a t²/2 exactly
    dt, steps = 0.1, 37
    xk, vk = x.copy(), v.copy()
    for _ in range(steps):
        xk, vk = dynamics.step(xk, vk, a, dt)
    t = steps * dt
    np.testing.assert_allclose(xk, x + v * t + 0.5 * a * t * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vk, v + a * t, rtol=0, atol=1e-12)


def test_step_is_exact_zero_order_hold_of_one_step():
    x, v, a = np.array([1.0, -2.0]), np.array([0.5, 0.25]), np.array([-3.0, 4.0])
    xn, vn = dynamics.step(x, v, a, 0.2)
    np.testing.assert_allclose(xn, [1.0 + 0.1 - 0.06, -2.0 + 0.05 + 0.08])
    np.testing.assert_allclose(vn, [0.5 - 0.6, 0.25 + 0.8])


@pytest.mark.parametrize(
    ("x1", "x2", "centre", "expected"),
    [
        ((0.0, 0.0), (4.0, 0.0), (2.0, 1.0), 1.0),  # interior closest point, perpendicular foot
        ((0.0, 0.0), (4.0, 0.0), (2.0, 0.5), 0.5),  # tangent to a disc of radius 0.5
        ((0.0, 0.0), (4.0, 0.0), (-3.0, 4.0), 5.0),  # beyond the x1 end: endpoint distance
        ((0.0, 0.0), (4.0, 0.0), (7.0, -4.0), 5.0),  # beyond the x2 end
        ((0.0, 0.0), (4.0, 0.0), (1.0, 0.0), 0.0),  # centre on the segment (inside)
        ((0.0, 0.0), (4.0, 0.0), (6.0, 0.0), 2.0),  # collinear beyond an end ("parallel" case)
        ((1.0, 1.0), (1.0, 1.0), (4.0, 5.0), 5.0),  # degenerate segment: a point
    ],
)
def test_segment_point_distance_cases(x1, x2, centre, expected):
    got = dynamics.segment_point_distance(np.array(x1), np.array(x2), np.array(centre))
    assert got == pytest.approx(expected, abs=1e-12)
    assert dynamics.segment_point_distance(x1, x2, centre) == pytest.approx(expected, abs=1e-12)


def test_segment_clearance_signs():
    x1, x2 = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    assert dynamics.segment_clearance(x1, x2, np.array([2.0, 0.5]), 0.5) == pytest.approx(0.0, abs=1e-12)
    assert dynamics.segment_clearance(x1, x2, np.array([2.0, 0.4]), 0.5) < 0  # penetrates
    assert dynamics.segment_clearance(x1, x2, np.array([2.0, 0.6]), 0.5) > 0
    # The ends are clear but the middle is not: sampled ends alone would miss this collision.
    assert dynamics.segment_clearance(x1, x2, np.array([2.0, 0.0]), 1.0) < 0
    ends = dynamics.sampled_clearance(x1, x2, np.array([2.0, 0.0]), 1.0, 1)
    assert np.all(ends > 0)


def test_sampled_clearance_matches_definition_and_converges_to_exact():
    rng = np.random.default_rng(1)
    for _ in range(20):
        x1, x2, centre = rng.normal(size=(3, 2)) * 3
        radius = abs(rng.normal()) + 0.1
        n = 10
        g = dynamics.sampled_clearance(x1, x2, centre, radius, n)
        c = np.linspace(0, 1, n + 1)
        points = c[:, None] * x1 + (1 - c[:, None]) * x2
        np.testing.assert_allclose(g, ((points - centre) ** 2).sum(axis=1) - radius**2, atol=1e-12)
        fine = dynamics.sampled_clearance(x1, x2, centre, radius, 20000)
        exact = dynamics.segment_point_distance(x1, x2, centre)
        assert math.sqrt(fine.min() + radius**2) == pytest.approx(exact, abs=1e-3)


def test_band_constraints_and_violation():
    d, eps = 3.0, 0.05
    x1 = np.array([0.0, 0.0])
    for r, inside in ((3.0, True), (3.04, True), (2.96, True), (3.2, False), (2.5, False)):
        x2 = np.array([r, 0.0])
        lower, upper = dynamics.band_constraints(x1, x2, 0.0, d, eps)
        assert (lower >= 0 and upper >= 0) == inside
        s = dynamics.band_violation(x1, x2, d, eps)
        assert (s == 0) == inside
        lower, upper = dynamics.band_constraints(x1, x2, s, d, eps)
        assert min(lower, upper) >= -1e-12  # the least slack satisfies both
    assert dynamics.distance_error(x1, np.array([3.2, 0.0]), d) == pytest.approx(0.2)


def test_limits_and_projection():
    assert dynamics.speed_constraint(np.array([3.0, 4.0]), 5.0) == pytest.approx(0.0)
    assert dynamics.acceleration_constraint(np.array([3.0, 4.0]), 4.0) < 0
    u = dynamics.project_to_disc(np.array([[3.0, 4.0], [0.3, 0.4]]))
    np.testing.assert_allclose(u, [[0.6, 0.8], [0.3, 0.4]])


def _eval_casadi(fn, *args):
    symbols = [ca.SX.sym(f"a{i}", *((2, 1) if np.ndim(a) else (1, 1))) for i, a in enumerate(args)]
    expr = fn(*symbols)
    if isinstance(expr, tuple):
        expr = ca.vertcat(*expr)
    f = ca.Function("f", symbols, [expr])
    return np.array(f(*[np.reshape(a, (-1, 1)) if np.ndim(a) else a for a in args])).ravel()


def test_numpy_float_and_casadi_evaluations_agree():
    rng = np.random.default_rng(2)
    d, eps, n = 3.0, 0.05, 10
    for _ in range(25):
        x1, x2, v, a, centre = rng.normal(size=(5, 2)) * 2
        s, r = abs(rng.normal()), abs(rng.normal()) + 0.2
        cases = [
            (lambda x, w, b: dynamics.step(x, w, b, 0.1), (x1, v, a)),
            (lambda p, q, z: dynamics.band_constraints(p, q, z, d, eps), (x1, x2, s)),
            (lambda p, q, c, rr: dynamics.sampled_clearance(p, q, c, rr, n), (x1, x2, centre, r)),
            (dynamics.segment_point_distance, (x1, x2, centre)),
            (lambda p, q: dynamics.distance_error(p, q, d), (x1, x2)),
            (lambda w: dynamics.speed_constraint(w, 1.5), (v,)),
            (dynamics.tracking_cost, (x1, centre)),
        ]
        for fn, args in cases:
            ref = fn(*args)
            ref = np.concatenate([np.ravel(v_) for v_ in ref]) if isinstance(ref, tuple) else np.ravel(ref)
            np.testing.assert_allclose(_eval_casadi(fn, *args), ref, rtol=1e-12, atol=1e-12)
            if fn is cases[0][0]:  # the float path of step works per component (the env's use)
                flt = np.array([fn(*[float(x[i]) for x in args]) for i in (0, 1)]).T
            else:
                flt = fn(*[tuple(float(c) for c in x) if np.ndim(x) else float(x) for x in args])
            flt = np.concatenate([np.ravel(v_) for v_ in flt]) if isinstance(flt, tuple) else np.ravel(flt)
            np.testing.assert_allclose(flt, ref, rtol=1e-12, atol=1e-12)


def test_segment_parameters_validation():
    np.testing.assert_allclose(dynamics.segment_parameters(4), [0, 0.25, 0.5, 0.75, 1])
    with pytest.raises(ValueError, match="segment_samples"):
        dynamics.segment_parameters(0)
