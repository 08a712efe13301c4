"""Global relocalization and the scan-to-map consistency check: correlative scan matching on a grid.

Pure math. The map (walls, box edges, circles) becomes a distance field on a grid; a pose is scored
by how close the scan's points, put in the world with that pose, fall to the map:
score = mean over points of exp(−d²/2σ²) (a likelihood field, Thrun et al., "Probabilistic
Robotics" §6.4; correlative matching as in Olson, ICRA 2009). A search scores every pose of a grid
(coarse, with a wide σ), then refines the best candidates on finer grids. Movers and objects the
map lacks lower every pose's score alike, so the comparison between poses still holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from shared.geometry import wrap_angle


@dataclass(frozen=True)
class MatchParams:
    """Search settings (values and reasons in docs/localization.md, "Relocalization").

    cell [m]: distance-field resolution. margin [m]: the field extends this beyond the map.
    max_points: scan points used (evenly subsampled). sigma_coarse, sigma_fine [m]: field widths.
    coarse_step [m], coarse_heading_step [rad]: the first grid. refine: (step m, heading step rad, half-width
    in steps) of each refinement. candidates: how many coarse maxima are refined.
    free_clearance [m]: candidate positions closer than this to the map are skipped (the footprint).
    min_score: an accepted match explains at least this share of the points.
    ambiguity: the best distinct other pose (farther than distinct_xy or distinct_heading) must score below
    ambiguity × best, or the match is ambiguous (a symmetric room) and not taken.
    """

    cell: float = 0.02
    margin: float = 1.0
    max_points: int = 40
    sigma_coarse: float = 0.15
    sigma_fine: float = 0.04
    coarse_step: float = 0.15
    coarse_heading_step: float = math.radians(5.0)
    refine: tuple[tuple[float, float, int], ...] = ((0.05, math.radians(1.5), 2), (0.015, math.radians(0.4), 2))
    candidates: int = 5
    free_clearance: float = 0.3
    min_score: float = 0.55
    ambiguity: float = 0.92
    distinct_xy: float = 0.5
    distinct_heading: float = math.radians(20.0)


class DistanceField(NamedTuple):
    """Distance [m] from each cell centre to the nearest map geometry: grid (H, W), origin (2,) of cell (0, 0), cell [m]."""

    grid: np.ndarray
    origin: np.ndarray
    cell: float

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        """Distances at world points (..., 2); points off the grid get the largest distance."""
        ij = np.floor((xy - self.origin) / self.cell).astype(np.int64)
        h, w = self.grid.shape
        ok = (ij[..., 0] >= 0) & (ij[..., 0] < w) & (ij[..., 1] >= 0) & (ij[..., 1] < h)
        out = np.full(xy.shape[:-1], 10.0)
        out[ok] = self.grid[ij[..., 1][ok], ij[..., 0][ok]]
        return out


class Match(NamedTuple):
    """A search result: pose (3,), its score, and the score of the best distinct other pose (0 if none)."""

    pose: np.ndarray
    score: float
    runner_up: float


def distance_field(segments: np.ndarray, circles: np.ndarray, params: MatchParams) -> DistanceField:
    """The distance field of segments (M, 2, 2) and circles (K, 3) [cx, cy, r] over their bounding box + margin."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    circ = np.asarray(circles, dtype=float).reshape(-1, 3)
    pts = [seg.reshape(-1, 2)] if seg.size else []
    if circ.size:
        pts.append(circ[:, :2] - circ[:, 2:3])
        pts.append(circ[:, :2] + circ[:, 2:3])
    allp = np.vstack(pts)
    lo = allp.min(axis=0) - params.margin
    hi = allp.max(axis=0) + params.margin
    w, h = (int(v) for v in np.ceil((hi - lo) / params.cell))
    xs = lo[0] + (np.arange(w) + 0.5) * params.cell
    ys = lo[1] + (np.arange(h) + 0.5) * params.cell
    P = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    best = np.full(P.shape[0], np.inf)
    for a, b in seg:
        e = b - a
        t = np.clip(((P - a) @ e) / max(float(e @ e), 1e-12), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(P - (a + t[:, None] * e), axis=1))
    for cx, cy, r in circ:
        best = np.minimum(best, np.abs(np.hypot(P[:, 0] - cx, P[:, 1] - cy) - r))
    return DistanceField(best.reshape(h, w), lo, params.cell)


def subsample(points: np.ndarray, n: int) -> np.ndarray:
    """At most n points (P, 2), evenly spread over the scan."""
    if points.shape[0] <= n:
        return points
    return points[np.linspace(0, points.shape[0] - 1, n).astype(np.int64)]


def score_poses(field: DistanceField, points: np.ndarray, xy: np.ndarray, headings: np.ndarray,
                sigma: float) -> np.ndarray:
    """Scores (A, M) of the platform-frame points (P, 2) at every heading (A,) and position (M, 2)."""
    c, s = np.cos(headings), np.sin(headings)
    rot = np.stack([points[None, :, 0] * c[:, None] - points[None, :, 1] * s[:, None],
                    points[None, :, 0] * s[:, None] + points[None, :, 1] * c[:, None]], axis=-1)  # (A, P, 2)
    out = np.empty((headings.size, xy.shape[0]))
    for k in range(headings.size):
        d = field.lookup(xy[:, None, :] + rot[k][None, :, :])  # (M, P)
        out[k] = np.exp(-0.5 * (d / sigma) ** 2).mean(axis=1)
    return out


def score_pose(field: DistanceField, points: np.ndarray, pose: np.ndarray, sigma: float) -> float:
    """Score of one pose (3,)."""
    return float(score_poses(field, points, np.asarray(pose[:2], dtype=float)[None, :],
                             np.array([float(pose[2])]), sigma)[0, 0])


def inlier_count(field: DistanceField, points: np.ndarray, pose: np.ndarray, within: float) -> int:
    """How many of the platform-frame points (P, 2) fall within ``within`` [m] of the map at pose (3,)."""
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    world = np.asarray(pose[:2], dtype=float) + points @ np.array([[c, s], [-s, c]])
    return int((field.lookup(world) < within).sum())


def _refine(field: DistanceField, points: np.ndarray, pose: np.ndarray, params: MatchParams) -> tuple[np.ndarray, float]:
    score = score_pose(field, points, pose, params.sigma_fine)
    for step, hstep, half in params.refine:
        offs = np.arange(-half, half + 1)
        xy = pose[:2] + np.stack(np.meshgrid(offs * step, offs * step), axis=-1).reshape(-1, 2)
        heads = pose[2] + offs * hstep
        sc = score_poses(field, points, xy, heads, params.sigma_fine)
        k, m = np.unravel_index(int(np.argmax(sc)), sc.shape)
        if sc[k, m] > score:
            pose, score = np.array([xy[m, 0], xy[m, 1], float(wrap_angle(heads[k]))]), float(sc[k, m])
    return pose, score


def search(field: DistanceField, points: np.ndarray, center: np.ndarray | None, half_xy: float,
           half_heading: float, params: MatchParams) -> Match:
    """Best pose for the scan points (P, 2, platform frame) within ±half_xy [m] and ±half_heading [rad] of
    center (3,), or over the whole map and every heading when center is None.

    Coarse grid with sigma_coarse, then the ``candidates`` best coarse poses refined with sigma_fine.
    The runner-up is the best refined candidate distinct from the winner (MatchParams.distinct_*).
    """
    pts = subsample(np.asarray(points, dtype=float), params.max_points)
    if pts.shape[0] < 5:
        return Match(np.zeros(3) if center is None else np.asarray(center, float), 0.0, 0.0)
    if center is None:
        h, w = field.grid.shape
        lo = field.origin + params.margin
        hi = field.origin + np.array([w, h]) * field.cell - params.margin
        xs = np.arange(lo[0], hi[0] + 1e-9, params.coarse_step)
        ys = np.arange(lo[1], hi[1] + 1e-9, params.coarse_step)
        heads = np.arange(-math.pi, math.pi, params.coarse_heading_step)
    else:
        c = np.asarray(center, dtype=float)
        n_xy = int(math.ceil(half_xy / params.coarse_step))
        n_h = int(math.ceil(half_heading / params.coarse_heading_step))
        xs = c[0] + np.arange(-n_xy, n_xy + 1) * params.coarse_step
        ys = c[1] + np.arange(-n_xy, n_xy + 1) * params.coarse_step
        heads = c[2] + np.arange(-n_h, n_h + 1) * params.coarse_heading_step
    xy = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    free = field.lookup(xy) >= params.free_clearance
    if center is not None:
        free[np.argmin(np.linalg.norm(xy - np.asarray(center[:2], float), axis=1))] = True  # the centre is a candidate
    xy = xy[free]
    if xy.shape[0] == 0:
        return Match(np.zeros(3) if center is None else np.asarray(center, float), 0.0, 0.0)
    coarse = score_poses(field, pts, xy, heads, params.sigma_coarse)
    order = np.argsort(coarse, axis=None)[::-1]
    refined: list[tuple[np.ndarray, float]] = []
    for flat in order:
        k, m = np.unravel_index(int(flat), coarse.shape)
        cand = np.array([xy[m, 0], xy[m, 1], float(wrap_angle(heads[k]))])
        # one candidate per basin: skip coarse poses next to one already taken
        if any(np.linalg.norm(cand[:2] - p[:2]) < 2 * params.coarse_step
               and abs(wrap_angle(cand[2] - p[2])) < 2 * params.coarse_heading_step for p, _ in refined):
            continue
        refined.append(_refine(field, pts, cand, params))
        if len(refined) >= params.candidates:
            break
    refined.sort(key=lambda r: -r[1])
    best_pose, best_score = refined[0]
    runner = 0.0
    for pose, score in refined[1:]:
        if (np.linalg.norm(pose[:2] - best_pose[:2]) > params.distinct_xy
                or abs(wrap_angle(pose[2] - best_pose[2])) > params.distinct_heading):
            runner = max(runner, score)
    return Match(best_pose, best_score, runner)


def accepted(match: Match, params: MatchParams) -> bool:
    """A match good enough to relocalize on: it explains enough of the scan and is not ambiguous."""
    return match.score >= params.min_score and match.runner_up < params.ambiguity * match.score
