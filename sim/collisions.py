"""Clearances between the robot and the world. Pure math.

* Platform: a circle of FOOTPRINT_RADIUS on the floor against walls (lines), obstacle footprints
  (every obstacle, whatever its height: the base is as tall as a table) and movers (circles).
* Arm: capsules along the links (``sim.arm.LINK_CAPSULES``) against obstacles as vertical prisms
  from the floor to their height, walls (floor-to-ceiling lines), movers (MOVER_HEIGHT cylinders),
  objects (cylinders and boxes), the floor and the platform body (all links but the base column). Each capsule axis is sampled every CAPSULE_STEP; the distance
  of a sampled axis overestimates the true one by at most (step/2)^2 / (2 r_curvature), well under
  a millimetre for the obstacle sizes of the scenarios.

* Held object: an upright capsule along its axis (``held_object_axis``) against the same things
  as the arm (but the gripper holding it).

A clearance below zero is a collision.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared.scenario import MOVER_HEIGHT, Obstacle

CAPSULE_STEP = 0.03  # m, spacing of the sample points along a capsule axis
HELD_SUPPORT_TOLERANCE = 0.005  # m, a held object's base may sink this far into the surface it is set on


class Contact(NamedTuple):
    """The nearest thing to a body part: clearance (m, < 0 overlapping), part and thing names."""

    clearance: float
    part: str
    thing: str


def segments_distance(p: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distances (P, M) from 2-D points p (P, 2) to segments (M, 2, 2)."""
    a = segments[:, 0]  # (M, 2)
    ab = segments[:, 1] - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-18)
    ap = p[:, None, :] - a[None]  # (P, M, 2)
    t = np.clip((ap * ab[None]).sum(axis=2) / denom[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=2)


def footprint_distance(ob: Obstacle, p: np.ndarray) -> np.ndarray:
    """Signed horizontal distances (P,) from points p (P, 2+) to an obstacle footprint (< 0 inside)."""
    xy = p[:, :2] - ob.center
    if ob.shape == "circle":
        return np.linalg.norm(xy, axis=1) - ob.radius
    c, s = math.cos(ob.yaw), math.sin(ob.yaw)
    local = np.stack([c * xy[:, 0] + s * xy[:, 1], -s * xy[:, 0] + c * xy[:, 1]], axis=1)
    q = np.abs(local) - ob.size / 2.0
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def prism_distance(d_horizontal: np.ndarray, z: np.ndarray, bottom: float, top: float) -> np.ndarray:
    """Signed distances (P,) from points to a vertical prism, given their signed horizontal
    distance to its footprint and their height; negative inside (depth of the shallowest exit)."""
    dz = np.maximum(z - top, bottom - z)  # > 0 above or below
    outside = np.sqrt(np.maximum(d_horizontal, 0.0) ** 2 + np.maximum(dz, 0.0) ** 2)
    inside = np.minimum(np.maximum(d_horizontal, dz), 0.0)
    return np.where((d_horizontal > 0.0) | (dz > 0.0), outside, inside)


def platform_contact(xy: np.ndarray, radius: float, segments_walls: np.ndarray,
                     obstacles: list[Obstacle], movers: np.ndarray, mover_radii: np.ndarray) -> Contact:
    """Nearest thing to the platform footprint (circle at xy (2,), radius m)."""
    p = np.asarray(xy, dtype=float).reshape(1, 2)
    best = Contact(math.inf, "platform", "")
    if len(segments_walls):
        d = segments_distance(p, segments_walls)[0]
        i = int(np.argmin(d))
        best = min(best, Contact(float(d[i]) - radius, "platform", f"wall[{i}]"))
    for j, ob in enumerate(obstacles):
        best = min(best, Contact(float(footprint_distance(ob, p)[0]) - radius, "platform", f"obstacle[{j}]"))
    if len(movers):
        d = np.linalg.norm(movers - p, axis=1) - mover_radii
        i = int(np.argmin(d))
        best = min(best, Contact(float(d[i]) - radius, "platform", f"mover[{i}]"))
    return best


def sample_capsules(ends: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (P, 3) along capsule axes ends (C, 2, 3), their radii (P,) and capsule index (P,)."""
    pts, rad, idx = [], [], []
    for c, (a, b) in enumerate(ends):
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / CAPSULE_STEP)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts.append(a + t * (b - a))
        rad.append(np.full(n, radii[c]))
        idx.append(np.full(n, c))
    return np.concatenate(pts), np.concatenate(rad), np.concatenate(idx)


class Cylinder(NamedTuple):
    """A free object: an upright cylinder (name, base (3,), radius, height m) or, with ``size``
    (2,) [sx, sy] set, an upright box of those sides turned ``yaw`` about z (then ``radius`` is
    unused for its footprint)."""

    name: str
    base: np.ndarray
    radius: float
    height: float
    size: np.ndarray | None = None
    yaw: float = 0.0

    def horizontal_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed horizontal distances (P,) from points (P, 2+) to the footprint (< 0 inside)."""
        if self.size is None:
            return np.linalg.norm(points[:, :2] - self.base[:2], axis=1) - self.radius
        box = Obstacle("box", np.asarray(self.base[:2], dtype=float), self.height, size=self.size, yaw=self.yaw)
        return footprint_distance(box, points)


def object_push(points: np.ndarray, radii: np.ndarray, obj: Cylinder) -> np.ndarray:
    """Horizontal displacement (2,) that moves ``obj`` clear of the sampled spheres (points (P, 3),
    radii (P,)) that penetrate it: the deepest penetration, along the horizontal line from the
    sphere's centre through the object's axis (zeros when nothing touches it).

    The push model of sim/world.py: a free object standing on a surface is shoved sideways by the
    robot, not lifted; the contact still counts as a collision."""
    if not len(points):
        return np.zeros(2)
    d = prism_distance(obj.horizontal_distance(points), points[:, 2], obj.base[2], obj.base[2] + obj.height) - radii
    i = int(np.argmin(d))
    if d[i] >= 0.0:
        return np.zeros(2)
    away = np.asarray(obj.base[:2], dtype=float) - points[i, :2]
    n = float(np.linalg.norm(away))
    away = np.array([1.0, 0.0]) if n < 1e-9 else away / n
    return -float(d[i]) * away


def held_object_axis(base: np.ndarray, radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A held upright cylinder as capsule samples: axis points (P, 3) and their radii (P,).

    The capsule's lowest point is HELD_SUPPORT_TOLERANCE above the base, so an object set down
    onto a surface (its base on the top) is resting there, not in collision; sideways and
    from above it is checked with its full radius.
    """
    low = base[2] + radius + HELD_SUPPORT_TOLERANCE
    high = max(base[2] + height - radius, low)
    n = max(2, int(math.ceil((high - low) / CAPSULE_STEP)) + 1)
    z = np.linspace(low, high, n)
    pts = np.column_stack([np.full(n, base[0]), np.full(n, base[1]), z])
    return pts, np.full(n, radius)


def arm_contact(points: np.ndarray, radii: np.ndarray, capsule: np.ndarray, part_names: list[str],
                walls: np.ndarray, obstacles: list[Obstacle], movers: np.ndarray, mover_radii: np.ndarray,
                cylinders: list[Cylinder], skip: dict[str, set[int]],
                bodies: tuple[tuple[str, Obstacle], ...] = ()) -> Contact:
    """Nearest thing to the arm (sampled capsules, world frame). ``skip[thing]``: capsule indices
    that may touch that thing (the gripper and the object it is grasping or holding).
    ``bodies``: more named prisms (the platform body the arm stands on)."""
    best = Contact(math.inf, part_names[int(capsule[0])] if len(capsule) else "arm", "")
    if not len(points):
        return best

    def consider(d: np.ndarray, thing: str) -> None:
        nonlocal best
        d = d - radii
        excluded = skip.get(thing)
        if excluded:
            d = np.where(np.isin(capsule, list(excluded)), math.inf, d)
        i = int(np.argmin(d))
        if d[i] < best.clearance:
            best = Contact(float(d[i]), part_names[int(capsule[i])], thing)

    consider(points[:, 2], "floor")
    if len(walls):
        d = segments_distance(points[:, :2], walls)
        j = np.argmin(d, axis=1)
        k = int(np.argmin(d[np.arange(len(d)), j] - radii))
        consider(d[np.arange(len(d)), j], f"wall[{int(j[k])}]")
    for j, ob in enumerate(obstacles):
        consider(prism_distance(footprint_distance(ob, points), points[:, 2], -math.inf, ob.height),
                 f"obstacle[{j}]")
    for j in range(len(movers)):
        dh = np.linalg.norm(points[:, :2] - movers[j], axis=1) - mover_radii[j]
        consider(prism_distance(dh, points[:, 2], -math.inf, MOVER_HEIGHT), f"mover[{j}]")
    for cyl in cylinders:
        dh = cyl.horizontal_distance(points)
        consider(prism_distance(dh, points[:, 2], cyl.base[2], cyl.base[2] + cyl.height), f"object:{cyl.name}")
    for name, body in bodies:
        consider(prism_distance(footprint_distance(body, points), points[:, 2], -math.inf, body.height), name)
    return best
