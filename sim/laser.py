"""Exact 2-D ray casting for the simulated SICK LMS291. Pure math, no noise.

The simulator adds noise and range quantisation on top; the localization tests
use the same caster to build synthetic scans.
"""

from __future__ import annotations

import numpy as np

# Hits closer than this are treated as "behind the origin" (a beam starting on a surface).
_T_MIN = 1e-9


def cast_scan(
    pose_xy: np.ndarray,
    heading: float,
    angles: np.ndarray,
    segments: np.ndarray,
    circles: np.ndarray,
    range_max: float,
) -> np.ndarray:
    """Ranges (N,) of beams from the laser origin against segments and circles.

    Args:
        pose_xy: laser origin in the world (2,) [m].
        heading: laser x axis in the world [rad].
        angles: beam angles in the laser frame (N,) [rad], right to left.
        segments: line segments (M, 2, 2) [[x0, y0], [x1, y1]] [m]; M may be 0.
        circles: circles (K, 3) [cx, cy, r] [m]; K may be 0.
        range_max: range returned for beams that hit nothing within it [m].

    Returns:
        (N,) distance to the nearest hit along each beam, clipped to range_max.
        A beam starting inside a circle hits the circle's far side.
    """
    beam = float(heading) + np.asarray(angles, dtype=float).reshape(-1)
    origin = np.asarray(pose_xy, dtype=float).reshape(1, 2)
    return cast_beams(np.broadcast_to(origin, (beam.size, 2)), beam, segments, circles, range_max)


def cast_beams(origins: np.ndarray, directions: np.ndarray, segments: np.ndarray, circles: np.ndarray,
               range_max: float) -> np.ndarray:
    """Ranges (N,) of beams each from its own origin (N, 2) [m] along its world direction (N,) [rad].

    One vectorised pass over every (beam, segment) and (beam, circle) pair: a scan swept while the
    robot moves (beams cast from where the laser was when each was taken) costs one call.
    """
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    beam = np.asarray(directions, dtype=float).reshape(-1)
    dx, dy = np.cos(beam), np.sin(beam)  # (N,)
    best = np.full(beam.shape, float(range_max))

    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    if seg.shape[0]:
        best = np.minimum(best, _segment_hits(origins, dx, dy, seg))
    circ = np.asarray(circles, dtype=float).reshape(-1, 3)
    if circ.shape[0]:
        best = np.minimum(best, _circle_hits(origins, dx, dy, circ))
    return best


def _segment_hits(origins: np.ndarray, dx: np.ndarray, dy: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Nearest hit distance (N,) over all segments, inf where none.

    Solves origin + t d = a + s e with Cramer's rule for all (beam, segment) pairs.
    """
    ax = seg[None, :, 0, 0] - origins[:, None, 0]  # (N, M) segment start relative to each beam's origin
    ay = seg[None, :, 0, 1] - origins[:, None, 1]
    e = seg[:, 1, :] - seg[:, 0, :]  # (M, 2)
    denom = dx[:, None] * e[None, :, 1] - dy[:, None] * e[None, :, 0]  # cross(d, e), (N, M)
    cross_ae = ax * e[None, :, 1] - ay * e[None, :, 0]  # (N, M)
    cross_ad = ax * dy[:, None] - ay * dx[:, None]  # (N, M)
    parallel = np.abs(denom) < 1e-12
    safe = np.where(parallel, 1.0, denom)
    t = cross_ae / safe
    s = cross_ad / safe
    valid = ~parallel & (t > _T_MIN) & (s >= 0.0) & (s <= 1.0)
    return np.where(valid, t, np.inf).min(axis=1)


def _circle_hits(origins: np.ndarray, dx: np.ndarray, dy: np.ndarray, circ: np.ndarray) -> np.ndarray:
    """Nearest hit distance (N,) over all circles, inf where none.

    |origin + t d - c|^2 = r^2 with |d| = 1: t = -b -/+ sqrt(b^2 - c0).
    """
    ocx = origins[:, None, 0] - circ[None, :, 0]  # (N, K)
    ocy = origins[:, None, 1] - circ[None, :, 1]
    b = dx[:, None] * ocx + dy[:, None] * ocy  # d . (o - c), (N, K)
    c0 = (ocx**2 + ocy**2) - circ[None, :, 2] ** 2  # (N, K)
    disc = b * b - c0
    root = np.sqrt(np.maximum(disc, 0.0))
    near = -b - root
    far = -b + root
    t = np.where(near > _T_MIN, near, far)
    valid = (disc >= 0.0) & (t > _T_MIN)
    return np.where(valid, t, np.inf).min(axis=1)
