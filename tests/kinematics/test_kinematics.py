"""Forward kinematics against hand-computed poses, Jacobian against finite differences."""

import math

import numpy as np
import pytest

from shared import robot
from shared.geometry import rotation_log
from shared.kinematics import (
    ACCEL_LIMITS,
    JOINT_LIMITS,
    VELOCITY_LIMITS,
    jacobian,
    joint_frames,
    point_jacobian,
    tool_pose,
    tool_pose_and_jacobian,
)

UPPER_ARM = 0.4
FOREARM_TO_TOOL = 0.39 + 0.078 + robot.TOOL_OFFSET  # joint 4 to tool centre point
SHOULDER_TO_TOOL = UPPER_ARM + FOREARM_TO_TOOL  # joint 2 to tool centre point


def test_limits_match_the_data_sheet():
    assert JOINT_LIMITS.shape == VELOCITY_LIMITS.shape == ACCEL_LIMITS.shape == (7,)
    assert math.degrees(JOINT_LIMITS[1]) == pytest.approx(120.0)
    assert math.degrees(VELOCITY_LIMITS[4]) == pytest.approx(204.0)
    assert ACCEL_LIMITS[0] == pytest.approx(robot.JOINT_ACCEL_LIMITS[0])


def test_zero_configuration_points_the_tool_straight_up():
    T = tool_pose(np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 0.3105 + 0.4 + 0.39 + 0.078 + robot.TOOL_OFFSET], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_joint_2_tilts_the_whole_arm_about_minus_y():
    # Joint 2 axis at q = 0 is -y at the shoulder height 0.3105; +90 deg lays the arm along -x.
    q = np.zeros(7)
    q[1] = math.pi / 2
    np.testing.assert_allclose(tool_pose(q)[:3, 3], [-SHOULDER_TO_TOOL, 0.0, 0.3105], atol=1e-12)
    q[1] = 0.3
    expected = [-SHOULDER_TO_TOOL * math.sin(0.3), 0.0, 0.3105 + SHOULDER_TO_TOOL * math.cos(0.3)]
    np.testing.assert_allclose(tool_pose(q)[:3, 3], expected, atol=1e-12)


def test_joint_4_bends_the_elbow_about_plus_y():
    # Joint 4 axis at q = 0 is +y at the elbow height 0.3105 + 0.4; +90 deg points the tool along +x.
    q = np.zeros(7)
    q[3] = math.pi / 2
    T = tool_pose(q)
    np.testing.assert_allclose(T[:3, 3], [FOREARM_TO_TOOL, 0.0, 0.7105], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)


def test_joint_1_turns_the_bent_arm_about_z():
    q = np.zeros(7)
    q[0], q[1] = math.pi / 2, math.pi / 2
    np.testing.assert_allclose(tool_pose(q)[:3, 3], [0.0, -SHOULDER_TO_TOOL, 0.3105], atol=1e-12)


def test_joint_7_spins_the_tool_about_its_approach_axis():
    q = np.zeros(7)
    q[6] = 0.7
    T = tool_pose(q)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(rotation_log(T[:3, :3]), [0.0, 0.0, 0.7], atol=1e-12)


def test_frames_stack_has_base_flange_and_tool():
    q = np.random.default_rng(0).uniform(-1, 1, 7)
    F = joint_frames(q)
    assert F.shape == (9, 4, 4)
    np.testing.assert_allclose(F[0], np.eye(4))
    np.testing.assert_allclose(F[8][:3, 3], F[7][:3, 3] + robot.TOOL_OFFSET * F[7][:3, 2], atol=1e-12)
    for T in F:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def _numeric_jacobian(q, eps=1e-6):
    J = np.zeros((6, 7))
    T0 = tool_pose(q)
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        Tp, Tm = tool_pose(q + dq), tool_pose(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
        # Angular velocity in the base frame: log(R(q+dq) R(q-dq)^T) / (2 eps)
        J[3:, i] = rotation_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * eps)
    return J, T0


@pytest.mark.parametrize("seed", range(8))
def test_jacobian_matches_finite_differences(seed):
    q = np.random.default_rng(seed).uniform(-JOINT_LIMITS, JOINT_LIMITS)
    J_num, _ = _numeric_jacobian(q)
    np.testing.assert_allclose(jacobian(q), J_num, atol=1e-7)


def test_fast_path_equals_separate_calls():
    q = np.random.default_rng(42).uniform(-1, 1, 7)
    T, J = tool_pose_and_jacobian(q)
    np.testing.assert_array_equal(T, tool_pose(q))
    np.testing.assert_array_equal(J, jacobian(q))


def test_point_jacobian_of_the_elbow_ignores_later_joints():
    q = np.random.default_rng(3).uniform(-1, 1, 7)
    F = joint_frames(q)
    elbow = F[3][:3, 3]
    Jp = point_jacobian(F, 3, elbow)
    assert np.all(Jp[:, 3:] == 0.0)
    eps = 1e-6
    for i in range(3):
        dq = np.zeros(7)
        dq[i] = eps
        num = (joint_frames(q + dq)[3][:3, 3] - joint_frames(q - dq)[3][:3, 3]) / (2 * eps)
        np.testing.assert_allclose(Jp[:, i], num, atol=1e-7)


def test_wrong_shape_is_rejected():
    with pytest.raises(ValueError, match="shape"):
        tool_pose(np.zeros(6))


def test_frames_and_jacobian_match_the_single_calls():
    from shared.kinematics import frames_and_jacobian

    q = np.random.default_rng(9).uniform(-1, 1, 7)
    F, J = frames_and_jacobian(q)
    np.testing.assert_array_equal(F, joint_frames(q))
    np.testing.assert_array_equal(J, jacobian(q))


def test_tool_jacobian_equals_the_point_jacobian_of_the_tool():
    # frames_and_jacobian writes the tool Jacobian out on floats; point_jacobian is the numpy form.
    from shared.kinematics import frames_and_jacobian

    for q in np.random.default_rng(11).uniform(-JOINT_LIMITS, JOINT_LIMITS, (20, 7)):
        F, J = frames_and_jacobian(q)
        np.testing.assert_allclose(J[:3], point_jacobian(F, 8, F[8][:3, 3]), rtol=0, atol=1e-14)
        np.testing.assert_array_equal(J[3:], F[:7, :3, 2].T)
