"""Segway RMP200 model: differential drive with limits, wheel slip, odometry and balance drift.

Pure math: a ``SimPlatformState`` and the inputs go in, a new ``SimPlatformState`` comes out.
Noise is drawn by the caller (``PlatformNoise``) so the model itself has no generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from shared import robot
from shared.geometry import wrap_angle

# --- model parameters (docs/simulator.md) -------------------------------------------------------
SLIP_STD = 0.02  # relative, per wheel and tick: ground speed = wheel speed * (1 + slip)
ODOM_SPEED_STD = 0.005  # m/s, white noise on each measured wheel speed
YAW_RATE_STD = 0.005  # rad/s, gyro noise on the reported yaw rate
# Balance drift (paper §V-B): the balancing base rolls to keep the combined centre of mass over
# the axle. The base moves DRIFT_GAIN times the arm CoM's forward shift, lagging by DRIFT_TAU.
ARM_MASS = 15.0  # kg, LWR 4 with gripper
BASE_MASS = 80.0  # kg, RMP200 with its superstructure and batteries
DRIFT_GAIN = ARM_MASS / (ARM_MASS + BASE_MASS)  # m of base motion per m of arm CoM shift
DRIFT_TAU = 0.8  # s, first-order lag of the balance controller
BODY_COM_HEIGHT = 0.5  # m, height of the base's centre of mass over the axle (sets the lean)


class WheelCommand(NamedTuple):
    """u_left, u_right in wheel revolutions per second (Eq. 9-10) and the sim time (s) it came."""

    u_left: float
    u_right: float
    stamp: float
    lost: bool = False  # no command came (lockstep: the commander missed its tick): stop as when stale


class PlatformNoise(NamedTuple):
    """Per-tick random draws: slip (2,) relative, odom (2,) m/s, gyro () rad/s."""

    slip: np.ndarray
    odom: np.ndarray
    gyro: float

    @staticmethod
    def zero() -> "PlatformNoise":
        return PlatformNoise(np.zeros(2), np.zeros(2), 0.0)

    @staticmethod
    def draw(rng: np.random.Generator) -> "PlatformNoise":
        return PlatformNoise(rng.normal(0.0, SLIP_STD, 2), rng.normal(0.0, ODOM_SPEED_STD, 2),
                             float(rng.normal(0.0, YAW_RATE_STD)))


@dataclass(frozen=True)
class SimPlatformState:
    """True pose (x, y m, theta rad), commanded body speeds after limits (v m/s, omega rad/s),
    odometry (measured wheel speeds v_left/v_right m/s, integrated dist_left/dist_right m,
    yaw_rate rad/s), balance drift (drift m: displacement so far, drift_v m/s) and pitch (rad)."""

    x: float
    y: float
    theta: float
    v: float = 0.0
    omega: float = 0.0
    v_left: float = 0.0
    v_right: float = 0.0
    dist_left: float = 0.0
    dist_right: float = 0.0
    yaw_rate: float = 0.0
    drift: float = 0.0
    drift_v: float = 0.0
    pitch: float = 0.0


class LimitCounts(NamedTuple):
    """How many of the last step's limits clipped the command (0 or 1 each)."""

    speed: int
    accel: int
    yaw_rate: int
    yaw_acc: int
    protective: int = 0  # the safety layer's protective field capped the forward speed (sim/safety.py)


def wheel_speeds_to_body(u_left: float, u_right: float) -> tuple[float, float]:
    """Inverse of Eq. 9-10 and 12: (v m/s, phi_dot rad/s) from wheel rev/s."""
    circumference = math.pi * robot.WHEEL_DIAMETER
    v = circumference * (u_left + u_right) / 2.0
    omega = circumference * (u_right - u_left) / robot.WHEELBASE
    return v, omega


def command_target(cmd: WheelCommand | None, now: float) -> tuple[float, float]:
    """Body speeds the RMP aims for: the command, or zero when it is older than the time-out.

    The simulator stands in for the RMP *and* its bridge (services/segway_rmp), so a
    command counts for ``BRIDGE_COMMAND_TIMEOUT`` (the bridge then sends zeros); the
    RMP's own hold, COMMAND_TIMEOUT, is the longer bound behind it.
    """
    if cmd is None or now - cmd.stamp > min(robot.BRIDGE_COMMAND_TIMEOUT, robot.COMMAND_TIMEOUT):
        return 0.0, 0.0
    if not (math.isfinite(cmd.u_left) and math.isfinite(cmd.u_right)):
        return 0.0, 0.0
    return wheel_speeds_to_body(cmd.u_left, cmd.u_right)


def command_lost(cmd: WheelCommand | None, now: float) -> bool:
    """The commander is lost: no command ever, none this tick (lockstep), or one older than the
    time-out. The RMP then stops at robot.EMERGENCY_DECEL."""
    return cmd is None or cmd.lost or now - cmd.stamp > min(robot.BRIDGE_COMMAND_TIMEOUT, robot.COMMAND_TIMEOUT)


def _ramp(current: float, target: float, max_rate: float, dt: float) -> tuple[float, bool]:
    step = max_rate * dt
    if target > current + step:
        return current + step, True
    if target < current - step:
        return current - step, True
    return target, False


def limit_body_speeds(v: float, omega: float, v_target: float, omega_target: float,
                      dt: float, emergency: bool = False) -> tuple[float, float, LimitCounts]:
    """Clip the target to |v| <= V_MAX, |omega| <= YAW_RATE_MAX, then ramp with A_MAX, YAW_ACC_MAX
    (``emergency``: the commander is lost, brake to zero at robot.EMERGENCY_DECEL)."""
    v_clip = float(np.clip(v_target, -robot.V_MAX, robot.V_MAX))
    w_clip = float(np.clip(omega_target, -robot.YAW_RATE_MAX, robot.YAW_RATE_MAX))
    a_max = max(robot.A_MAX, robot.EMERGENCY_DECEL) if emergency else robot.A_MAX
    yaw_acc = max(robot.YAW_ACC_MAX, robot.EMERGENCY_DECEL) if emergency else robot.YAW_ACC_MAX
    v_new, acc_hit = _ramp(v, v_clip, a_max, dt)
    w_new, yacc_hit = _ramp(omega, w_clip, yaw_acc, dt)
    counts = LimitCounts(int(v_clip != v_target), int(acc_hit), int(w_clip != omega_target), int(yacc_hit))
    return v_new, w_new, counts


def drift_target(arm_com_x: float, arm_com_x_home: float) -> float:
    """Base displacement (m, forward) that puts the combined CoM back over the axle."""
    return DRIFT_GAIN * (arm_com_x - arm_com_x_home)


class WheelErrors(NamedTuple):
    """Systematic odometry errors (sim/errors.py OdometryErrors): wheel_scale (2,) ground/measured − 1,
    track_scale effective/nominal track width − 1, slip_accel extra relative slip std per m/s², gyro_bias rad/s."""

    wheel_scale: np.ndarray
    track_scale: float
    slip_accel: float
    gyro_bias: float


def step_platform(state: SimPlatformState, cmd: WheelCommand | None, now: float, dt: float,
                  arm_com_x: float, arm_com_x_home: float,
                  noise: PlatformNoise, wheel_errors: WheelErrors | None = None,
                  v_cap: float = math.inf) -> tuple[SimPlatformState, LimitCounts]:
    """Advance the platform by dt (s); ``v_cap`` (m/s) caps the forward speed (the protective field).

    The wheels follow the commanded speeds within the limits plus the balance drift velocity;
    the ground moves with the wheels times (1 + slip); odometry reports the wheel motion plus
    measurement noise, so slip and noise make odometry drift from the truth.
    ``arm_com_x``: the arm's CoM forward of the axle (m, platform frame), now and at home.
    """
    v_target, w_target = command_target(cmd, now)
    capped = v_target > v_cap  # ``v_cap``: the safety layer's forward speed limit (sim/safety.py)
    v, omega, counts = limit_body_speeds(state.v, state.omega, min(v_target, v_cap), w_target, dt,
                                         emergency=command_lost(cmd, now))
    counts = counts._replace(protective=int(capped))

    # First-order lag towards the balance displacement; its speed adds to the wheel speed.
    d_goal = drift_target(arm_com_x, arm_com_x_home)
    drift_v = (d_goal - state.drift) / DRIFT_TAU
    drift = state.drift + drift_v * dt

    half_track = robot.WHEELBASE / 2.0
    wheel_left = v + drift_v - omega * half_track
    wheel_right = v + drift_v + omega * half_track
    slip = noise.slip
    scale, track, gyro_bias = np.zeros(2), 0.0, 0.0
    if wheel_errors is not None:
        # slip grows with acceleration; the wheels' true radii and the track width are not the nominal ones
        slip = slip * (1.0 + wheel_errors.slip_accel * abs(v - state.v) / dt / SLIP_STD)
        scale, track, gyro_bias = wheel_errors.wheel_scale, wheel_errors.track_scale, wheel_errors.gyro_bias
    ground_left = wheel_left * (1.0 + float(scale[0])) * (1.0 + float(slip[0]))
    ground_right = wheel_right * (1.0 + float(scale[1])) * (1.0 + float(slip[1]))
    v_ground = (ground_left + ground_right) / 2.0
    w_ground = (ground_right - ground_left) / (robot.WHEELBASE * (1.0 + track))

    # Exact arc integration over the tick.
    theta_mid = state.theta + 0.5 * w_ground * dt
    x = state.x + v_ground * dt * math.cos(theta_mid)
    y = state.y + v_ground * dt * math.sin(theta_mid)
    theta = float(wrap_angle(state.theta + w_ground * dt))

    v_left_meas = wheel_left + float(noise.odom[0])
    v_right_meas = wheel_right + float(noise.odom[1])
    # The body leans back against the arm's extra forward moment as far as the drift has
    # progressed (the lean is what the rolling wheels set up): balance of moments about the axle.
    pitch = -math.atan2(ARM_MASS * drift / DRIFT_GAIN, BASE_MASS * BODY_COM_HEIGHT)
    new = replace(
        state, x=x, y=y, theta=theta, v=v, omega=omega,
        v_left=v_left_meas, v_right=v_right_meas,
        dist_left=state.dist_left + v_left_meas * dt, dist_right=state.dist_right + v_right_meas * dt,
        yaw_rate=w_ground + noise.gyro + gyro_bias, drift=drift, drift_v=drift_v, pitch=pitch,
    )
    return new, counts
