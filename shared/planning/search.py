"""Shortest paths over a ``GridMap`` and line-of-sight smoothing of the cell path into waypoints.

The search is Dijkstra over the 8-connected free cells (``scipy.sparse.csgraph``, in C: a
room-sized grid of 40 000 cells takes milliseconds, where a Python A* took 0.1 s and more
on a loaded machine); one search gives the cost to every cell, which also serves
``travel_distances`` (choosing among goals).

Cost of a step: its length times (1 + CLEARANCE_WEIGHT * tightness), tightness in [0, 1]
growing as the cell's clearance falls from PREFERRED_EXTRA beyond the inflation to the
inflation itself; so a route keeps away from walls where the room allows and takes a narrow
passage only when the way round is much longer. Smoothing keeps only the waypoints needed for
every straight leg to stay in free cells, so each leg keeps the inflated clearance too; and a
shortcut may not come closer to the map than the cell path it replaces did (up to
COMFORT_EXTRA beyond the inflation), so legs do not hug the corners they round.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from shared.planning.grid import GridMap

CLEARANCE_WEIGHT = 1.5
PREFERRED_EXTRA = 0.4  # m beyond the inflation: clearance that costs nothing extra
# m beyond the inflation a shortcut keeps where the cell path had it: with the default margin the
# footprint then passes 0.25 m from a corner, more than the reactive layer's D_s (0.20 m), so
# the route does not lead the platform against its own obstacle behaviour
COMFORT_EXTRA = 0.2
SNAP_RADIUS = 0.6  # m: a start or goal in a non-free cell is moved to the nearest free one this close
_STEPS = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]


class NoRoute(Exception):
    """No free way from the start to the goal on the grid."""


class Route(NamedTuple):
    """waypoints (K, 2) world x, y from the start to the goal; length [m] along them."""

    waypoints: np.ndarray
    length: float


def _tightness(grid: GridMap) -> np.ndarray:
    return np.clip(1.0 - (grid.clearance - grid.inflation) / PREFERRED_EXTRA, 0.0, 1.0)


def _nearest_free(free: np.ndarray, grid: GridMap, xy) -> tuple[int, int] | None:
    """The free cell nearest to a point, within SNAP_RADIUS, or None."""
    c = grid.cell(xy)
    if free[c]:
        return c
    r = int(math.ceil(SNAP_RADIUS / grid.resolution))
    nx, ny = free.shape
    i0, i1, j0, j1 = max(c[0] - r, 0), min(c[0] + r + 1, nx), max(c[1] - r, 0), min(c[1] + r + 1, ny)
    window = free[i0:i1, j0:j1]
    if not window.any():
        return None
    ii, jj = np.nonzero(window)
    ii, jj = ii + i0, jj + j0
    d = np.hypot(grid.origin[0] + grid.resolution * ii - float(xy[0]), grid.origin[1] + grid.resolution * jj - float(xy[1]))
    k = int(np.argmin(d))
    return (int(ii[k]), int(jj[k])) if d[k] <= SNAP_RADIUS else None


def _segment_cells(grid: GridMap, a, b) -> tuple[np.ndarray, np.ndarray] | None:
    """Indices of the cells along the segment a-b, or None when it leaves the grid."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(2, int(math.ceil(float(np.linalg.norm(b - a)) / (0.5 * grid.resolution))) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    ij = np.rint((a + t * (b - a) - grid.origin) / grid.resolution).astype(int)
    nx, ny = grid.shape
    if (ij[:, 0] < 0).any() or (ij[:, 1] < 0).any() or (ij[:, 0] >= nx).any() or (ij[:, 1] >= ny).any():
        return None
    return ij[:, 0], ij[:, 1]


def segment_free(grid: GridMap, a, b, free: np.ndarray | None = None) -> bool:
    """Whether every cell along the straight segment a-b (world points) is free."""
    free = grid.free() if free is None else free
    cells = _segment_cells(grid, a, b)
    return cells is not None and bool(free[cells].all())


def segment_clearance(grid: GridMap, a, b) -> float:
    """The least clearance [m] of the cells along a-b; 0 where a cell is blocked or off the grid."""
    cells = _segment_cells(grid, a, b)
    if cells is None:
        return 0.0
    c = np.where(grid.blocked[cells], 0.0, grid.clearance[cells])
    return float(c.min())


def smooth_path(grid: GridMap, points: np.ndarray, free: np.ndarray | None = None) -> np.ndarray:
    """Line-of-sight shortcutting: from each kept point, jump to the farthest later point in sight
    whose straight leg keeps the clearance the cell path had between them (capped at the
    inflation + COMFORT_EXTRA)."""
    free = grid.free() if free is None else free
    points = np.asarray(points, dtype=float)
    if len(points) <= 2:
        return points
    comfort = grid.inflation + COMFORT_EXTRA
    cells = [grid.cell(p) for p in points]
    along = np.array([grid.clearance[c] for c in cells])
    out = [points[0]]
    i = 0
    while i < len(points) - 1:
        j = len(points) - 1
        while j > i + 1:
            need = min(comfort, float(along[i:j + 1].min())) - 0.5 * grid.resolution
            if segment_free(grid, points[i], points[j], free) and segment_clearance(grid, points[i], points[j]) >= need:
                break
            j -= 1
        out.append(points[j])
        i = j
    return np.array(out, dtype=float)


def _graph(free: np.ndarray, cost: np.ndarray) -> csr_matrix:
    """The 8-connected graph of the free cells (node = i * ny + j), edge weight = step length
    [cells] times the mean cost of its two cells; no diagonal squeezes between blocked cells."""
    nx, ny = free.shape
    rows, cols, weights = [], [], []
    idx = np.arange(nx * ny).reshape(nx, ny)
    for di, dj in _STEPS:
        i0, i1 = max(0, -di), nx - max(0, di)
        j0, j1 = max(0, -dj), ny - max(0, dj)
        a = (slice(i0, i1), slice(j0, j1))
        b = (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))
        ok = free[a] & free[b]
        if di and dj:
            ok &= free[slice(i0 + di, i1 + di), slice(j0, j1)] & free[slice(i0, i1), slice(j0 + dj, j1 + dj)]
        rows.append(idx[a][ok])
        cols.append(idx[b][ok])
        weights.append(math.hypot(di, dj) * 0.5 * (cost[a][ok] + cost[b][ok]))
    return csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(nx * ny, nx * ny))


_BLOCKED_FACTOR = 1e9  # an edge into a blocked cell costs this many times more: never on a found route


def _search(grid: GridMap, free: np.ndarray, start: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(cost [cells], predecessor) of every node from the start node; inf where no way leads.

    The graph of the map's free cells is built once per grid; the blocked layer only scales the
    weights of the edges into blocked cells (rebuilding the graph per search costs ten times more).
    """
    ny = free.shape[1]
    key = (id(grid.clearance), grid.inflation)
    if grid.cache.get("key") != key:
        map_free = grid.clearance >= grid.inflation
        grid.cache.update(key=key, graph=_graph(map_free, 1.0 + CLEARANCE_WEIGHT * _tightness(grid)))
    base = grid.cache["graph"]
    factor = np.where(grid.blocked.reshape(-1), _BLOCKED_FACTOR, 1.0)
    graph = csr_matrix((base.data * factor[base.indices], base.indices, base.indptr), shape=base.shape)
    dist, pred = dijkstra(graph, indices=start[0] * ny + start[1], return_predecessors=True)
    dist[dist >= _BLOCKED_FACTOR] = np.inf
    return dist, pred


def _cells_to(pred: np.ndarray, ny: int, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    node, first = goal[0] * ny + goal[1], start[0] * ny + start[1]
    path = [node]
    while node != first:
        node = int(pred[node])
        if node < 0:
            raise NoRoute("no free way to the goal")
        path.append(node)
    return [(n // ny, n % ny) for n in path[::-1]]


def plan_route(grid: GridMap, start_xy, goal_xy) -> Route:
    """The route from start to goal through free cells, smoothed; its first waypoint is the start,
    its last the goal (each moved to the nearest free cell within SNAP_RADIUS when it is not free).

    Raises:
        NoRoute: start or goal with no free cell near it, or no free way between them.
    """
    free = grid.free()
    s = _nearest_free(free, grid, start_xy)
    goal = _nearest_free(free, grid, goal_xy)
    if s is None:
        raise NoRoute(f"no free cell within {SNAP_RADIUS} m of the start {np.round(start_xy, 2).tolist()}")
    if goal is None:
        raise NoRoute(f"no free cell within {SNAP_RADIUS} m of the goal {np.round(goal_xy, 2).tolist()}")
    dist, pred = _search(grid, free, s)
    if not math.isfinite(dist[goal[0] * free.shape[1] + goal[1]]):
        raise NoRoute("no free way to the goal")
    cells = _cells_to(pred, free.shape[1], s, goal)
    pts = np.array([grid.centre(c) for c in cells])
    start_pt = np.asarray(start_xy, dtype=float)[:2]
    goal_pt = np.asarray(goal_xy, dtype=float)[:2]
    if free[grid.cell(goal_pt)]:
        pts[-1] = goal_pt  # the exact goal: the final approach is to the stand point itself
    pts = smooth_path(grid, pts, free)
    pts = np.vstack([start_pt, pts[1:]]) if free[grid.cell(start_pt)] else np.vstack([start_pt, pts])
    return Route(pts, float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()))


def travel_distances(grid: GridMap, start_xy) -> np.ndarray:
    """Route cost [m, as the planner counts it] from a start to every cell, (nx, ny); inf where
    no way leads. For choosing among many candidate goals with one search."""
    free = grid.free()
    s = _nearest_free(free, grid, start_xy)
    if s is None:
        return np.full(free.shape, np.inf)
    dist, _ = _search(grid, free, s)
    return dist.reshape(free.shape) * grid.resolution
