import numpy as np
import pytest

from tamp.motion.timing import densify, time_optimal

V = np.array([2.09, 2.09, 3.14, 3.14, 3.14, 3.14])
A = np.array([4.0, 4.0, 6.0, 8.0, 8.0, 8.0])


def test_toppra_output_respects_the_limits():
    rng = np.random.default_rng(0)
    for n in (2, 4, 12):
        wp = np.cumsum(rng.normal(0.0, 0.4, (n, 6)), axis=0)
        timed = time_optimal(densify(wp), V, A)
        ts = np.linspace(0.0, timed.duration, 20001)
        assert (np.abs(timed.qd(ts)) / V).max() <= 1.0
        assert (np.abs(timed.qdd(ts)) / A).max() <= 1.02
        # rest to rest, through the waypoints' ends
        np.testing.assert_allclose(timed.q([0.0, timed.duration]), wp[[0, -1]], atol=1e-9)
        np.testing.assert_allclose(timed.qd([0.0, timed.duration]), 0.0, atol=1e-6)


def test_timing_is_near_the_bang_bang_bound_for_one_joint():
    # one joint moving 2 rad with v 2.09, a 4: the optimum is a trapezoid of 2/2.09 + 2.09/4 s
    wp = np.zeros((2, 6))
    wp[1, 0] = 2.0
    timed = time_optimal(wp, V, A)
    optimum = 2.0 / 2.09 + 2.09 / 4.0
    assert optimum <= timed.duration <= 1.03 * optimum


def test_a_straight_line_is_timed_in_closed_form_at_least_as_fast_as_toppra():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, b = rng.uniform(-3.0, 3.0, (2, 6))
        if rng.random() < 0.3:
            b = a + rng.uniform(-0.05, 0.05, 6)  # short: a triangle
        line = np.stack([a, b])
        exact = time_optimal(densify(line), V, A)  # densified waypoints stay on the line
        toppra_law = time_optimal(line, V, A, gridpoints=16)
        assert exact.duration <= toppra_law.duration * 1.0001
        ts = np.linspace(0.0, exact.duration, 5001)
        v_ratio, a_ratio = (np.abs(exact.qd(ts)) / V).max(), (np.abs(exact.qdd(ts)) / A).max()
        assert v_ratio <= 0.995 + 1e-9 and a_ratio <= 0.995 + 1e-9
        assert max(v_ratio, a_ratio) > 0.99  # one limit is met: nothing slower than needed
        np.testing.assert_allclose(exact.q([0.0, exact.duration]), line, atol=1e-12)
        np.testing.assert_allclose(exact.qd([0.0, exact.duration]), 0.0, atol=1e-12)
        # on the line at every time
        q = exact.q(ts)
        off = (q - a) - np.outer((q - a) @ (b - a) / np.dot(b - a, b - a), b - a)
        assert np.abs(off).max() < 1e-12


def test_the_spline_is_toppras_not_a_knot_spline():
    import toppra

    from tamp.motion.timing import Spline

    rng = np.random.default_rng(4)
    for n in (2, 3, 4, 5, 9, 40):
        ss = np.r_[0.0, np.sort(rng.uniform(0.0, 1.0, n - 2)), 1.0]
        wp = rng.normal(0.0, 1.0, (n, 6))
        mine, scipys = Spline(ss, wp), toppra.SplineInterpolator(ss, wp)
        s = np.r_[np.linspace(0.0, 1.0, 301), ss]
        for order in (0, 1, 2):
            np.testing.assert_allclose(mine(s, order), scipys(s, order), atol=1e-8 * max(1.0, np.abs(scipys(s, order)).max()))
        np.testing.assert_allclose(mine(ss), wp, atol=1e-12)
        assert mine(0.5).shape == (6,)
    with pytest.raises(ValueError, match="increasing"):
        Spline(np.array([0.0, 0.5, 0.5, 1.0]), rng.normal(0.0, 1.0, (4, 6)))


def test_the_compiled_limit_peaks_match_the_evaluated_trajectory():
    wp = np.cumsum(np.random.default_rng(5).normal(0.0, 0.4, (5, 6)), axis=0)
    for timed in (time_optimal(densify(wp), V, A), time_optimal(wp[:2], V, A)):  # toppra; the closed-form line
        ts = timed.grid(1e-3)
        q, qd, qdd = timed.q(ts), timed.qd(ts), timed.qdd(ts)
        speed, accel, inside = timed.limits(V, A, q.min(axis=0), q.max(axis=0), 1e-3)
        assert speed == pytest.approx(np.max(np.abs(qd) / V), rel=1e-9)
        assert accel == pytest.approx(np.max(np.abs(qdd) / A), rel=1e-9)
        assert inside and 0.99 < max(speed, accel) <= 1.0
        lower = q.min(axis=0)
        lower[2] += 1e-6  # a joint that passes 1 micro-radian below its bound
        assert not timed.limits(V, A, lower, q.max(axis=0), 1e-3)[2]


def test_the_toppra_grid_holds_every_waypoint_and_points_between():
    from tamp.motion.timing import knot_grid

    ss = np.array([0.0, 0.1, 0.15, 0.6, 1.0])
    grid = knot_grid(ss, per_interval=2, at_least=0)
    np.testing.assert_allclose(grid, [0.0, 0.05, 0.1, 0.125, 0.15, 0.375, 0.6, 0.8, 1.0])
    assert len(knot_grid(np.array([0.0, 0.4, 1.0]))) >= 8  # a short path gets uniform points too


def test_a_curved_path_is_scaled_once_to_its_peaks():
    # many waypoints on a curve: the spline's curvature peaks at the knots, which the grid holds
    s = np.linspace(0.0, 1.0, 25)[:, None]
    wp = np.hstack([np.sin(3 * s), np.cos(2 * s), s ** 2, -s, 0.5 * s, np.sin(s)])
    timed = time_optimal(wp, V, A)
    ts = np.linspace(0.0, timed.duration, 40001)
    v_ratio, a_ratio = (np.abs(timed.qd(ts)) / V).max(), (np.abs(timed.qdd(ts)) / A).max()
    assert max(v_ratio, a_ratio) <= 1.0
    assert max(v_ratio, a_ratio) > 0.98  # and no slower than a limit needs


def test_the_lean_passes_give_toppras_parameterization():
    import toppra.algorithm as algo

    from tamp.motion.timing import Spline, _constraints, knot_grid, rest_to_rest_speeds

    rng = np.random.default_rng(6)
    for n in (4, 7, 15, 30):
        wp = np.cumsum(rng.normal(0.0, 0.3, (n, 6)), axis=0)
        chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))]
        ss = chord / chord[-1]
        path, grid = Spline(ss, wp), knot_grid(ss)
        _, expected, _ = algo.TOPPRA(_constraints(V, A), path, gridpoints=grid).compute_parameterization(0.0, 0.0)
        sd = rest_to_rest_speeds(algo.TOPPRA(_constraints(V, A), path, gridpoints=grid))
        np.testing.assert_allclose(sd, expected, rtol=0.0, atol=1e-12)
        assert sd[0] == sd[-1] == 0.0 and np.all(sd[1:-1] > 0.0)
    # acceleration bounds that exclude zero on one joint: no stage is controllable, and both fail
    import toppra.constraint as constraint

    bounds = np.stack([-A, A], axis=1)
    bounds[2] = (0.5, 6.0)
    infeasible = [constraint.JointVelocityConstraint(np.stack([-V, V], axis=1)),
                  constraint.JointAccelerationConstraint(bounds)]
    instance = algo.TOPPRA(infeasible, path, gridpoints=grid)
    assert instance.compute_parameterization(0.0, 0.0)[1] is None
    assert rest_to_rest_speeds(algo.TOPPRA(infeasible, path, gridpoints=grid)) is None
