"""The 3-DOF visual servo law and its desired features (paper §V-A)."""

from __future__ import annotations

import numpy as np
import pytest

from services.perception.detect import detect_marker
from services.perception.ibvs import ServoParams, desired_features, servo_twist
from shared.marker_geometry import marker_centre, pregrasp_tool_pose
from shared.robot import CAMERA_IN_TOOL, PREGRASP_STANDOFF, camera_in_tool, camera_matrix
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim.camera import render_camera

K = camera_matrix()
SCENARIO = load_scenario(DEFAULT_SCENARIO)
BOTTLE = SCENARIO.objects[0]
CENTRE = marker_centre(BOTTLE.position, BOTTLE.height)
DESIRED = desired_features(BOTTLE.radius, BOTTLE.height)


def test_desired_features_are_the_image_centre_and_the_rendered_area():
    assert DESIRED.u == pytest.approx(K[0, 2]) and DESIRED.v == pytest.approx(K[1, 2])
    assert DESIRED.depth == pytest.approx(PREGRASP_STANDOFF - CAMERA_IN_TOOL[2])
    T = pregrasp_tool_pose(CENTRE, 0.0) @ camera_in_tool()
    seen = detect_marker(render_camera(SCENARIO, {}, T, np.random.default_rng(1)))
    assert seen.area == pytest.approx(DESIRED.area, rel=0.02)
    assert abs(seen.u - DESIRED.u) < 0.5 and abs(seen.v - DESIRED.v) < 0.5


def test_desired_area_follows_radius_and_standoff():
    assert desired_features(0.05).area > DESIRED.area > desired_features(0.02).area
    assert desired_features(BOTTLE.radius, standoff=0.15).area < DESIRED.area
    # Height only places the band: the same features for any object height.
    assert desired_features(BOTTLE.radius, 0.4).area == pytest.approx(DESIRED.area)


def test_zero_error_gives_zero_twist():
    out = servo_twist(DESIRED.u, DESIRED.v, DESIRED.area, DESIRED, K)
    assert np.allclose(out.twist, 0.0) and out.depth_error == pytest.approx(0.0)


def test_twist_moves_the_tool_towards_the_marker():
    right = servo_twist(DESIRED.u + 20, DESIRED.v, DESIRED.area, DESIRED, K).twist
    below = servo_twist(DESIRED.u, DESIRED.v + 20, DESIRED.area, DESIRED, K).twist
    small = servo_twist(DESIRED.u, DESIRED.v, DESIRED.area / 2, DESIRED, K).twist
    large = servo_twist(DESIRED.u, DESIRED.v, DESIRED.area * 2, DESIRED, K).twist
    assert right[0] > 0 and abs(right[1]) < 1e-12 and abs(right[2]) < 1e-12
    assert below[1] > 0 and abs(below[0]) < 1e-12
    assert small[2] > 0 and large[2] < 0  # too far: forward along the tool z; too near: back off
    # Lateral: k * Z * e / f, with Z estimated from the area.
    z_hat = DESIRED.depth * np.sqrt(2.0)
    assert servo_twist(DESIRED.u + 20, DESIRED.v, DESIRED.area / 2, DESIRED, K,
                       ServoParams(max_speed=10.0)).twist[0] == pytest.approx(1.5 * z_hat * 20 / K[0, 0])


def test_no_approach_servoes_lateral_only():
    out = servo_twist(DESIRED.u - 30, DESIRED.v, DESIRED.area / 3, DESIRED, K, approach=False)
    assert out.twist[2] == 0.0 and out.twist[0] < 0 and not out.approach
    assert out.depth_estimate == pytest.approx(DESIRED.depth)


def test_saturation_keeps_direction():
    params = ServoParams(max_speed=0.05)
    out = servo_twist(DESIRED.u + 150, DESIRED.v - 100, DESIRED.area / 9, DESIRED, K, params)
    free = servo_twist(DESIRED.u + 150, DESIRED.v - 100, DESIRED.area / 9, DESIRED, K, ServoParams(max_speed=99.0))
    assert out.saturated and np.linalg.norm(out.twist) == pytest.approx(0.05)
    assert np.allclose(out.twist / np.linalg.norm(out.twist), free.twist / np.linalg.norm(free.twist))


@pytest.mark.parametrize("area", [0.0, -1.0, float("nan"), float("inf")])
def test_invalid_area_gives_zero_twist(area):
    out = servo_twist(100.0, 100.0, area, DESIRED, K)
    assert np.array_equal(out.twist, np.zeros(3)) and np.all(np.isfinite(out.twist))


def test_camera_rotation_maps_twist_into_the_tool_frame():
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # camera turned 90 deg about z
    out = servo_twist(DESIRED.u + 20, DESIRED.v, DESIRED.area, DESIRED, K, R_tool_camera=R)
    assert out.twist[1] > 0 and abs(out.twist[0]) < 1e-12


def test_servo_through_camera_and_detector_converges_kinematically():
    """Render -> detect -> servo -> move the tool by the twist (an ideal arm), at 20 Hz.

    Start 5 cm lateral, 3 cm vertical and 10 cm in depth from the pre-grasp pose; the tool must
    end within 5 mm laterally and 1 cm in depth, and the error must shrink steadily.
    """
    goal = pregrasp_tool_pose(CENTRE, 0.0)
    T_tool = goal.copy()
    T_tool[:3, 3] += goal[:3, :3] @ np.array([0.05, -0.03, -0.10])
    rng = np.random.default_rng(3)
    dt = 0.05
    errors = []
    for _ in range(80):
        found = detect_marker(render_camera(SCENARIO, {}, T_tool @ camera_in_tool(), rng))
        assert found.visible
        out = servo_twist(found.u, found.v, found.area, DESIRED, K, approach=not found.touches_border)
        T_tool[:3, 3] += T_tool[:3, :3] @ out.twist * dt
        errors.append(goal[:3, :3].T @ (T_tool[:3, 3] - goal[:3, 3]))
    errors = np.array(errors)
    final = errors[-1]
    assert np.hypot(final[0], final[1]) < 0.005 and abs(final[2]) < 0.01
    norms = np.linalg.norm(errors, axis=1)
    assert all(b < a + 1e-4 for a, b in zip(norms[:40], norms[1:41]))  # no overshoot while converging


from hypothesis import given, settings, strategies as st  # noqa: E402

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(u=st.one_of(finite, st.just(float("nan"))), v=finite, area=st.one_of(st.floats(-10, 1e7), st.just(float("nan"))),
       approach=st.booleans(), max_speed=st.floats(0.001, 1.0))
def test_twist_is_always_finite_and_within_the_speed_limit(u, v, area, approach, max_speed):
    out = servo_twist(u, v, area, DESIRED, K, ServoParams(max_speed=max_speed), approach=approach)
    assert out.twist.shape == (3,) and np.all(np.isfinite(out.twist))
    assert np.linalg.norm(out.twist) <= max_speed * (1 + 1e-9)
