"""Segway RMP200 model: inverse of Eq. 9-10, limits, command timeout, slip/odometry, balance drift."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import robot
from sim import platform as pm


def test_wheel_speeds_invert_eq_9_10():
    # Eq. 9-10 and 12 forward: u = v/(pi d) -+ Delta/2, Delta = phi_dot * wheelbase / (d pi).
    v, phi_dot = 0.6, 0.4
    delta = phi_dot * robot.WHEELBASE / (robot.WHEEL_DIAMETER * math.pi)
    u_left = v / (math.pi * robot.WHEEL_DIAMETER) - delta / 2
    u_right = v / (math.pi * robot.WHEEL_DIAMETER) + delta / 2
    assert np.allclose(pm.wheel_speeds_to_body(u_left, u_right), (v, phi_dot))


def _drive(u, seconds, dt=0.05, noise=False, rng=None, com=0.0):
    state = pm.SimPlatformState(0.0, 0.0, 0.0)
    t = 0.0
    for _ in range(int(round(seconds / dt))):
        cmd = pm.WheelCommand(u[0], u[1], t)
        n = pm.PlatformNoise.draw(rng) if noise else pm.PlatformNoise.zero()
        state, _ = pm.step_platform(state, cmd, t, dt, com, 0.0, n)
        t += dt
    return state


def test_straight_drive_reaches_speed_at_the_acceleration_limit():
    u = 0.5 / (math.pi * robot.WHEEL_DIAMETER)  # 0.5 m/s
    s = _drive((u, u), 5.0)
    assert math.isclose(s.v, 0.5, rel_tol=1e-9)
    # Ramp 0 -> 0.5 m/s at 0.8 m/s^2 takes 0.625 s (0.15625 m), then 4.375 s at 0.5 m/s.
    expected = 0.5 * 0.625 / 2 + 0.5 * (5.0 - 0.625)
    assert abs(s.x - expected) < 0.5 * robot.A_MAX * 0.05 * 0.05 * 20  # within the tick discretisation
    assert abs(s.y) < 1e-12 and abs(s.theta) < 1e-12
    assert math.isclose(s.dist_left, s.x) and math.isclose(s.dist_right, s.x)


def test_turning_in_place_follows_the_yaw_rate():
    u = 0.5 * robot.WHEELBASE / (math.pi * robot.WHEEL_DIAMETER) / 2  # phi_dot = 0.5 rad/s
    s = _drive((-u, u), 2.0)
    assert math.isclose(s.omega, 0.5, rel_tol=1e-9)
    assert abs(s.x) < 1e-12 and s.theta > 0.8


def test_stale_command_is_treated_as_zero():
    state = pm.SimPlatformState(0.0, 0.0, 0.0, v=0.5)
    cmd = pm.WheelCommand(1.0, 1.0, stamp=0.0)
    # the bridge's time-out (0.2 s) comes before the RMP's own hold (0.4 s)
    assert robot.BRIDGE_COMMAND_TIMEOUT < robot.COMMAND_TIMEOUT
    assert pm.command_target(cmd, robot.BRIDGE_COMMAND_TIMEOUT - 1e-6) != (0.0, 0.0)
    assert pm.command_target(cmd, robot.BRIDGE_COMMAND_TIMEOUT + 0.01) == (0.0, 0.0)
    assert pm.command_target(cmd, robot.COMMAND_TIMEOUT + 0.05) == (0.0, 0.0)
    new, counts = pm.step_platform(state, cmd, 1.0, 0.05, 0.0, 0.0, pm.PlatformNoise.zero())
    assert new.v < state.v  # braking towards zero, at the acceleration limit
    assert counts.accel == 1


def test_non_finite_command_stops():
    assert pm.command_target(pm.WheelCommand(float("nan"), 1.0, 0.0), 0.0) == (0.0, 0.0)


def test_slip_and_noise_make_odometry_differ_from_the_truth_reproducibly():
    u = 0.5 / (math.pi * robot.WHEEL_DIAMETER)
    a = _drive((u, u), 10.0, noise=True, rng=np.random.default_rng(3))
    b = _drive((u, u), 10.0, noise=True, rng=np.random.default_rng(3))
    assert a == b  # same seed, same everything
    odo = (a.dist_left + a.dist_right) / 2
    true_dist = math.hypot(a.x, a.y)
    assert 1e-4 < abs(odo - true_dist) < 0.1 * true_dist


def test_arm_reaching_forward_makes_the_base_drift_forward_with_a_lag():
    s = pm.SimPlatformState(0.0, 0.0, 0.0)
    t, dt, shift = 0.0, 0.05, 0.3  # the arm CoM moves 0.3 m forward
    xs = []
    for _ in range(200):
        s, _ = pm.step_platform(s, None, t, dt, shift, 0.0, pm.PlatformNoise.zero())
        xs.append(s.x)
        t += dt
    goal = pm.DRIFT_GAIN * shift
    assert math.isclose(xs[-1], goal, rel_tol=1e-3)
    # First-order lag: after one time constant about 63 % of the way.
    k = int(round(pm.DRIFT_TAU / dt))
    assert 0.55 * goal < xs[k - 1] < 0.7 * goal
    assert s.pitch < 0.0  # leaning back against the arm
    assert s.dist_left > 0.0  # the wheels rolled: odometry sees the drift


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=40),
       st.floats(0.01, 0.2))
def test_speed_and_acceleration_limits_are_never_exceeded(commands, dt):
    s = pm.SimPlatformState(1.0, 2.0, 0.3)
    t = 0.0
    for u_left, u_right in commands:
        new, _ = pm.step_platform(s, pm.WheelCommand(u_left, u_right, t), t, dt, 0.0, 0.0,
                                  pm.PlatformNoise.zero())
        assert abs(new.v) <= robot.V_MAX + 1e-12
        assert abs(new.omega) <= robot.YAW_RATE_MAX + 1e-12
        assert abs(new.v - s.v) <= robot.A_MAX * dt + 1e-12
        assert abs(new.omega - s.omega) <= robot.YAW_ACC_MAX * dt + 1e-12
        s, t = new, t + dt
