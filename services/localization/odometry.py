"""Odometry prediction: wheel-distance increments and the differential-drive motion model.

Pure math. The odometry message carries *integrated* wheel distances (m); the
prediction uses the difference between consecutive messages. Three anomalies are
detected (see docs/localization.md):

* wrap-around: the RMP200 reports int32 counts at 33215 counts/m (docs/protocols.md,
  0x403), so the distance wraps by 2**32 / 33215 m ≈ 129 309 m. A jump of about one
  span is unwrapped.
* reset: the integrators were reset (bridge restart, RMP "reset integrators"
  command): both readings are back near zero after a jump. The increment is the
  new reading itself (the distance driven since the reset).
* jump: any other increment larger than the platform can drive in one step. The
  increment is replaced by wheel speed × dt and the noise is inflated.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared.geometry import wrap_angle
from shared.robot import WHEELBASE

RMP_DISTANCE_COUNTS_PER_M = 33215.0  # RMP200 integrated wheel distance scale (docs/protocols.md, 0x403)
DISTANCE_WRAP_SPAN = 2.0**32 / RMP_DISTANCE_COUNTS_PER_M  # m, one int32 wrap in metres
RESET_NEAR_ZERO = 0.05  # m, readings this close to zero after a jump count as a reset


class WheelIncrement(NamedTuple):
    """Distance each wheel rolled since the previous message (m) and how it was obtained.

    status: "first" (no previous message, zero motion), "ok", "wrap", "reset" or
    "jump" (implausible step replaced by speed × dt).
    """

    d_left: float
    d_right: float
    status: str


class MotionNoise(NamedTuple):
    """Process-noise model of the odometry prediction.

    slip_std: relative standard deviation of each wheel's ground distance (slip on the floor):
        σ = slip_std · |d| per wheel and step.
    speed_std [m/s]: white noise of the measured wheel speeds the integrated distances come from:
        σ = speed_std · dt per wheel and step, even when standing.
    var_xy_step, var_theta_step: additive variance per prediction step [m², rad²]
        (unmodelled platform drift, e.g. the arm's reaction forces while standing).
    jump_factor: multiplier on the wheel variance when an increment had to be
        replaced by speed × dt.
    """

    slip_std: float = 0.03
    speed_std: float = 0.0075
    var_xy_step: float = 1e-7
    var_theta_step: float = 2e-7
    jump_factor: float = 25.0


def wheel_increment(
    prev: np.ndarray | None,
    curr: np.ndarray,
    fallback: np.ndarray,
    max_step: float,
    wrap_span: float = DISTANCE_WRAP_SPAN,
) -> WheelIncrement:
    """Wheel increments (m) from two integrated readings [left, right].

    Args:
        prev: previous (dist_left, dist_right) [m], or None for the first message.
        curr: current (dist_left, dist_right) [m].
        fallback: (v_left, v_right) × dt [m], used when the difference is implausible.
        max_step: largest plausible increment of one wheel in one step [m].
        wrap_span: distance of one int32 wrap [m] (RMP50/100: 2**32 / 40181 m). A wrong span
            is not fatal: the step is then a "jump" and speed × dt stands in.
    """
    if prev is None:
        return WheelIncrement(0.0, 0.0, "first")
    d = np.asarray(curr, dtype=float) - np.asarray(prev, dtype=float)
    status = "ok"
    wrapped = np.abs(d) > wrap_span / 2.0
    if np.any(wrapped):
        d = np.where(wrapped, d - np.sign(d) * wrap_span, d)
        status = "wrap"
    if np.any(np.abs(d) > max_step):
        if np.all(np.abs(curr) < RESET_NEAR_ZERO):
            return WheelIncrement(float(curr[0]), float(curr[1]), "reset")
        return WheelIncrement(float(fallback[0]), float(fallback[1]), "jump")
    return WheelIncrement(float(d[0]), float(d[1]), status)


class PosePrediction(NamedTuple):
    """Predicted pose mean (3,) [x, y, theta] and covariance (3, 3)."""

    mean: np.ndarray
    cov: np.ndarray


def predict_pose(
    mean: np.ndarray,
    cov: np.ndarray,
    inc: WheelIncrement,
    noise: MotionNoise,
    dt: float,
    wheelbase: float = WHEELBASE,
) -> PosePrediction:
    """EKF prediction with the differential-drive kinematics (paper §III-E, inverse of Eq. 9–12).

    ds = (dl + dr) / 2, dθ = (dr − dl) / d_wheelbase, and the platform moves ds along
    the mid-step heading θ + dθ/2. Wheel noise var = (slip_std·d)² + (speed_std·dt)² per wheel,
    mapped through the Jacobian with respect to (dl, dr), plus the additive per-step terms.
    """
    x, y, th = (float(v) for v in mean)
    dl, dr = inc.d_left, inc.d_right
    ds = 0.5 * (dl + dr)
    dth = (dr - dl) / wheelbase
    mid = th + 0.5 * dth
    c, s = math.cos(mid), math.sin(mid)
    new_mean = np.array([x + ds * c, y + ds * s, float(wrap_angle(th + dth))])

    F = np.array([[1.0, 0.0, -ds * s], [0.0, 1.0, ds * c], [0.0, 0.0, 1.0]])
    # d(pose)/d(dl, dr): ds/ddl = 1/2, dth/ddl = -1/b, and the mid-heading term.
    G = np.array(
        [
            [0.5 * c + ds * s / (2.0 * wheelbase), 0.5 * c - ds * s / (2.0 * wheelbase)],
            [0.5 * s - ds * c / (2.0 * wheelbase), 0.5 * s + ds * c / (2.0 * wheelbase)],
            [-1.0 / wheelbase, 1.0 / wheelbase],
        ]
    )
    scale = noise.jump_factor if inc.status == "jump" else 1.0
    var_speed = (noise.speed_std * dt) ** 2
    Q_wheel = np.diag([(noise.slip_std * dl) ** 2 + var_speed, (noise.slip_std * dr) ** 2 + var_speed]) * scale
    Q_add = np.diag([noise.var_xy_step, noise.var_xy_step, noise.var_theta_step])
    new_cov = F @ cov @ F.T + G @ Q_wheel @ G.T + Q_add
    return PosePrediction(new_mean, 0.5 * (new_cov + new_cov.T))
