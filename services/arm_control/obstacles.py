"""Known obstacles as 3-D solids, and the vectors n_i from them to points on the arm. Pure math.

The scenario's obstacles are vertical prisms from the floor to their height
(boxes: oriented rectangles; circles: cylinders), walls are floor-to-ceiling
vertical segments, and the floor is the plane z = 0: the same solids the
simulator checks the arm's capsules against (sim/collisions.py). Movers
(people) are not known to the arm: the laser-based platform behaviour handles
them, and the arm works only once the platform has stopped at the table.

Vectors point **from** the obstacle's closest point **to** the arm point, the
convention of ``shared.dynamics.tool`` (so Eq. 26-27 repel).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared.scenario import DEFAULT_OBSTACLE_HEIGHT, Scenario

WALL_HEIGHT = DEFAULT_OBSTACLE_HEIGHT  # m; walls are taller than any arm point, so any value above reach works


class WorldObstacles(NamedTuple):
    """Obstacle solids in the world frame.

    Attributes:
        box_center: (B, 2) m; box_rot: (B, 2, 2) world-from-box rotation; box_half: (B, 2) m
            half sizes; box_height: (B,) m top.
        cyl: (C, 4) [cx, cy, radius, height] m.
        walls: (W, 2, 2) segment end points m, floor to ``WALL_HEIGHT``.
        floor: whether the plane z = 0 counts.
        spheres: (S, 4) [x, y, z, radius] m; not in scenario files, for tests and
            for objects a caller knows about.
    """

    box_center: np.ndarray
    box_rot: np.ndarray
    box_half: np.ndarray
    box_height: np.ndarray
    cyl: np.ndarray
    walls: np.ndarray
    floor: bool = True
    spheres: np.ndarray = np.zeros((0, 4))

    @property
    def count(self) -> int:
        return len(self.box_center) + len(self.cyl) + len(self.walls) + int(self.floor) + len(self.spheres)


def no_obstacles(floor: bool = False) -> WorldObstacles:
    """An empty set (optionally just the floor)."""
    return WorldObstacles(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)),
                          np.zeros((0, 2, 2)), floor)


def world_obstacles(sc: Scenario, floor: bool = True) -> WorldObstacles:
    """Solids of a scenario: its box and circle obstacles and its walls (and the floor)."""
    boxes = [ob for ob in sc.obstacles if ob.shape == "box"]
    cyls = [ob for ob in sc.obstacles if ob.shape == "circle"]
    rot = np.array([[[math.cos(b.yaw), -math.sin(b.yaw)], [math.sin(b.yaw), math.cos(b.yaw)]] for b in boxes])
    return WorldObstacles(
        box_center=np.array([b.center for b in boxes], dtype=float).reshape(-1, 2),
        box_rot=rot.reshape(-1, 2, 2),
        box_half=np.array([b.size / 2.0 for b in boxes], dtype=float).reshape(-1, 2),
        box_height=np.array([b.height for b in boxes], dtype=float).reshape(-1),
        cyl=np.array([[c.center[0], c.center[1], c.radius, c.height] for c in cyls], dtype=float).reshape(-1, 4),
        walls=np.array([[w.start, w.end] for w in sc.walls], dtype=float).reshape(-1, 2, 2),
        floor=floor,
    )


def _boxes_xy(p: np.ndarray, ob: WorldObstacles) -> np.ndarray:
    """(P, B, 2) horizontal vectors from the closest box footprint point to each point p (P, 3)."""
    d = p[None, :, :2] - ob.box_center[:, None]  # (B, P, 2) world offsets
    local = d @ ob.box_rot  # rows dᵀR: the offsets in each box frame
    inside = np.minimum(np.maximum(local, -ob.box_half[:, None]), ob.box_half[:, None])
    # Offset from the closest footprint point, back in the world: (local - clamp) Rᵀ.
    return ((local - inside) @ ob.box_rot.transpose(0, 2, 1)).transpose(1, 0, 2)


def _cylinders_xy(p: np.ndarray, ob: WorldObstacles) -> np.ndarray:
    """(P, C, 2) horizontal vectors from the closest circle footprint point to each point."""
    d = p[:, None, :2] - ob.cyl[None, :, :2]
    r = np.sqrt((d * d).sum(axis=2, keepdims=True))
    return d * np.maximum(1.0 - ob.cyl[None, :, 2:3] / np.maximum(r, 1e-12), 0.0)


def _walls_xy(p: np.ndarray, ob: WorldObstacles) -> np.ndarray:
    """(P, W, 2) horizontal vectors from the closest wall point to each point."""
    a = ob.walls[:, 0]
    ab = ob.walls[:, 1] - a
    ap = p[:, None, :2] - a[None]
    t = (ap * ab[None]).sum(axis=2) / np.maximum((ab * ab).sum(axis=1), 1e-18)[None]
    return ap - np.minimum(np.maximum(t, 0.0), 1.0)[..., None] * ab[None]


def obstacle_vectors(points_world, ob: WorldObstacles) -> np.ndarray:
    """Vectors n (P, K, 3) from each obstacle's closest point to each point (P, 3), world frame.

    K = boxes + cylinders + walls + spheres (+ floor), in that order. A point inside a
    solid gets the zero vector (distance 0), which the tool behaviours treat
    as the closest possible obstacle.
    """
    p = np.asarray(points_world, dtype=float).reshape(-1, 3)
    nb, nc, nw, ns = len(ob.box_center), len(ob.cyl), len(ob.walls), len(ob.spheres)
    prisms = nb + nc + nw
    out = np.empty((p.shape[0], prisms + ns + int(ob.floor), 3))
    if nb:
        out[:, :nb, :2] = _boxes_xy(p, ob)
    if nc:
        out[:, nb:nb + nc, :2] = _cylinders_xy(p, ob)
    if nw:
        out[:, nb + nc:prisms, :2] = _walls_xy(p, ob)
    if prisms:
        # Every prism spans the floor to its top: one vertical clamp for all of them.
        top = np.concatenate([ob.box_height, ob.cyl[:, 3], np.full(nw, WALL_HEIGHT)])
        z = p[:, 2:3]
        out[:, :prisms, 2] = z - np.minimum(np.maximum(z, 0.0), top[None])
    if ns:
        d = p[:, None, :] - ob.spheres[None, :, :3]
        r = np.sqrt((d * d).sum(axis=2, keepdims=True))
        out[:, prisms:prisms + ns] = d * np.maximum(1.0 - ob.spheres[None, :, 3:4] / np.maximum(r, 1e-12), 0.0)
    if ob.floor:
        out[:, -1, :2] = 0.0
        out[:, -1, 2] = np.maximum(p[:, 2], 0.0)
    return out

