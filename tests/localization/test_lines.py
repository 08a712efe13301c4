"""Line extraction (wide gate → RWHT → narrow gate → LSQ) on synthetic noisy scans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localization.exceptions import MapError, ScanError
from services.localization.lines import (
    ExtractionParams,
    extract_line,
    fit_line_lsq,
    map_lines_from_segments,
    predict_line,
    range_weighted_hough,
    scan_points,
)
from shared.robot import LASER_MOUNT
from tests.localization.simdrive import noisy_scan

ROOM = np.array([[[0, 0], [8, 0]], [[8, 0], [8, 6]], [[8, 6], [0, 6]], [[0, 6], [0, 0]]], dtype=float)
LINES = map_lines_from_segments(ROOM)
MOUNT = np.array(LASER_MOUNT[:2])
PARAMS = ExtractionParams()
# Tolerances of one extracted line at up to 8 m with 1 cm range noise (measured spread is ~1-3 mm, 0.05°).
RHO_TOL = 0.01  # m
ALPHA_TOL = math.radians(0.5)


def points_of(scan):
    return scan_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_max, MOUNT)


def test_map_lines_normal_form():
    assert [round(ln.rho, 9) for ln in LINES] == [0.0, 8.0, 6.0, 0.0]
    ln = map_lines_from_segments(np.array([[[1.0, 3.0], [3.0, 1.0]]]))[0]
    assert ln.rho == pytest.approx(math.sqrt(8.0))
    assert ln.alpha == pytest.approx(math.pi / 4)


def test_map_errors():
    with pytest.raises(MapError):
        map_lines_from_segments(np.zeros((0, 2, 2)))
    with pytest.raises(MapError):
        map_lines_from_segments(np.array([[[1.0, 1.0], [1.0, 1.01]]]))


def test_predicted_line_contains_the_transformed_wall_and_H_is_its_derivative():
    pose = np.array([2.0, 1.5, 0.6])
    line = map_lines_from_segments(np.array([[[1.0, 5.0], [7.0, 4.0]]]))[0]
    z, H = predict_line(pose, line)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for q in (line.start, line.end):
        d = q - pose[:2]
        p = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        assert p @ [math.cos(z[1]), math.sin(z[1])] == pytest.approx(z[0])
    assert z[0] >= 0
    eps = 1e-6
    for j in range(3):
        dp = np.zeros(3)
        dp[j] = eps
        num = (predict_line(pose + dp, line)[0] - predict_line(pose - dp, line)[0]) / (2 * eps)
        np.testing.assert_allclose(num, H[:, j], atol=1e-6)


def test_scan_points_drop_no_returns_and_refuse_bad_scans():
    ranges = np.array([1.0, 8.0, 2.0, 0.0, np.nan])
    pts = scan_points(ranges, -0.1, 0.05, 8.0, MOUNT)
    assert list(pts.beam) == [0, 2]
    np.testing.assert_allclose(pts.xy[0], MOUNT + [math.cos(-0.1), math.sin(-0.1)])
    with pytest.raises(ScanError):
        scan_points(np.zeros((2, 3)), 0.0, 0.1, 8.0, MOUNT)
    with pytest.raises(ScanError):
        scan_points(np.ones(5), 0.0, -0.1, 8.0, MOUNT)


def test_lsq_fit_exact_points():
    t = np.linspace(-1.0, 2.0, 30)
    alpha, rho = 2.0, 1.5
    n, d = np.array([math.cos(alpha), math.sin(alpha)]), np.array([-math.sin(alpha), math.cos(alpha)])
    fit = fit_line_lsq(rho * n + t[:, None] * d, 0.01)
    assert fit.rho == pytest.approx(rho, abs=1e-9)
    assert fit.alpha == pytest.approx(alpha, abs=1e-9)
    assert fit.n == 30 and fit.rms < 1e-9
    with pytest.raises(ScanError):
        fit_line_lsq(np.zeros((2, 2)), 0.01)


def test_lsq_covariance_is_consistent():
    # Normalised squared error of (ρ, α) over many noisy fits averages 2 (chi-square, 2 dof).
    rng = np.random.default_rng(5)
    alpha, rho = 0.3, 3.0
    n, d = np.array([math.cos(alpha), math.sin(alpha)]), np.array([-math.sin(alpha), math.cos(alpha)])
    t = np.linspace(0.5, 3.5, 60)  # centroid off the foot point: exercises the ρ–α correlation
    nis = []
    for _ in range(400):
        pts = rho * n + t[:, None] * d + rng.normal(0.0, 0.01, (60, 1)) * n
        fit = fit_line_lsq(pts, 0.001)
        e = np.array([fit.rho - rho, fit.alpha - alpha])
        nis.append(e @ np.linalg.solve(fit.cov, e))
    assert 1.7 < np.mean(nis) < 2.3


def test_rwht_finds_the_line_among_clutter():
    rng = np.random.default_rng(1)
    alpha, rho = 0.1, 4.0
    n, d = np.array([math.cos(alpha), math.sin(alpha)]), np.array([-math.sin(alpha), math.cos(alpha)])
    line_pts = rho * n + np.linspace(-2, 2, 40)[:, None] * d
    clutter = rng.uniform([3.5, -2.0], [4.5, 2.0], (25, 2))
    pts = np.vstack([line_pts, clutter])
    r = np.hypot(pts[:, 0], pts[:, 1])
    rho_h, alpha_h, score = range_weighted_hough(pts, r, 0.05, math.radians(8), 4.1, 0.5, math.radians(0.5), 0.02)
    assert rho_h == pytest.approx(rho, abs=0.02)
    assert alpha_h == pytest.approx(alpha, abs=math.radians(0.5))
    assert score > 0.8 * r[:40].sum()


@pytest.mark.parametrize("pose", [(1.0, 3.0, 0.0), (4.5, 1.6, -0.7), (6.0, 4.5, 2.4)])
def test_walls_extracted_within_tolerance(pose):
    pose = np.array(pose)
    rng = np.random.default_rng(11)
    cov = np.diag([0.05**2, 0.05**2, math.radians(2) ** 2])
    found = 0
    for trial in range(5):
        pts = points_of(noisy_scan(pose, ROOM, np.zeros((0, 3)), rng))
        for line in LINES:
            ex = extract_line(pts, pose, cov, line, PARAMS)
            if ex.fit is None:
                continue
            z, _ = predict_line(pose, line)
            e = np.array([ex.fit.rho - z[0], math.remainder(ex.fit.alpha - z[1], 2 * math.pi)])
            # every feature is within its own covariance (99.9 % chi-square, 2 dof) ...
            assert e @ np.linalg.solve(ex.fit.cov, e) < 13.8
            # ... and a wall seen with 20 points or more is within the stated tolerances
            if ex.fit.n >= 20:
                found += 1
                assert abs(e[0]) < RHO_TOL and abs(e[1]) < ALPHA_TOL
    assert found >= 5 * 2  # at least two walls well in view from every pose


def test_clutter_is_rejected_by_the_gates():
    # A person standing 15 cm from the right wall, a pillar and a box in front of it: the
    # extracted wall is still right, and no narrow-gate point comes from the clutter.
    pose = np.array([5.0, 3.0, 0.0])
    clutter_circles = np.array([[7.6, 3.2, 0.25], [6.5, 1.5, 0.2]])
    box = np.array([[[7.5, 4.3], [7.5, 4.8]], [[7.5, 4.8], [7.8, 4.8]], [[7.8, 4.8], [7.8, 4.3]], [[7.8, 4.3], [7.5, 4.3]]])
    segments = np.vstack([ROOM, box])
    rng = np.random.default_rng(2)
    pts = points_of(noisy_scan(pose, segments, clutter_circles, rng))
    right_wall = LINES[1]
    cov = np.diag([0.05**2, 0.05**2, math.radians(2) ** 2])
    ex = extract_line(pts, pose, cov, right_wall, PARAMS)
    assert ex.fit is not None
    z, _ = predict_line(pose, right_wall)
    assert ex.fit.rho == pytest.approx(z[0], abs=RHO_TOL)
    assert abs(ex.fit.alpha - z[1]) < ALPHA_TOL
    # wide gate saw clutter (the box face 20 cm from the wall, the person), the narrow gate kept only wall points
    assert ex.wide_count > ex.narrow_count
    world_x = pts.xy[:, 0] + pose[0]
    clutter = np.abs(world_x - 8.0) > 0.05  # points not on the wall (person, box face at x = 7.8)
    assert clutter[np.abs(world_x - 8.0) < 1.0].sum() >= 5  # the wide gate region does hold clutter
    assert ex.used.size == ex.narrow_count
    assert not clutter[ex.used].any()
    assert ex.fit.rms < 0.02


def test_invisible_wall_gives_no_feature():
    pose = np.array([4.0, 3.0, 0.0])  # facing +x: the left wall (x = 0) is behind the laser
    pts = points_of(noisy_scan(pose, ROOM, np.zeros((0, 3)), np.random.default_rng(0)))
    ex = extract_line(pts, pose, np.diag([1e-3, 1e-3, 1e-4]), LINES[3], PARAMS)
    assert ex.fit is None and ex.reason == "few_wide"
