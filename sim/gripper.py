"""Schunk PG70 parallel gripper: finite-speed fingers, grasp test, held and released objects.

Pure math. Objects are upright cylinders given by their base centre (3,), radius and height, or
upright boxes (sides and yaw too).
The fingers close along the tool y axis; the tool z axis is the approach direction.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from shared import robot
from shared.geometry import invert

# The fingers must squeeze across the cylinder: the closing axis (tool y) may tilt at most this
# much out of the horizontal plane.
MAX_FINGER_TILT = math.radians(30.0)
# Opening beyond the object's diameter at which a held object slips out of the fingers.
RELEASE_MARGIN = 0.002  # m


class GripperState(NamedTuple):
    """opening (m, between the fingers), holding (object name or None),
    held_offset (3,): the held object's base in the tool frame."""

    opening: float
    holding: str | None
    held_offset: np.ndarray | None


class Graspable(NamedTuple):
    """Where an object stands: base (3,), radius, height (m); a box (shape "box") also has its
    sides ``size`` (2,) and ``yaw`` (rad), and is as wide as its extent across the fingers."""

    base: np.ndarray
    radius: float
    height: float
    size: np.ndarray | None = None
    yaw: float = 0.0


def grip_width(T_world_tool: np.ndarray, obj: Graspable) -> float:
    """Width (m) of the object between the fingers (closing along tool y): a cylinder's diameter,
    a box's extent along the finger axis projected on the floor."""
    if obj.size is None:
        return 2.0 * obj.radius
    u = np.asarray(T_world_tool[:2, 1], dtype=float)
    n = float(np.linalg.norm(u))
    u = np.array([1.0, 0.0]) if n < 1e-9 else u / n
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    return float(obj.size[0] * abs(u[0] * c + u[1] * s) + obj.size[1] * abs(-u[0] * s + u[1] * c))


def initial_gripper() -> GripperState:
    return GripperState(robot.GRIPPER_MAX_OPENING, None, None)


def between_fingers(T_world_tool: np.ndarray, obj: Graspable) -> bool:
    """True when the object's axis passes within GRIPPER_TOLERANCE of the tool centre point, at a
    height on the object, with the fingers closing across it and the object narrower than the stroke."""
    tcp = T_world_tool[:3, 3]
    if grip_width(T_world_tool, obj) > robot.GRIPPER_MAX_OPENING:
        return False
    if not (obj.base[2] <= tcp[2] <= obj.base[2] + obj.height):
        return False
    if np.linalg.norm(tcp[:2] - obj.base[:2]) > robot.GRIPPER_TOLERANCE:
        return False
    finger_axis = T_world_tool[:3, 1]
    return abs(float(finger_axis[2])) <= math.sin(MAX_FINGER_TILT)


def step_gripper(state: GripperState, close: bool, dt: float, T_world_tool: np.ndarray,
                 objects: dict[str, Graspable]) -> tuple[GripperState, str | None]:
    """Move the fingers for dt s towards closed (close) or open, at GRIPPER_SPEED.

    Returns the new state and an event: "grasp" when the fingers closed on an object between
    them this step, "release" when they opened off a held object, else None. Closing with no
    object between the fingers closes them fully (an empty grasp).
    """
    travel = robot.GRIPPER_SPEED * dt
    if close:
        if state.holding is not None:
            return state, None
        target = 0.0
        candidate = None
        for name in sorted(objects):
            obj = objects[name]
            width = grip_width(T_world_tool, obj)
            if between_fingers(T_world_tool, obj) and width <= state.opening + 1e-9:
                candidate = name
                target = width
                break
        opening = max(state.opening - travel, target)
        if candidate is not None and opening <= target + 1e-9:
            base = objects[candidate].base
            offset = (invert(T_world_tool) @ np.append(base, 1.0))[:3]
            return GripperState(target, candidate, offset), "grasp"
        return GripperState(opening, None, None), None
    opening = min(state.opening + travel, robot.GRIPPER_MAX_OPENING)
    if state.holding is not None:
        held_width = grip_width(T_world_tool, objects[state.holding]) if state.holding in objects else 0.0
        # Fully open always lets go: an object within RELEASE_MARGIN of the stroke (the scenario
        # allows 2 r up to GRIPPER_MAX_OPENING) would otherwise never come free.
        if opening > held_width + RELEASE_MARGIN or opening >= robot.GRIPPER_MAX_OPENING:
            return GripperState(opening, None, None), "release"
        return GripperState(opening, state.holding, state.held_offset), None
    return GripperState(opening, None, None), None


def held_object_base(T_world_tool: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """World position (3,) of a held object's base: it moves rigidly with the tool."""
    return (T_world_tool @ np.append(offset, 1.0))[:3]


def resting_height(xy: np.ndarray, z: float, surfaces: list[tuple[Callable[[np.ndarray], float], float]]) -> float:
    """Height (m) a released object falls to: the highest surface top under its centre that is not
    above it (within 1 cm), else the floor. ``surfaces``: (footprint_distance(p) -> m, top m)."""
    best = 0.0
    for distance, top in surfaces:
        if distance(xy) <= 0.0 and top <= z + 0.01 and top > best:
            best = top
    return best
