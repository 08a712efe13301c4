"""Wheel increments (wrap, reset, jump) and the differential-drive prediction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localization.odometry import (
    DISTANCE_WRAP_SPAN,
    MotionNoise,
    WheelIncrement,
    predict_pose,
    wheel_increment,
)
from shared.robot import WHEELBASE

NOISE = MotionNoise()
DT = 0.05
FALLBACK = np.array([0.011, 0.012])


def test_first_message_is_zero_motion():
    inc = wheel_increment(None, np.array([5.0, 6.0]), FALLBACK, 0.2)
    assert inc == WheelIncrement(0.0, 0.0, "first")


def test_plain_difference():
    inc = wheel_increment(np.array([1.0, 2.0]), np.array([1.03, 1.99]), FALLBACK, 0.2)
    assert inc.status == "ok"
    assert inc.d_left == pytest.approx(0.03) and inc.d_right == pytest.approx(-0.01)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_int32_wrap_is_unwrapped(direction):
    half = DISTANCE_WRAP_SPAN / 2.0
    prev = np.array([direction * (half - 0.01), 10.0])
    curr = np.array([-direction * (half - 0.02), 10.02])  # wheel left rolled 0.03 m through the wrap
    inc = wheel_increment(prev, curr, FALLBACK, 0.2)
    assert inc.status == "wrap"
    assert inc.d_left == pytest.approx(direction * 0.03, abs=1e-6)
    assert inc.d_right == pytest.approx(0.02)


def test_reset_to_zero_uses_the_new_reading():
    inc = wheel_increment(np.array([123.4, 120.0]), np.array([0.004, 0.005]), FALLBACK, 0.2)
    assert inc == WheelIncrement(0.004, 0.005, "reset")


def test_implausible_jump_falls_back_to_speed():
    inc = wheel_increment(np.array([1.0, 1.0]), np.array([4.0, 1.01]), FALLBACK, 0.2)
    assert inc == WheelIncrement(0.011, 0.012, "jump")


def test_straight_and_turn_on_the_spot():
    mean, cov = np.array([1.0, 2.0, math.pi / 2]), np.zeros((3, 3))
    p = predict_pose(mean, cov, WheelIncrement(0.1, 0.1, "ok"), NOISE, DT)
    np.testing.assert_allclose(p.mean, [1.0, 2.1, math.pi / 2], atol=1e-12)
    turn = 0.05
    p = predict_pose(mean, cov, WheelIncrement(-turn * WHEELBASE / 2, turn * WHEELBASE / 2, "ok"), NOISE, DT)
    np.testing.assert_allclose(p.mean, [1.0, 2.0, math.pi / 2 + turn], atol=1e-12)


def test_covariance_grows_with_distance_and_jump():
    cov0 = np.diag([1e-4, 1e-4, 1e-5])
    mean = np.zeros(3)
    short = predict_pose(mean, cov0, WheelIncrement(0.01, 0.01, "ok"), NOISE, DT).cov
    long = predict_pose(mean, cov0, WheelIncrement(0.05, 0.05, "ok"), NOISE, DT).cov
    jump = predict_pose(mean, cov0, WheelIncrement(0.05, 0.05, "jump"), NOISE, DT).cov
    assert np.trace(short) > np.trace(cov0)
    assert np.trace(long) > np.trace(short)
    assert np.trace(jump) > np.trace(long)
    assert np.all(np.linalg.eigvalsh(long) > 0)


def test_covariance_matches_monte_carlo_of_wheel_noise():
    # Propagate sampled wheel noise through the exact kinematics; compare with the linearised covariance.
    rng = np.random.default_rng(3)
    mean, cov0 = np.array([0.5, -0.2, 0.7]), np.zeros((3, 3))
    d = np.array([0.04, 0.06])
    noise = MotionNoise(slip_std=0.05, speed_std=0.01, var_xy_step=0.0, var_theta_step=0.0)
    pred = predict_pose(mean, cov0, WheelIncrement(*d, "ok"), noise, DT)
    sd = np.sqrt((noise.slip_std * d) ** 2 + (noise.speed_std * DT) ** 2)
    samples = d + rng.normal(size=(4000, 2)) * sd
    out = np.array([predict_pose(mean, cov0, WheelIncrement(*s, "ok"), noise, DT).mean for s in samples])
    emp = np.cov(out.T)
    np.testing.assert_allclose(emp, pred.cov, rtol=0.1, atol=1e-9)


def test_other_counter_scale_wraps_with_its_own_span_and_a_wrong_span_is_a_jump():
    span_rmp100 = 2.0**32 / 40181.0
    prev, curr = np.array([span_rmp100 / 2 - 0.01, 3.0]), np.array([-span_rmp100 / 2 + 0.01, 3.02])
    assert wheel_increment(prev, curr, FALLBACK, 0.2, wrap_span=span_rmp100).status == "wrap"
    assert wheel_increment(prev, curr, FALLBACK, 0.2).status == "jump"  # RMP200 span assumed
