"""The visual servo's latency compensation (shared/visual_servo.py, arm_control.service.servo_twist_now).

The loop here is the servo's own: a tool that moves exactly by the commanded twist at 20 Hz, and
a camera whose offsets arrive ``delay`` seconds late, with the stamps of the frames they came
from. The law is perception's (``servo_twist`` through ``servo_law``), the compensation the arm's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.arm_control.service import servo_twist_now
from services.perception.ibvs import ServoParams, desired_features, servo_twist
from shared import kinematics
from shared.robot import camera_matrix
from shared.visual_servo import PoseHistory, compensated_offset, servo_law

PARAMS = ServoParams()
GAINS = np.array([PARAMS.gain_lateral, PARAMS.gain_lateral, PARAMS.gain_depth])
DT = 0.05


def translation(p, yaw=0.0) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = p
    return T


def test_servo_twist_is_the_gains_times_the_offset_with_the_speed_limit():
    desired = desired_features(0.03)
    K = camera_matrix()
    for du, dv, area_scale in [(10.0, -5.0, 1.0), (40.0, 30.0, 0.7), (-120.0, 80.0, 0.3), (0.5, 0.2, 1.02)]:
        out = servo_twist(desired.u + du, desired.v + dv, desired.area * area_scale, desired, K, PARAMS)
        twist, saturated = servo_law(out.offset, out.gains, PARAMS.max_speed)
        np.testing.assert_allclose(twist, out.twist, atol=1e-15)
        assert saturated == out.saturated
        np.testing.assert_allclose(out.gains, GAINS)
        # the offset is the image error as a distance (lateral) and the depth error
        assert out.offset[0] == pytest.approx(out.depth_estimate * du / K[0, 0])
        assert out.offset[2] == pytest.approx(out.depth_error)
    big = servo_law(np.array([1.0, 0.0, 0.0]), GAINS, 0.1)
    assert big[1] and np.linalg.norm(big[0]) == pytest.approx(0.1)
    assert np.all(servo_law(np.array([np.inf, 0.0, 0.0]), GAINS, 0.1)[0] == 0.0)


def test_no_motion_since_the_frame_gives_the_offset_itself():
    T = translation([0.4, -0.1, 0.6], yaw=0.7)
    offset = np.array([0.03, -0.02, 0.05])
    np.testing.assert_allclose(compensated_offset(offset, T, T), offset, atol=1e-15)
    # the tool moved half the way along the offset: half of it is left, in the (unrotated) tool frame
    T_now = T.copy()
    T_now[:3, 3] += T[:3, :3] @ (offset / 2)
    np.testing.assert_allclose(compensated_offset(offset, T, T_now), offset / 2, atol=1e-15)


def test_pose_history_interpolates_refuses_too_old_and_forgets_a_restart():
    h = PoseHistory(span=1.0)
    for k in range(30):
        h.add(k * DT, translation([k * 0.01, 0.0, 0.0]))
    assert h.at(1.0)[0, 3] == pytest.approx(0.20)
    assert h.at(1.025)[0, 3] == pytest.approx(0.205)  # halfway between two readings
    assert h.at(5.0)[0, 3] == pytest.approx(0.29)  # after the newest reading: the newest
    assert h.at(0.3) is None  # older than the 1 s kept
    assert h.at(float("nan")) is None
    h.add(0.0, translation([9.0, 0.0, 0.0]))  # the clock went back: a new run
    assert len(h) == 1 and h.at(0.0)[0, 3] == 9.0


def run_delayed_loop(delay: float, compensate: bool, seconds: float = 12.0):
    """Tool x-offsets from the goal over time: start 5 cm lateral and 8 cm back, frames ``delay`` late."""
    goal = np.array([0.6, 0.0, 0.8])
    R = translation([0, 0, 0], yaw=0.3)[:3, :3]
    p = goal - R @ np.array([0.05, 0.0, 0.08])
    history = PoseHistory(span=3.0)
    frames: list[tuple[float, np.ndarray]] = []
    errors = []
    lag = int(round(delay / DT))
    for k in range(int(seconds / DT)):
        t = k * DT
        T_now = np.eye(4)
        T_now[:3, :3], T_now[:3, 3] = R, p
        history.add(t, T_now)
        frames.append((t, R.T @ (goal - p)))  # what a camera sees now, in the tool frame
        if len(frames) > lag:
            stamp, offset = frames[-1 - lag]
            twist_now, _ = servo_law(offset, GAINS, PARAMS.max_speed)  # perception's twist
            msg = {"twist": twist_now, "offset": offset, "gains": GAINS, "max_speed": PARAMS.max_speed,
                   "frame_stamp": stamp}
            twist = twist_now if not compensate else _compensated(msg, history, T_now)
        else:
            twist = np.zeros(3)
        p = p + R @ twist * DT
        errors.append(R.T @ (goal - p))
    return np.array(errors)


def _compensated(msg, history, T_now):
    T_frame = history.at(msg["frame_stamp"])
    twist, _ = servo_law(compensated_offset(msg["offset"], T_frame, T_now), msg["gains"], msg["max_speed"])
    return twist


@pytest.mark.parametrize("delay", [0.05, 0.5, 1.2, 2.0])
def test_a_late_camera_does_not_make_the_servo_overshoot(delay):
    plain = run_delayed_loop(delay, compensate=False)
    comp = run_delayed_loop(delay, compensate=True)
    # compensated: the lateral error never changes sign (no overshoot) and converges to < 1 mm
    assert np.min(comp[:, 0]) > -1e-4
    assert np.linalg.norm(comp[-1]) < 1e-3
    if delay >= 1.2:
        # the plain law overshoots by centimetres and is still far off (it oscillates) at the end
        assert np.min(plain[:, 0]) < -0.01
        assert np.max(np.abs(plain[-40:, 0])) > 0.005


def test_the_arm_service_compensates_with_its_joint_history():
    """servo_twist_now: the arm's own history of tool poses (forward kinematics of its readings)."""
    q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])
    q1 = q0 + np.array([0.02, 0.01, 0.0, -0.01, 0.0, 0.01, 0.0])
    h = PoseHistory()
    h.add(1.0, kinematics.tool_pose(q0))
    h.add(1.05, kinematics.tool_pose(q1))
    offset = np.array([0.02, -0.01, 0.04])
    msg = {"twist": servo_law(offset, GAINS, 0.1)[0], "offset": offset, "gains": GAINS, "max_speed": 0.1,
           "frame_stamp": 1.0}
    expected = servo_law(compensated_offset(offset, kinematics.tool_pose(q0), kinematics.tool_pose(q1)), GAINS, 0.1)[0]
    np.testing.assert_allclose(servo_twist_now(msg, h), expected, atol=1e-15)
    # no motion since the frame: perception's own twist
    np.testing.assert_allclose(servo_twist_now({**msg, "frame_stamp": 1.05}, h),
                               servo_law(compensated_offset(offset, kinematics.tool_pose(q1),
                                                            kinematics.tool_pose(q1)), GAINS, 0.1)[0], atol=1e-15)
    assert servo_twist_now({**msg, "frame_stamp": -5.0}, h) is None  # older than the history
    legacy = {"twist": np.array([0.01, 0.0, 0.0])}  # a publisher without the offset
    np.testing.assert_allclose(servo_twist_now(legacy, h), legacy["twist"])
