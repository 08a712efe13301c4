"""Published sensor messages: the scan against analytic distances, odometry, camera pose, truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared import codec, messages, robot
from sim import sensors
from sim.world import Commands, World
from tests.sim.scenario_helpers import base_dict, build


def wire(msg: dict) -> dict:
    """What a subscriber gets: the message through the codec, with a header."""
    return codec.decode(codec.encode({**msg, "stamp": 0.0, "seq": 0, "tick": 0}))


TOL = 5 * sensors.LASER_RANGE_STD + robot.LASER_RESOLUTION  # 5 sigma plus the quantisation step


def open_room(**extra) -> World:
    data = base_dict()
    data["obstacles"] = [{"shape": "circle", "center": [2.25, 4.5], "radius": 0.2, "height": 2.0}]
    data["objects"], data["tasks"] = [], []
    data["robot"]["start"] = [2.0, 3.0, 0.0]
    data.update(extra)
    return World.from_scenario(build(data))


def test_scan_layout_is_181_beams_right_to_left_over_180_degrees():
    msg = sensors.scan_message(open_room(), sensors.LaserConfig(), np.random.default_rng(0))
    assert len(msg["ranges"]) == 181
    assert msg["angle_min"] == pytest.approx(-math.pi / 2)
    assert msg["angle_increment"] == pytest.approx(math.radians(1.0))
    assert msg["range_max"] == robot.LASER_RANGE_MAX
    messages.validate("sensor/scan", wire(msg))
    fine = sensors.scan_message(open_room(), sensors.LaserConfig(beams=361), None)
    assert len(fine["ranges"]) == 361 and fine["angle_increment"] == pytest.approx(math.radians(0.5))


def test_scan_matches_the_analytic_distances_within_noise_and_resolution():
    w = open_room()
    msg = sensors.scan_message(w, sensors.LaserConfig(), np.random.default_rng(5))
    r = np.asarray(msg["ranges"])
    angles = msg["angle_min"] + msg["angle_increment"] * np.arange(len(r))
    laser_x = 2.0 + robot.LASER_MOUNT[0]
    # Right wall x = 8, straight ahead and at +-20 degrees: rho / cos(angle).
    for deg in (-20, 0, 20):
        i = int(np.argmin(np.abs(angles - math.radians(deg))))
        assert r[i] == pytest.approx((8.0 - laser_x) / math.cos(angles[i]), abs=TOL)
    # Bottom wall y = 0 at -90 degrees (the first beam: right to left).
    assert r[0] == pytest.approx(3.0, abs=TOL)
    # The pillar at (2.25, 4.5), r = 0.2, straight to the left: 1.5 - 0.2.
    assert r[-1] == pytest.approx(1.3, abs=TOL)
    # Centimetre quantisation.
    np.testing.assert_allclose(r * 100.0, np.round(r * 100.0), atol=1e-6)


def test_scan_noise_is_unbiased_and_of_the_documented_size():
    w = open_room()
    exact = sensors.scan_ranges(w, sensors.LaserConfig(resolution=1e-9), None)
    rng = np.random.default_rng(11)
    errs = np.concatenate([sensors.scan_ranges(w, sensors.LaserConfig(), rng) - exact for _ in range(50)])
    errs = errs[np.tile(exact, 50) < robot.LASER_RANGE_MAX - 0.1]
    assert abs(errs.mean()) < 0.002
    # Gaussian 1 cm plus uniform 1 cm rounding: sqrt(0.01^2 + 0.01^2/12) = 0.0104 m.
    assert errs.std() == pytest.approx(math.hypot(0.01, 0.01 / math.sqrt(12)), rel=0.1)


def test_movers_are_seen_by_the_laser():
    w = open_room(movers=[{"radius": 0.25, "speed": 0.0, "waypoints": [[5.0, 3.0]]}])
    r = sensors.scan_ranges(w, sensors.LaserConfig(), None)
    assert r[90] == pytest.approx(5.0 - 0.25 - (2.0 + robot.LASER_MOUNT[0]), abs=robot.LASER_RESOLUTION)


def test_beams_with_no_echo_report_range_max():
    data = base_dict()
    data["walls"] = [{"from": [0.0, 0.0], "to": [8.0, 0.0]}]
    data["obstacles"], data["objects"], data["tasks"] = [], [], []
    w = World.from_scenario(build(data))
    r = sensors.scan_ranges(w, sensors.LaserConfig(), np.random.default_rng(0))
    assert r[90] == robot.LASER_RANGE_MAX  # straight ahead: nothing


def test_odometry_message_follows_the_wheels():
    w = open_room()
    u = 0.3 / (math.pi * robot.WHEEL_DIAMETER)
    for _ in range(40):
        w.step(Commands(wheels=(u, u)), 0.05)
    odo = sensors.odom_message(w)
    assert odo["v_left"] == pytest.approx(0.3, abs=0.03) and odo["v_right"] == pytest.approx(0.3, abs=0.03)
    assert odo["dist_left"] == pytest.approx(w.platform.x - 2.0, rel=0.1)
    messages.validate("sensor/odom", wire(odo))


def test_camera_pose_is_behind_the_tool_along_its_axis():
    w = open_room()
    T_cam = sensors.camera_pose(w)
    T_tool = w.tool_pose()
    np.testing.assert_allclose(T_cam[:3, :3], T_tool[:3, :3])
    np.testing.assert_allclose(T_cam[:3, 3], T_tool[:3, 3] + T_tool[:3, 2] * robot.CAMERA_IN_TOOL[2])


def test_camera_message_carries_the_image_bytes_and_intrinsics():
    img = np.zeros((robot.CAMERA_HEIGHT, robot.CAMERA_WIDTH, 3), np.uint8)
    img[10, 20] = (1, 2, 3)
    msg = sensors.camera_message(img)
    out = messages.validate("sensor/camera", wire(msg))
    np.testing.assert_array_equal(out["image"], img)
    np.testing.assert_allclose(out["K"], robot.camera_matrix())


def test_truth_state_is_a_valid_message_with_the_metrics_fields():
    w = open_room()
    w.step(Commands(), 0.05)
    msg = sensors.truth_state(w)
    out = messages.validate("truth/state", wire(msg))
    assert out["tool_pose"].shape == (4, 4)
    for key in ("platform_clearance", "arm_clearance", "min_platform_clearance", "min_arm_clearance",
                "objects", "gripper_opening", "q", "counters"):
        assert key in msg
    # Nearest to the footprint: the pillar at (2.25, 4.5), r = 0.2.
    expected = math.hypot(0.25, 1.5) - 0.2 - robot.FOOTPRINT_RADIUS
    assert msg["platform_clearance"] == pytest.approx(expected, abs=1e-9)
    assert msg["min_platform_clearance"] == pytest.approx(expected, abs=1e-9)
