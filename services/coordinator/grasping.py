"""Where the platform stands and where the tool goes, for a pick or a place. Pure geometry.

Tool frame convention (shared/robot.py, sim/gripper.py): z is the approach
direction, the fingers close along y. For an upright cylinder the approach is
horizontal and the fingers close horizontally, so the tool x axis points down.
"""

from __future__ import annotations

import math

import numpy as np

from shared import robot
from shared.dynamics.params import PlatformParams
from shared.kinematics import joint_frames, tool_pose
from shared.scenario import Scenario

# Horizontal distance from the platform origin to the grasp point. The stand point
# must leave the platform's safety distance D_s to every obstacle, or the obstacle
# behaviour keeps the platform from ever settling there. From the forward home
# (shared/robot.py ARM_HOME) the LWR reaches a horizontal grasp at table height
# from 0.75 to 1.05 m and a place at box height (0.54 m) up to 0.95 m (IK check,
# docs/coordinator.md); 0.90 m leaves room for the platform stopping short or long.
STAND_DISTANCE = 0.88  # m
STAND_CLEARANCE = robot.FOOTPRINT_RADIUS + PlatformParams().safety_distance + 0.05  # m, free space around a stand point
STAND_CANDIDATES = 72  # directions tried around the target (every 5 degrees)
STAND_DISTANCE_MAX = 0.92  # m, the farthest stand point tried (a wide place box needs more room)
OPEN_CLEARANCE = 1.2  # m, clearance beyond this counts as open floor
OPENNESS_WEIGHT = 2.0  # m of driving worth one metre of clearance
AVOID_SEPARATION = 0.30  # m, a retry stands at least this far from the stand points already tried
PLACE_DROP = 0.015  # m, default clearance of place_pose (the object's base over the place)
PLACE_HOVER = 0.05  # m, the object is brought this far over the place, then lowered
PLACE_SET_DOWN = 0.003  # m, lowered to this (the simulator's resting tolerance is 5 mm below)
WITHDRAW_RISE = 0.03  # m, the open gripper rises this much while backing off the placed object
LIFT_HEIGHT = 0.06  # m, lifted after the grasp before retracting
LIFT_BACKOFF_MARGIN = 0.02  # m, the lifted object is drawn back this far beyond the surface's edge
SWEEP_MARGIN = 0.005  # m, a retract passing the surface's edge closer than this counts as sweeping it
LIFT_BACKOFF_MAX = 0.25  # m; where the elbow limit stops the arm short of it, the lift times out and goes on
GRIPPER_RADIUS = robot.LINK_CAPSULES[-1][2]  # m, the gripper capsule around the fingers (0.045)


class NoStandPoint(ValueError):
    """No point around a target is clear enough for the platform."""


def clearance(sc: Scenario, p_xy, ignore_around=None) -> float:
    """Distance from a floor point to the nearest wall or static obstacle (m).

    ``ignore_around``: a floor point; obstacles whose footprint holds it (the
    table under the object, the box under the place) are left out.
    """
    p = np.asarray(p_xy, dtype=float)[:2]
    best = math.inf
    for wall in sc.walls:
        a, b = np.asarray(wall.start, dtype=float), np.asarray(wall.end, dtype=float)
        ab = b - a
        t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(a + t * ab - p)))
    for ob in sc.obstacles:
        if ignore_around is not None and ob.footprint_distance(ignore_around) <= 0.0:
            continue
        best = min(best, ob.footprint_distance(p))
    return best


def approach_directions(obj) -> list[float] | None:
    """The approach headings (rad, world) a grasp of ``obj`` may come from; None: any.

    A cylinder is as wide from every side. A box (shape "box") is approached square to a face, and
    to one whose width across the fingers (tool y) is the narrower side (2 ``radius``): along its
    longer side's axis, from either end (both axes for a square). The camera then sees that face
    face-on, as the servo's desired features assume (shared/marker_geometry.py face_band_outline)."""
    if getattr(obj, "shape", "cylinder") != "box":
        return None
    sx, sy = float(obj.size[0]), float(obj.size[1])
    axes = [obj.yaw] if sx > sy + 1e-9 else [obj.yaw + math.pi / 2] if sy > sx + 1e-9 else [obj.yaw, obj.yaw + math.pi / 2]
    return [a + k * math.pi for a in axes for k in (0, 1)]


def stand_point(sc: Scenario, target_xy, from_xy, distance: float = STAND_DISTANCE, avoid=(), travel=None,
                directions=None) -> np.ndarray:
    """The best clear floor point at ``distance`` from the target, seen from ``from_xy``.

    Best: short to drive to, and open (clearance counts up to OPENNESS_WEIGHT), so
    the platform is not sent into a pocket between obstacles it cannot settle in.
    ``travel`` (optional): floor point -> the length of the way there (inf: no way), from the
    route planner; without it, the straight-line distance from ``from_xy`` counts, which
    prefers the side facing the start even when that side cannot be reached.
    When no direction is clear at ``distance``, farther rings are tried up to
    STAND_DISTANCE_MAX. ``directions``: approach headings (rad) allowed (``approach_directions``; a
    stand point lies opposite its heading); None: every STAND_CANDIDATES direction. ``avoid``: stand points already tried (a retry); a point
    within AVOID_SEPARATION of one is taken only when no other is clear. Raises
    NoStandPoint when every one is blocked: the target cannot be reached at all.
    """
    target = np.asarray(target_xy, dtype=float)[:2]
    start = np.asarray(from_xy, dtype=float)[:2]
    tried = [np.asarray(a, dtype=float)[:2] for a in avoid]
    fallback = None
    for ring in np.arange(distance, STAND_DISTANCE_MAX + 1e-9, 0.02):
        best, best_cost = None, math.inf
        angles = ([2.0 * math.pi * k / STAND_CANDIDATES for k in range(STAND_CANDIDATES)] if directions is None
                  else [a + math.pi for a in directions])
        for a in angles:
            p = target + ring * np.array([math.cos(a), math.sin(a)])
            if clearance(sc, p) < STAND_CLEARANCE:
                continue
            way = float(np.linalg.norm(p - start)) if travel is None else float(travel(p))
            if not math.isfinite(way):
                continue  # no way leads there
            openness = min(clearance(sc, p, ignore_around=target), OPEN_CLEARANCE)
            cost = way - OPENNESS_WEIGHT * openness
            if any(float(np.linalg.norm(p - q)) < AVOID_SEPARATION for q in tried):
                if fallback is None or cost < fallback[1]:
                    fallback = (p, cost)
                continue
            if cost < best_cost:
                best, best_cost = p, cost
        if best is not None:
            return best
    if fallback is not None:
        return fallback[0]  # only tried points are clear: the same again beats giving up
    raise NoStandPoint(f"no clear stand point within {STAND_DISTANCE_MAX} m of {target.tolist()}")


def approach_frame(position, approach_xy) -> np.ndarray:
    """Tool pose (4x4, world) at ``position`` approaching horizontally along ``approach_xy``."""
    a = np.asarray(approach_xy, dtype=float)[:2]
    n = float(np.linalg.norm(a))
    a = np.array([1.0, 0.0]) if n < 1e-9 else a / n
    z = np.array([a[0], a[1], 0.0])
    x = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
    T[:3, 3] = position
    return T


def offset_along_approach(T: np.ndarray, distance: float) -> np.ndarray:
    """The same pose moved ``distance`` along its own z (negative: backwards)."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + distance * T[:3, 2]
    return out


def lifted(T: np.ndarray, height: float = LIFT_HEIGHT) -> np.ndarray:
    out = T.copy()
    out[2, 3] += height
    return out


def support_of(sc: Scenario, base_xyz):
    """The obstacle an object (its base ``base_xyz``) stands on, or None (the floor)."""
    base = np.asarray(base_xyz, dtype=float)
    for ob in sc.obstacles:
        if ob.footprint_distance(base[:2]) <= 0.0 and abs(ob.height - base[2]) <= 0.01:
            return ob
    return None


def _near_a_neighbour(points: np.ndarray, radii: np.ndarray, neighbours) -> bool:
    """Whether any sphere (points (P, 3), radii (P,)) comes within SWEEP_MARGIN of a neighbour
    (an upright cylinder (base (3,), radius, height) round each free object)."""
    for base, radius, height in neighbours:
        dh = np.linalg.norm(points[:, :2] - np.asarray(base)[:2], axis=1) - radius - radii - SWEEP_MARGIN
        dz_low = (np.asarray(base)[2] - SWEEP_MARGIN) - (points[:, 2] + radii)
        dz_high = points[:, 2] - radii - (np.asarray(base)[2] + height + SWEEP_MARGIN)
        if np.any((dh < 0.0) & (dz_low < 0.0) & (dz_high < 0.0)):
            return True
    return False


def retract_sweeps_surface(sc: Scenario, pose, q, q_home, obj, grasp_height: float, samples: int = 24,
                           neighbours=()) -> bool:
    """Whether the joint-space retract (Eq. 33: a straight line in joint space to ``q_home``) from
    ``q`` would carry the held object ``obj`` (grasped ``grasp_height`` above its base, tool x
    down) below the top of the surface it was picked from while still over it, or would carry the
    gripper, the wrist or the held object into one of ``neighbours`` ((base (3,), radius, height) of
    the other objects standing there: a can 15 cm beside a picked carton was swept 16 cm, issue 19)."""
    surface = support_of(sc, obj.position)
    if surface is None:
        return False
    q, q_home = np.asarray(q, dtype=float), np.asarray(q_home, dtype=float)
    world_T_base = robot.arm_base_in_world(float(pose[0]), float(pose[1]), float(pose[2]))
    offset = np.array([grasp_height, 0.0, 0.0, 1.0])  # the base in the tool frame (sim/gripper.py)
    held_r = obj.footprint_radius
    for s in np.linspace(0.0, 1.0, samples):
        qs = q + s * (q_home - q)
        T = world_T_base @ tool_pose(qs)
        base = (T @ offset)[:3]
        if neighbours:
            frames = world_T_base @ joint_frames(qs)
            tcp, flange, wrist = T[:3, 3], frames[7, :3, 3], frames[6, :3, 3]  # LINK_CAPSULES: 6-7 wrist, 7-8 gripper
            held = (T @ np.array([grasp_height - held_r, 0.0, 0.0, 1.0]))[:3]
            pts = np.array([tcp, (tcp + flange) / 2.0, flange, (flange + wrist) / 2.0, wrist, held])
            rw = robot.LINK_CAPSULES[-2][2]
            rad = np.array([GRIPPER_RADIUS, GRIPPER_RADIUS, rw, rw, rw, held_r])
            if _near_a_neighbour(pts, rad, neighbours):
                return True
        over = surface.footprint_distance(base[:2]) < obj.footprint_radius + SWEEP_MARGIN
        if over and base[2] < surface.height + SWEEP_MARGIN:
            return True
        tcp = T[:3, 3]  # the fingers swing down as the tool turns toward its home orientation
        if surface.footprint_distance(tcp[:2]) < GRIPPER_RADIUS + SWEEP_MARGIN and tcp[2] - GRIPPER_RADIUS < surface.height + SWEEP_MARGIN:
            return True
    return False


def lift_pose(grasp: np.ndarray, sc: Scenario, base_xyz, radius: float, lift: float = LIFT_HEIGHT) -> np.ndarray:
    """The tool pose after a grasp: ``lift`` up and drawn back along the approach until the
    object (base ``base_xyz``, ``radius``) is beyond the edge of the surface it stood on.

    The top level then retracts the arm in joint space (Eq. 33), which carries the tool down
    and back toward the platform: an object still over the surface would be swept through its
    edge (a 30 cm bottle 15 cm in on a 1.0 m shelf did so, before this).
    """
    base = np.asarray(base_xyz, dtype=float)
    back = -np.asarray(grasp[:2, 2], dtype=float)
    back = back / max(float(np.linalg.norm(back)), 1e-9)
    surface = support_of(sc, base)
    out = lifted(grasp, lift)
    if surface is None:
        return out
    s = 0.0
    clear = max(radius, GRIPPER_RADIUS) + LIFT_BACKOFF_MARGIN  # the object and the fingers around it
    while s < LIFT_BACKOFF_MAX and surface.footprint_distance(base[:2] + s * back) < clear:
        s += 0.01
    return offset_along_approach(out, -s)


def grasp_pose(grasp_point, stand_xy) -> np.ndarray:
    """Tool pose with the tool centre at the grasp point, approaching from the stand point."""
    grasp_point = np.asarray(grasp_point, dtype=float)
    return approach_frame(grasp_point, grasp_point[:2] - np.asarray(stand_xy, dtype=float)[:2])


def pregrasp_pose(grasp: np.ndarray, standoff: float = robot.PREGRASP_STANDOFF) -> np.ndarray:
    """The visual-servo start pose: ``standoff`` back from the grasp along the approach."""
    return offset_along_approach(grasp, -standoff)


def place_pose(place_xyz, grasp_height: float, stand_xy, clearance: float = PLACE_DROP) -> np.ndarray:
    """Tool pose that holds the object's base ``clearance`` above the place point."""
    p = np.asarray(place_xyz, dtype=float)
    tool = p + np.array([0.0, 0.0, grasp_height + clearance])
    return approach_frame(tool, p[:2] - np.asarray(stand_xy, dtype=float)[:2])


def pose_distance(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (rad) between two poses."""
    dp = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return dp, math.acos(max(-1.0, min(1.0, c)))
