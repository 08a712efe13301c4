"""A grid over the map: the clearance of every cell to the walls and static obstacles.

A cell is free for the platform when its clearance (distance from its centre to the nearest
wall or obstacle footprint) is at least the inflation radius, the footprint radius plus a
margin: a route through free cells keeps the whole footprint that margin away from the map.
Extra blocked cells (laser points not in the map, places marked by a recovery) are kept in a
separate layer, ``blocked``, which the caller sets and clears; the map layer never changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared import robot
from shared.scenario import Scenario

RESOLUTION = 0.05  # m per cell: a 1.0 m passage keeps a band of free cells at the default margin
MARGIN = 0.05  # m beyond the footprint: a passage of 2 (R + MARGIN) = 0.90 m is the narrowest planned through


def _segment_distance(px: np.ndarray, py: np.ndarray, a, b) -> np.ndarray:
    ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
    dx, dy = bx - ax, by - ay
    t = np.clip(((px - ax) * dx + (py - ay) * dy) / max(dx * dx + dy * dy, 1e-12), 0.0, 1.0)
    return np.hypot(px - ax - t * dx, py - ay - t * dy)


def map_clearance(sc: Scenario, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Distance [m] from floor points (arrays of any shape) to the nearest wall or static obstacle
    footprint; negative inside an obstacle. inf when the map is empty."""
    best = np.full(np.shape(px), np.inf)
    for wall in sc.walls:
        best = np.minimum(best, _segment_distance(px, py, wall.start, wall.end))
    for ob in sc.obstacles:
        dx, dy = px - ob.center[0], py - ob.center[1]
        if ob.shape == "circle":
            d = np.hypot(dx, dy) - ob.radius
        else:
            c, s = math.cos(ob.yaw), math.sin(ob.yaw)
            qx = np.abs(c * dx + s * dy) - ob.size[0] / 2.0
            qy = np.abs(-s * dx + c * dy) - ob.size[1] / 2.0
            d = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)
        best = np.minimum(best, d)
    return best


@dataclass
class GridMap:
    """origin (2,) world x, y of cell (0, 0)'s centre; cells indexed [i, j] = [x index, y index].

    clearance (nx, ny) [m] to the map; inflation [m]: a cell is free when its clearance is at
    least this and it is not ``blocked`` (the caller's extra layer).
    """

    origin: np.ndarray
    resolution: float
    clearance: np.ndarray
    inflation: float
    blocked: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    cache: dict = field(default_factory=dict, repr=False, compare=False)  # the search's graph of the map

    def __post_init__(self):
        if self.blocked.shape != self.clearance.shape:
            self.blocked = np.zeros(self.clearance.shape, bool)

    @property
    def shape(self) -> tuple[int, int]:
        return self.clearance.shape

    def free(self) -> np.ndarray:
        """(nx, ny) True where the platform may stand."""
        return (self.clearance >= self.inflation) & ~self.blocked

    def cell(self, xy) -> tuple[int, int]:
        """The cell holding a world point (clipped to the grid)."""
        i = int(round((float(xy[0]) - self.origin[0]) / self.resolution))
        j = int(round((float(xy[1]) - self.origin[1]) / self.resolution))
        nx, ny = self.shape
        return min(max(i, 0), nx - 1), min(max(j, 0), ny - 1)

    def centre(self, ij) -> np.ndarray:
        return self.origin + self.resolution * np.asarray(ij, dtype=float)

    def inside(self, xy) -> bool:
        i = (float(xy[0]) - self.origin[0]) / self.resolution
        j = (float(xy[1]) - self.origin[1]) / self.resolution
        nx, ny = self.shape
        return -0.5 <= i < nx - 0.5 and -0.5 <= j < ny - 0.5

    def block_disc(self, xy, radius: float) -> np.ndarray:
        """Mask (nx, ny) of the cells whose centre is within ``radius`` of a point (not applied)."""
        nx, ny = self.shape
        xs = self.origin[0] + self.resolution * np.arange(nx)
        ys = self.origin[1] + self.resolution * np.arange(ny)
        return np.hypot(xs[:, None] - float(xy[0]), ys[None, :] - float(xy[1])) <= radius


def grid_from_scenario(sc: Scenario, resolution: float = RESOLUTION, margin: float = MARGIN,
                       footprint_radius: float = robot.FOOTPRINT_RADIUS) -> GridMap:
    """The grid of a scenario's walls and static obstacles (movers are not in the map).

    It spans the walls and obstacles with one metre around them (a map without walls is
    open floor: the planner cannot leave the grid, so the border is an outer wall).
    """
    pts = [np.asarray(w.start, float) for w in sc.walls] + [np.asarray(w.end, float) for w in sc.walls]
    for ob in sc.obstacles:
        pts.append(ob.center - (ob.radius if ob.shape == "circle" else float(np.hypot(*ob.size)) / 2.0))
        pts.append(ob.center + (ob.radius if ob.shape == "circle" else float(np.hypot(*ob.size)) / 2.0))
    pts.append(np.asarray(sc.robot.start[:2], float))
    lo = np.min(pts, axis=0) - 1.0
    hi = np.max(pts, axis=0) + 1.0
    n = np.ceil((hi - lo) / resolution).astype(int) + 1
    xs = lo[0] + resolution * np.arange(n[0])
    ys = lo[1] + resolution * np.arange(n[1])
    px, py = np.meshgrid(xs, ys, indexing="ij")
    clearance = map_clearance(sc, px, py)
    return GridMap(lo.astype(float), resolution, clearance, footprint_radius + margin)
