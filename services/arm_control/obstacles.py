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

from shared.scenario import WALL_HEIGHT, Scenario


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
    def count(self) -> int:  # type: ignore[override]  # the number of solids, shadowing tuple.count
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


class PreparedObstacles(NamedTuple):
    """A :class:`WorldObstacles` rearranged once for :func:`obstacle_vectors` (constants of the tick).

    Boxes and walls are one set of rectangles: a wall is a rectangle of zero width
    along its segment (the closest point of a segment is the clamp of the point
    into the segment's own frame, as for a box). Counts as in ``WorldObstacles``.

    Attributes:
        rect_center: (B + W, 2) m, boxes then walls (a wall's centre is its midpoint).
        rect_rot: (B + W, 2, 2) world-from-rectangle rotation; rect_rot_t its transpose.
        rect_half: (B + W, 1, 2) m half sizes (a wall: half its length, 0).
        cyl_center: (C, 2) m; cyl_radius: (C,) m.
        top: (B + C + W,) m, the top of every prism in output order (boxes, cylinders, walls).
        n_boxes, n_cylinders, n_walls: counts.
        spheres: (S, 4) as in ``WorldObstacles``; floor: whether z = 0 counts.
    """

    rect_center: np.ndarray
    rect_rot: np.ndarray
    rect_rot_t: np.ndarray
    rect_half: np.ndarray
    cyl_center: np.ndarray
    cyl_radius: np.ndarray
    top: np.ndarray
    n_boxes: int
    n_cylinders: int
    n_walls: int
    spheres: np.ndarray
    floor: bool


def prepare_obstacles(ob: WorldObstacles) -> PreparedObstacles:
    """The constant part of :func:`obstacle_vectors` for a set of solids, computed once."""
    start = np.asarray(ob.walls, dtype=float).reshape(-1, 2, 2)[:, 0]
    seg = np.asarray(ob.walls, dtype=float).reshape(-1, 2, 2)[:, 1] - start
    length = np.sqrt((seg * seg).sum(axis=1))
    # Unit vector along each wall (any direction for a zero-length wall: it is then a point).
    u = np.where(length[:, None] > 1e-12, seg / np.maximum(length, 1e-12)[:, None], [1.0, 0.0])
    wall_rot = np.stack([np.stack([u[:, 0], -u[:, 1]], axis=1), np.stack([u[:, 1], u[:, 0]], axis=1)], axis=1)
    wall_half = np.stack([0.5 * length, np.zeros(len(length))], axis=1)
    rect_rot = np.concatenate([np.asarray(ob.box_rot, dtype=float).reshape(-1, 2, 2), wall_rot])
    cyl = np.asarray(ob.cyl, dtype=float).reshape(-1, 4)
    return PreparedObstacles(
        rect_center=np.concatenate([np.asarray(ob.box_center, dtype=float).reshape(-1, 2), start + 0.5 * seg]),
        rect_rot=rect_rot,
        rect_rot_t=np.ascontiguousarray(rect_rot.transpose(0, 2, 1)),
        rect_half=np.concatenate([np.asarray(ob.box_half, dtype=float).reshape(-1, 2), wall_half])[:, None, :],
        cyl_center=np.ascontiguousarray(cyl[:, :2]),
        cyl_radius=cyl[:, 2].copy(),
        top=np.concatenate([np.asarray(ob.box_height, dtype=float).reshape(-1), cyl[:, 3], np.full(len(length), WALL_HEIGHT)]),
        n_boxes=len(ob.box_center),
        n_cylinders=len(cyl),
        n_walls=len(length),
        spheres=np.asarray(ob.spheres, dtype=float).reshape(-1, 4),
        floor=bool(ob.floor),
    )


def obstacle_vectors(points_world, ob: WorldObstacles | PreparedObstacles) -> np.ndarray:
    """Vectors n (P, K, 3) from each obstacle's closest point to each point (P, 3), world frame.

    K = boxes + cylinders + walls + spheres (+ floor), in that order. A point inside a
    solid gets the zero vector (distance 0), which the tool behaviours treat
    as the closest possible obstacle. ``ob`` may be prepared once with
    :func:`prepare_obstacles` (the arm tick does).
    """
    if not isinstance(ob, PreparedObstacles):
        ob = prepare_obstacles(ob)
    p = np.asarray(points_world, dtype=float).reshape(-1, 3)
    nb, nc, nw, ns = ob.n_boxes, ob.n_cylinders, ob.n_walls, len(ob.spheres)
    prisms = nb + nc + nw
    out = np.empty((p.shape[0], prisms + ns + int(ob.floor), 3))
    xy = p[:, :2]
    if nb + nw:
        # Rectangles: offsets in each rectangle's frame (rows dᵀR), minus their clamp into the
        # rectangle, back in the world ((local - clamp) Rᵀ): (B + W, P, 2).
        local = (xy - ob.rect_center[:, None]) @ ob.rect_rot
        rect = (local - np.minimum(np.maximum(local, -ob.rect_half), ob.rect_half)) @ ob.rect_rot_t
        out[:, :nb, :2] = rect[:nb].transpose(1, 0, 2)
        out[:, nb + nc:prisms, :2] = rect[nb:].transpose(1, 0, 2)
    if nc:
        # Circles: the radial offset less the radius (zero inside).
        d = xy[:, None] - ob.cyl_center  # (P, C, 2)
        r = np.sqrt((d * d).sum(axis=2))
        out[:, nb:nb + nc, :2] = d * np.maximum(1.0 - ob.cyl_radius / np.maximum(r, 1e-12), 0.0)[..., None]
    if prisms:
        # Every prism spans the floor to its top: one vertical clamp for all of them.
        z = p[:, 2:3]
        out[:, :prisms, 2] = z - np.minimum(np.maximum(z, 0.0), ob.top)
    if ns:
        d = p[:, None, :] - ob.spheres[None, :, :3]
        r = np.sqrt((d * d).sum(axis=2, keepdims=True))
        out[:, prisms:prisms + ns] = d * np.maximum(1.0 - ob.spheres[None, :, 3:4] / np.maximum(r, 1e-12), 0.0)
    if ob.floor:
        out[:, -1, :2] = 0.0
        out[:, -1, 2] = np.maximum(p[:, 2], 0.0)
    return out
