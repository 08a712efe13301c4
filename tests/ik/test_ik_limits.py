"""The velocity box: braking bound on the discrete grid, acceleration reach, velocity limits."""

import numpy as np
import pytest

from shared.ik import braking_velocity_bound, velocity_box
from shared.kinematics import ACCEL_LIMITS, JOINT_LIMITS, VELOCITY_LIMITS


def _overshoot(v: float, distance: float, a: float, h: float) -> float:
    """Travel beyond ``distance`` when moving at v for one step, then braking by a·h per step."""
    travelled = h * v
    while v > 0.0:
        v = max(v - a * h, 0.0)
        travelled += h * v
    return travelled - distance


@pytest.mark.parametrize("h", [0.005, 0.05, 0.2])
@pytest.mark.parametrize("distance", [1e-4, 0.01, 0.1, 0.5, 2.0])
def test_braking_bound_is_the_fastest_velocity_that_still_stops_in_time(h, distance):
    a = 5.0
    v = float(braking_velocity_bound(np.array([distance]), np.array([a]), h)[0])
    assert v > 0.0
    assert _overshoot(v, distance, a, h) <= 1e-12
    # A little faster and the joint overshoots: the bound is tight, not merely safe.
    assert _overshoot(v * (1 + 1e-6) + 1e-9, distance, a, h) > 0.0


def test_braking_bound_past_the_limit_points_back():
    v = braking_velocity_bound(np.array([-0.01, 0.0]), np.array([5.0, 5.0]), 0.05)
    np.testing.assert_allclose(v, [-0.2, 0.0])


def test_box_is_inside_velocity_limits_and_acceleration_reach():
    rng = np.random.default_rng(0)
    h = 0.05
    for _ in range(200):
        q = rng.uniform(-0.8, 0.8, 7) * JOINT_LIMITS
        qd = rng.uniform(-0.9, 0.9, 7) * VELOCITY_LIMITS
        box = velocity_box(q, qd, h, JOINT_LIMITS, VELOCITY_LIMITS, ACCEL_LIMITS)
        assert np.all(box.lower <= box.upper)
        assert np.all(box.upper <= VELOCITY_LIMITS + 1e-12)
        assert np.all(box.lower >= -VELOCITY_LIMITS - 1e-12)
        # Away from the position limits the acceleration reach binds exactly.
        far = np.abs(q) < 0.5 * JOINT_LIMITS
        inside = np.abs(qd) + h * ACCEL_LIMITS < VELOCITY_LIMITS
        sel = far & inside & (np.abs(qd) < 0.3)
        np.testing.assert_allclose(box.upper[sel], qd[sel] + h * ACCEL_LIMITS[sel])
        np.testing.assert_allclose(box.lower[sel], qd[sel] - h * ACCEL_LIMITS[sel])


def test_crossed_bounds_collapse_to_the_position_bound():
    # Joint 1 rushing at its limit: braking needs more than the acceleration limit allows.
    q = np.zeros(7)
    q[0] = JOINT_LIMITS[0] - 0.01
    qd = np.zeros(7)
    qd[0] = VELOCITY_LIMITS[0]
    h = 0.05
    box = velocity_box(q, qd, h, JOINT_LIMITS, VELOCITY_LIMITS, ACCEL_LIMITS)
    brake = braking_velocity_bound(np.array([0.01]), ACCEL_LIMITS[:1], h)[0]
    assert box.upper[0] == pytest.approx(brake)
    assert box.lower[0] == box.upper[0]
    assert brake < qd[0] - h * ACCEL_LIMITS[0]


def test_following_the_upper_bound_never_crosses_the_limit():
    # Drive one joint as fast as the box allows toward its limit: it stops before it.
    h, a, limit = 0.05, ACCEL_LIMITS[:1], JOINT_LIMITS[:1]
    q, qd = np.array([0.0]), np.array([0.0])
    for _ in range(400):
        box = velocity_box(q, qd, h, limit, VELOCITY_LIMITS[:1], a)
        qd = box.upper
        q = q + h * qd
        assert q[0] <= limit[0] + 1e-12
    assert q[0] == pytest.approx(limit[0], abs=1e-6)
    assert abs(qd[0]) < 1e-6
