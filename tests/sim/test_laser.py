"""cast_scan against analytic distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.laser import cast_scan

NO_CIRCLES = np.zeros((0, 3))
NO_SEGMENTS = np.zeros((0, 2, 2))
LMS_ANGLES = np.deg2rad(np.arange(-90.0, 90.5, 0.5))  # 361 beams, right to left


def test_wall_in_front_follows_rho_over_cos():
    # Wall x = 3 (long), laser at the origin facing +x: r = 3 / cos(angle).
    wall = np.array([[[3.0, -50.0], [3.0, 50.0]]])
    angles = np.deg2rad(np.linspace(-80.0, 80.0, 33))
    r = cast_scan(np.zeros(2), 0.0, angles, wall, NO_CIRCLES, 100.0)
    np.testing.assert_allclose(r, 3.0 / np.cos(angles), rtol=1e-12)


def test_oblique_wall_with_offset_origin_and_heading():
    # Line through (1, 5) with direction 30 deg; laser at (2, 1), heading 90 deg.
    p0 = np.array([1.0, 5.0])
    u = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    wall = np.array([[p0 - 40 * u, p0 + 40 * u]])
    origin = np.array([2.0, 1.0])
    n = np.array([-u[1], u[0]])
    rho = float((p0 - origin) @ n)  # signed distance origin -> line along n
    angles = np.deg2rad(np.linspace(-30.0, 30.0, 13))
    r = cast_scan(origin, math.pi / 2, angles, wall, NO_CIRCLES, 100.0)
    beam = math.pi / 2 + angles
    expected = rho / (np.cos(beam) * n[0] + np.sin(beam) * n[1])
    np.testing.assert_allclose(r, expected, rtol=1e-12)


def test_circle_distance_and_tangent_miss():
    circle = np.array([[5.0, 0.0, 1.0]])
    half_width = math.asin(1.0 / 5.0)  # beams beyond this miss the circle
    angles = np.array([0.0, 0.5 * half_width, half_width * 1.01, -half_width * 1.01])
    r = cast_scan(np.zeros(2), 0.0, angles, NO_SEGMENTS, circle, 8.0)
    assert r[0] == pytest.approx(4.0, abs=1e-12)
    a = angles[1]
    expected = 5.0 * math.cos(a) - math.sqrt(1.0 - (5.0 * math.sin(a)) ** 2)
    assert r[1] == pytest.approx(expected, abs=1e-12)
    assert r[2] == 8.0 and r[3] == 8.0


def test_nearest_hit_wins_and_behind_is_ignored():
    walls = np.array(
        [
            [[4.0, -1.0], [4.0, 1.0]],
            [[-2.0, -1.0], [-2.0, 1.0]],  # behind the laser
        ]
    )
    circle = np.array([[2.0, 0.0, 0.5]])
    r = cast_scan(np.zeros(2), 0.0, np.array([0.0]), walls, circle, 8.0)
    assert r[0] == pytest.approx(1.5)
    r = cast_scan(np.zeros(2), 0.0, np.array([0.0]), walls, NO_CIRCLES, 8.0)
    assert r[0] == pytest.approx(4.0)


def test_no_hit_and_beyond_range_give_range_max():
    wall = np.array([[[3.0, 1.0], [3.0, 2.0]]])  # only covers beams 18..34 deg
    angles = np.deg2rad([0.0, 25.0, 60.0])
    r = cast_scan(np.zeros(2), 0.0, angles, wall, NO_CIRCLES, 8.0)
    assert r[0] == 8.0 and r[2] == 8.0
    assert r[1] == pytest.approx(3.0 / math.cos(math.radians(25.0)))
    far = np.array([[[20.0, -5.0], [20.0, 5.0]]])
    assert cast_scan(np.zeros(2), 0.0, angles, far, NO_CIRCLES, 8.0)[0] == 8.0


def test_origin_inside_circle_hits_far_side():
    r = cast_scan(np.zeros(2), 0.0, np.array([0.0]), NO_SEGMENTS, np.array([[0.5, 0.0, 1.0]]), 8.0)
    assert r[0] == pytest.approx(1.5)


def test_room_scan_points_lie_on_the_walls():
    # Closed 8 x 6 room: every beam hits, and every hit point lies on a wall.
    corners = np.array([[0, 0], [8, 0], [8, 6], [0, 6]], dtype=float)
    walls = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    origin, heading = np.array([2.3, 1.7]), 0.4
    r = cast_scan(origin, heading, LMS_ANGLES, walls, NO_CIRCLES, 20.0)
    assert r.shape == (361,)
    assert np.all(r < 20.0)
    pts = origin + r[:, None] * np.stack([np.cos(heading + LMS_ANGLES), np.sin(heading + LMS_ANGLES)], axis=1)
    on_wall = (
        np.isclose(pts[:, 0], 0) | np.isclose(pts[:, 0], 8) | np.isclose(pts[:, 1], 0) | np.isclose(pts[:, 1], 6)
    )
    assert np.all(on_wall)


def _brute_force(origin, heading, angle, segments, circles, range_max):
    """One beam, one obstacle at a time, in plain Python: the reference for the vectorised caster."""
    d = np.array([math.cos(heading + angle), math.sin(heading + angle)])
    best = range_max
    for a, b in segments:
        e = b - a
        den = d[0] * e[1] - d[1] * e[0]
        if abs(den) < 1e-12:
            continue
        w = a - origin
        t = (w[0] * e[1] - w[1] * e[0]) / den
        s = (w[0] * d[1] - w[1] * d[0]) / den
        if t > 1e-9 and 0.0 <= s <= 1.0:
            best = min(best, t)
    for cx, cy, r in circles:
        oc = origin - np.array([cx, cy])
        bb = d @ oc
        disc = bb * bb - (oc @ oc - r * r)
        if disc < 0:
            continue
        for t in (-bb - math.sqrt(disc), -bb + math.sqrt(disc)):
            if t > 1e-9:
                best = min(best, t)
                break
    return best


def test_random_worlds_match_the_brute_force_reference():
    rng = np.random.default_rng(9)
    for _ in range(20):
        segments = rng.uniform(-5, 5, (rng.integers(0, 12), 2, 2))
        circles = np.column_stack([rng.uniform(-5, 5, (3, 2)), rng.uniform(0.1, 1.0, 3)])[: rng.integers(0, 4)]
        origin, heading = rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi)
        angles = np.linspace(-math.pi / 2, math.pi / 2, 37)
        r = cast_scan(origin, heading, angles, segments, circles, 8.0)
        expected = [_brute_force(origin, heading, a, segments, circles, 8.0) for a in angles]
        np.testing.assert_allclose(r, expected, rtol=1e-9, atol=1e-9)
        assert np.all((r > 0) & (r <= 8.0))
