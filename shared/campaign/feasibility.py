"""Is a scenario doable at all? A flood fill over the map inflated by the platform footprint.

A generated scenario is written only when the start, the stand point in front of every pick and
every place, and the whole way between them are connected through free space at least
``FOOTPRINT_RADIUS + FEASIBILITY_MARGIN`` from every wall and obstacle, i.e. through passages wider
than the footprint plus twice that margin. So an impossible case never counts as a robot failure.
Pure geometry: arrays in, arrays out.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from shared import robot
from shared.scenario import Obstacle, Scenario

FEASIBILITY_MARGIN = 0.05  # m, beyond the footprint radius, on each side of a passage
GRID_RESOLUTION = 0.05  # m, cell side of the flood-fill grid
# The platform origin stands this far from a surface edge to work on it (footprint + the object's reach margin).
STAND_DISTANCE = robot.FOOTPRINT_RADIUS + 0.10  # m


def footprint_distances(ob: Obstacle, pts: np.ndarray) -> np.ndarray:
    """Signed distance (N,) from floor points pts (N, 2) to an obstacle's footprint, negative inside."""
    d = pts - ob.center
    if ob.shape == "circle":
        return np.linalg.norm(d, axis=1) - ob.radius
    c, s = math.cos(ob.yaw), math.sin(ob.yaw)
    local = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
    q = np.abs(local) - ob.size / 2.0
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


def segment_distances(a: np.ndarray, b: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance (N,) from points pts (N, 2) to the segment a-b."""
    ab = b - a
    t = np.clip(((pts - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(pts - (a + t[:, None] * ab), axis=1)


def clearance(sc: Scenario, pts: np.ndarray) -> np.ndarray:
    """Distance (N,) from each point to the nearest wall or static obstacle (negative inside an obstacle)."""
    out = np.full(len(pts), np.inf)
    for ob in sc.obstacles:
        out = np.minimum(out, footprint_distances(ob, pts))
    for w in sc.walls:
        out = np.minimum(out, segment_distances(w.start, w.end, pts))
    return out


class Grid(NamedTuple):
    """The flood fill's result: labels (ny, nx) of connected free cells (0 = blocked), origin (2,), resolution m."""

    labels: np.ndarray
    origin: np.ndarray
    resolution: float

    def label_at(self, p) -> int:
        i, j = self.cell(p)
        if not (0 <= i < self.labels.shape[0] and 0 <= j < self.labels.shape[1]):
            return 0
        return int(self.labels[i, j])

    def cell(self, p) -> tuple[int, int]:
        return (int(round((p[1] - self.origin[1]) / self.resolution)), int(round((p[0] - self.origin[0]) / self.resolution)))


def free_space(sc: Scenario, inflation: float = robot.FOOTPRINT_RADIUS + FEASIBILITY_MARGIN,
               resolution: float = GRID_RESOLUTION) -> Grid:
    """Label the connected regions where the platform origin can be (clearance > inflation)."""
    corners = [w.start for w in sc.walls] + [w.end for w in sc.walls]
    if not corners:
        raise ValueError("the feasibility check needs walls around the room")
    lo, hi = np.min(corners, axis=0), np.max(corners, axis=0)
    xs = np.arange(lo[0], hi[0] + resolution / 2, resolution)
    ys = np.arange(lo[1], hi[1] + resolution / 2, resolution)
    gx, gy = np.meshgrid(xs, ys)
    free = np.ones(gx.shape, dtype=bool)
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    for w in sc.walls:
        free &= segment_distances(w.start, w.end, cells).reshape(gx.shape) > inflation
    for ob in sc.obstacles:
        # only the cells within the obstacle's bounding circle plus the inflation can be blocked by it
        reach = (ob.radius if ob.shape == "circle" else float(np.linalg.norm(ob.size)) / 2.0) + inflation
        j0, j1 = np.searchsorted(xs, [ob.center[0] - reach, ob.center[0] + reach])
        i0, i1 = np.searchsorted(ys, [ob.center[1] - reach, ob.center[1] + reach])
        if i1 <= i0 or j1 <= j0:
            continue
        window = np.column_stack([gx[i0:i1, j0:j1].ravel(), gy[i0:i1, j0:j1].ravel()])
        free[i0:i1, j0:j1] &= footprint_distances(ob, window).reshape(i1 - i0, j1 - j0) > inflation
    labels, _ = ndimage.label(free)  # 4-connected: no squeezing diagonally between two blocked cells
    return Grid(labels, lo, resolution)


class Feasibility(NamedTuple):
    """ok when every point in ``points`` is reachable from the start; ``unreachable`` names the others."""

    ok: bool
    unreachable: list[str]


def check_reachable(sc: Scenario, points: dict[str, np.ndarray]) -> Feasibility:
    """Are the named floor points (stand points in front of picks and places) reachable from the start?"""
    grid = free_space(sc)
    start = grid.label_at(sc.robot.start[:2])
    if start == 0:
        return Feasibility(False, ["start"])
    missing = [name for name, p in points.items() if grid.label_at(p) != start]
    return Feasibility(not missing, missing)
