"""LWR 4 joint model: whatever comes in, no position, velocity or acceleration limit is exceeded."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import kinematics
from sim import arm

Q_LIM, V_LIM, A_LIM = kinematics.JOINT_LIMITS, kinematics.VELOCITY_LIMITS, kinematics.ACCEL_LIMITS

commands = st.lists(
    st.lists(st.one_of(st.floats(-20, 20), st.just(float("nan")), st.just(float("inf"))),
             min_size=7, max_size=7),
    min_size=1, max_size=60)


@settings(max_examples=150, deadline=None)
@given(commands, st.floats(0.005, 0.1), st.lists(st.floats(-1, 1), min_size=7, max_size=7))
def test_limits_hold_for_any_command_sequence(cmds, dt, q_frac):
    state = arm.SimArmState(np.array(q_frac) * Q_LIM, np.zeros(7))
    for cmd in cmds:
        new, counts = arm.step_arm(state, cmd, dt)
        assert np.all(np.abs(new.q) <= Q_LIM + 1e-12)
        assert np.all(np.abs(new.qd) <= V_LIM + 1e-12)
        assert np.all(np.abs(new.qd - state.qd) <= A_LIM * dt + 1e-9)
        assert np.all(np.isfinite(new.q)) and np.all(np.isfinite(new.qd))
        state = new


def test_pushing_into_a_limit_brakes_and_stops_at_it():
    dt = 0.05
    state = arm.SimArmState(np.zeros(7), np.zeros(7))
    total = arm.ArmLimitCounts(0, 0, 0, 0)
    for _ in range(400):
        state, c = arm.step_arm(state, V_LIM * 2, dt)
        total = arm.ArmLimitCounts(*(a + b for a, b in zip(total, c)))
    np.testing.assert_allclose(state.q, Q_LIM, atol=0.02)
    assert np.all(np.abs(state.qd) <= A_LIM * dt)
    assert total.velocity > 0 and total.position > 0


def test_feasible_command_is_followed_exactly():
    dt = 0.05
    state = arm.SimArmState(np.zeros(7), np.zeros(7))
    cmd = np.full(7, 0.2)  # below every limit, reachable in one step (0.2 < 5.2 * 0.05)
    new, counts = arm.step_arm(state, cmd, dt)
    np.testing.assert_allclose(new.qd, cmd)
    np.testing.assert_allclose(new.q, cmd * dt)
    assert counts == arm.ArmLimitCounts(0, 0, 0, 0)


def test_non_finite_commands_count_as_zero_and_are_counted():
    new, counts = arm.step_arm(arm.SimArmState(np.zeros(7), np.zeros(7)), [np.nan] + [0.0] * 6, 0.05)
    assert counts.invalid == 1 and np.all(new.qd == 0.0)


def test_centre_of_mass_moves_forward_when_the_arm_reaches_forward():
    home = np.array([0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0])
    forward = home.copy()
    forward[1] = -0.8  # shoulder tilted the other way
    assert arm.arm_com_forward(forward) > arm.arm_com_forward(home) + 0.1
