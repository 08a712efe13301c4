"""Scan -> obstacles (clearance from the footprint, world direction, 5-degree sectors)."""

import math

import numpy as np
import pytest

from services.platform_control.exceptions import ScanError
from services.platform_control.obstacles import scan_to_obstacles
from shared import robot

LX = robot.LASER_MOUNT[0]
R = robot.FOOTPRINT_RADIUS


def _scan(n=181, fill=8.0):
    return np.full(n, fill), -math.pi / 2, math.pi / (n - 1), 8.0


def test_single_return_by_hand():
    ranges, amin, inc, rmax = _scan()
    ranges[90] = 1.0  # straight ahead: point at x = LX + 1 in the platform frame
    obs = scan_to_obstacles(ranges, amin, inc, rmax, theta=0.7)
    assert obs.d == pytest.approx([LX + 1.0 - R])
    assert obs.psi == pytest.approx([0.7])
    ranges[90], ranges[180] = 8.0, 2.0  # to the left (+90 deg of the laser): point (LX, 2)
    obs = scan_to_obstacles(ranges, amin, inc, rmax, theta=0.0)
    assert obs.d == pytest.approx([math.hypot(LX, 2.0) - R])
    assert obs.psi == pytest.approx([math.atan2(2.0, LX)])


def test_no_return_means_no_obstacle():
    obs = scan_to_obstacles(*_scan(), theta=0.0)
    assert obs.d.size == 0 and obs.psi.size == 0


def test_one_obstacle_per_sector_with_its_closest_point():
    ranges, amin, inc, rmax = _scan(361)  # 0.5 degree: 10 beams a 5 degree sector
    ranges[:] = 3.0
    ranges[37] = 1.0
    obs = scan_to_obstacles(ranges, amin, inc, rmax, theta=0.0)
    assert obs.d.size == 37  # ceil(361 / 10)
    assert obs.d.min() == pytest.approx(float(np.hypot(LX + math.cos(amin + 37 * inc), math.sin(amin + 37 * inc))) - R)
    # same wall at 1 degree resolution gives the same number of sector obstacles (within rounding)
    ranges2, amin2, inc2, _ = _scan(181)
    ranges2[:] = 3.0
    assert scan_to_obstacles(ranges2, amin2, inc2, rmax, 0.0).d.size == 37


def test_inside_the_footprint_is_clearance_zero():
    ranges, amin, inc, rmax = _scan()
    ranges[90] = 0.05  # 0.30 m from the origin < R
    assert scan_to_obstacles(ranges, amin, inc, rmax, 0.0).d == pytest.approx([0.0])


def test_bad_scan_raises():
    ranges, amin, inc, rmax = _scan()
    ranges[3] = np.nan
    with pytest.raises(ScanError):
        scan_to_obstacles(ranges, amin, inc, rmax, 0.0)
    with pytest.raises(ScanError):
        scan_to_obstacles(np.ones(5), amin, 0.0, rmax, 0.0)
