"""EKF line update and its Mahalanobis gate."""

from __future__ import annotations

import math

import numpy as np

from services.localization.ekf import CHI2_2DOF_99, update_with_line
from services.localization.lines import map_lines_from_segments, predict_line

RIGHT_WALL = map_lines_from_segments(np.array([[[8.0, 0.0], [8.0, 6.0]]]))[0]
R = np.diag([0.005**2, math.radians(0.3) ** 2])


def test_measurement_at_the_true_pose_pulls_the_estimate_and_shrinks_the_covariance():
    truth = np.array([3.0, 2.0, 0.1])
    z, _ = predict_line(truth, RIGHT_WALL)
    prior = truth + np.array([0.08, 0.03, math.radians(1.5)])
    P = np.diag([0.1**2, 0.1**2, math.radians(3) ** 2])
    up = update_with_line(prior, P, z, R, RIGHT_WALL)
    assert up.accepted and up.mahalanobis2 < CHI2_2DOF_99
    # a vertical wall observes x and theta
    assert abs(up.mean[0] - truth[0]) < 0.01
    assert abs(up.mean[2] - truth[2]) < math.radians(0.5)
    assert up.cov[0, 0] < P[0, 0] and up.cov[2, 2] < P[2, 2]
    assert np.all(np.linalg.eigvalsh(up.cov) > 0)
    np.testing.assert_allclose(up.cov, up.cov.T)


def test_gross_outlier_is_rejected_and_leaves_the_state():
    mean = np.array([3.0, 2.0, 0.0])
    P = np.diag([0.02**2, 0.02**2, math.radians(1) ** 2])
    z, _ = predict_line(mean, RIGHT_WALL)
    up = update_with_line(mean, P, z + np.array([0.5, 0.0]), R, RIGHT_WALL)
    assert not up.accepted
    assert up.mahalanobis2 > CHI2_2DOF_99
    np.testing.assert_array_equal(up.mean, mean)
    np.testing.assert_array_equal(up.cov, P)
    np.testing.assert_allclose(up.innovation, [0.5, 0.0], atol=1e-12)


def test_angle_innovation_is_wrapped():
    mean = np.array([3.0, 2.0, math.pi - 0.01])  # facing away from the right wall: α near ±π
    P = np.diag([0.05**2, 0.05**2, math.radians(2) ** 2])
    truth = mean + np.array([0.0, 0.0, 0.02])  # across the ±π seam
    z, _ = predict_line(truth, RIGHT_WALL)
    up = update_with_line(mean, P, z, R, RIGHT_WALL)
    assert up.accepted
    assert abs(up.innovation[1]) < 0.05
    assert abs(math.remainder(up.mean[2] - truth[2], 2 * math.pi)) < math.radians(0.5)
