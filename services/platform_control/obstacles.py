"""Turning a laser scan into the obstacles of Eq. 15–16: clearance d_obs,i and world direction psi_i.

Pure math. Each beam that hits something (range < range_max) gives a point in the platform frame
(the laser sits at ``LASER_MOUNT``). Its distance is measured from the platform origin and the
footprint radius (``FOOTPRINT_RADIUS``) is subtracted, so d_obs,i is the clearance the robot
actually has; its direction is the bearing from the platform origin, in the world frame.

Clustering: beams are grouped into sectors of consecutive beams spanning ``sector_width``
(5 degrees by default: 10 beams at 0.5 degrees, 5 at 1 degree) and each sector contributes its
closest point. Using every beam would make Eq. 17's sums scale with the scan resolution (a wall
would weigh 361 obstacles at 0.5 degrees but 181 at 1 degree); one point per sector keeps the
repellor strength independent of the laser mode while still resolving a 1.3 m gap at 6 m.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from services.platform_control.exceptions import ScanError
from shared import robot


class Obstacles(NamedTuple):
    """d (N,) clearance from the footprint [m] (>= 0); psi (N,) world direction [rad];
    bearing (N,) direction relative to the platform heading [rad]."""

    d: np.ndarray
    psi: np.ndarray
    bearing: np.ndarray


def scan_points(ranges: np.ndarray, angle_min: float, angle_increment: float) -> tuple[np.ndarray, np.ndarray]:
    """Beam end points (x, y) in the platform frame, each (N,)."""
    angles = angle_min + angle_increment * np.arange(ranges.shape[0])
    lx, ly = robot.LASER_MOUNT[0], robot.LASER_MOUNT[1]
    return lx + ranges * np.cos(angles), ly + ranges * np.sin(angles)


# A return farther than this (plus 3 % of its range) from both neighbours is a speckle: dust, a
# reflection (shorter than both), or a mixed pixel on a depth edge (between the two surfaces). The
# LMS291 has about 1 % of the first and many of the last. One beam alone is not an obstacle.
SPECKLE_GAP = 0.05  # m


def despeckle(ranges: np.ndarray, range_max: float) -> np.ndarray:
    """ranges (N,) with returns isolated in range from both neighbours turned into no-returns (range_max).
    Thin things seen by a single beam only (under 2 beams wide: 3.5 cm at 2 m with 1° beams) are not
    kept; a mixed pixel floating in the free space behind an edge is not remembered as an obstacle."""
    r = np.asarray(ranges, dtype=float)
    if r.size < 3:
        return r
    tol = _speckle_tolerance(r)
    isolated = (np.abs(r[:-2] - r[1:-1]) > tol) & (np.abs(r[2:] - r[1:-1]) > tol) & (r[1:-1] < range_max - 1e-6)
    out = r.copy()
    out[1:-1][isolated] = range_max
    return out


def without_spikes(ranges: np.ndarray, range_max: float) -> np.ndarray:
    """ranges with single-beam spikes (a return nearer or farther than both neighbours by more than the
    speckle gap: an outlier, dust) turned into no-returns. Unlike ``despeckle`` it keeps a return that
    lies between its neighbours, so a wall seen at a grazing angle stays whole (the route layer's filter)."""
    r = np.asarray(ranges, dtype=float)
    if r.size < 3:
        return r
    tol = _speckle_tolerance(r)
    lo, hi = np.minimum(r[:-2], r[2:]), np.maximum(r[:-2], r[2:])
    spike = ((r[1:-1] < lo - tol) | (r[1:-1] > hi + tol)) & (r[1:-1] < range_max - 1e-6)
    out = r.copy()
    out[1:-1][spike] = range_max
    return out


def between_neighbours(ranges: np.ndarray, range_max: float) -> np.ndarray:
    """Mask (N,) of inner returns strictly between their two neighbours' ranges and farther than the
    speckle gap from both: what a mixed pixel on a depth edge looks like (the spot straddles a near
    and a far surface and reports a range anywhere between them; the LMS291 gives one at about half
    its depth edges), and also a surface seen so obliquely that one beam's point stands that far
    from the next. Neither is a place the route layer should remember as an obstacle."""
    r = np.asarray(ranges, dtype=float)
    mask = np.zeros(r.shape, bool)
    if r.size < 3:
        return mask
    tol = _speckle_tolerance(r)
    lo, hi = np.minimum(r[:-2], r[2:]), np.maximum(r[:-2], r[2:])
    echo = r < range_max - 1e-6
    inner = r[1:-1]
    mask[1:-1] = (inner > lo + tol) & (inner < hi - tol) & echo[1:-1] & echo[:-2] & echo[2:]
    return mask


def _speckle_tolerance(r: np.ndarray) -> np.ndarray:
    """How far an inner return (r[1:-1]) may stand from a neighbour before it counts as isolated."""
    return SPECKLE_GAP + 0.03 * r[1:-1]


def scan_to_obstacles(ranges, angle_min: float, angle_increment: float, range_max: float, theta: float,
                      sector_width: float = math.radians(5.0)) -> Obstacles:
    """Obstacles (one per sector of beams, see module docstring) from a scan taken at heading theta.

    Raises:
        ScanError: a non-finite range or a non-positive increment (the caller stops the robot).
    """
    ranges = np.asarray(ranges, dtype=float)
    if ranges.ndim != 1 or not np.isfinite(ranges).all():
        raise ScanError("scan ranges must be a finite 1-D array")
    if not (angle_increment > 0.0 and math.isfinite(angle_min) and math.isfinite(theta)):
        raise ScanError(f"bad scan geometry: angle_min {angle_min}, increment {angle_increment}, theta {theta}")
    px, py = scan_points(ranges, angle_min, angle_increment)
    clearance = np.maximum(np.hypot(px, py) - robot.FOOTPRINT_RADIUS, 0.0)
    clearance[ranges >= range_max - 1e-6] = np.inf  # no return: nothing there
    k = max(1, int(round(sector_width / angle_increment)))
    m = -(-clearance.shape[0] // k)
    padded = np.full(m * k, np.inf)
    padded[: clearance.shape[0]] = clearance
    rows = padded.reshape(m, k)
    idx = rows.argmin(axis=1) + k * np.arange(m)
    keep = np.isfinite(padded[idx])
    idx = idx[keep]
    bearing = np.arctan2(py[idx], px[idx])
    return Obstacles(clearance[idx], theta + bearing, bearing)
