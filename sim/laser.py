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
    origin = np.asarray(pose_xy, dtype=float).reshape(2)
    beam = float(heading) + np.asarray(angles, dtype=float).reshape(-1)
    dx, dy = np.cos(beam), np.sin(beam)  # (N,)
    best = np.full(beam.shape, float(range_max))

    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    if seg.shape[0]:
        best = np.minimum(best, _segment_hits(origin, dx, dy, seg))
    circ = np.asarray(circles, dtype=float).reshape(-1, 3)
    if circ.shape[0]:
        best = np.minimum(best, _circle_hits(origin, dx, dy, circ))
    return best


def _segment_hits(origin: np.ndarray, dx: np.ndarray, dy: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Nearest hit distance (N,) over all segments, inf where none.

    Solves origin + t d = a + s e with Cramer's rule for all (beam, segment) pairs.
    """
    a = seg[:, 0, :] - origin  # (M, 2) segment start relative to the origin
    e = seg[:, 1, :] - seg[:, 0, :]  # (M, 2)
    denom = dx[:, None] * e[None, :, 1] - dy[:, None] * e[None, :, 0]  # cross(d, e), (N, M)
    cross_ae = a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0]  # (M,)
    cross_ad = a[None, :, 0] * dy[:, None] - a[None, :, 1] * dx[:, None]  # (N, M)
    parallel = np.abs(denom) < 1e-12
    safe = np.where(parallel, 1.0, denom)
    t = cross_ae[None, :] / safe
    s = cross_ad / safe
    valid = ~parallel & (t > _T_MIN) & (s >= 0.0) & (s <= 1.0)
    return np.where(valid, t, np.inf).min(axis=1)


def _circle_hits(origin: np.ndarray, dx: np.ndarray, dy: np.ndarray, circ: np.ndarray) -> np.ndarray:
    """Nearest hit distance (N,) over all circles, inf where none.

    |origin + t d - c|^2 = r^2 with |d| = 1: t = -b -/+ sqrt(b^2 - c0).
    """
    oc = origin[None, :] - circ[:, :2]  # (K, 2)
    b = dx[:, None] * oc[None, :, 0] + dy[:, None] * oc[None, :, 1]  # d . (o - c), (N, K)
    c0 = (oc**2).sum(axis=1) - circ[:, 2] ** 2  # (K,)
    disc = b * b - c0[None, :]
    root = np.sqrt(np.maximum(disc, 0.0))
    near = -b - root
    far = -b + root
    t = np.where(near > _T_MIN, near, far)
    valid = (disc >= 0.0) & (t > _T_MIN)
    return np.where(valid, t, np.inf).min(axis=1)
