"""Geometry of the green marker band and of the pre-grasp pose. Pure math, no I/O.

The marker is a band of height ``MARKER_BAND_HEIGHT`` around a vertical cylindrical object
(``radius``), centred ``shared.robot.marker_height(height)`` above the object's base. Seen from a
camera, the visible part of the band is bounded by the arc of its top edge between the two
silhouette tangents and the arc of its bottom edge: ``visible_band_outline`` returns exactly
that outline (sampled), which both the simulated camera (rendering) and the visual servo
(desired area) use, so the desired numbers are derived from the same model the camera draws.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared.exceptions import GeometryError
from shared.geometry import invert, transform
from shared.robot import MARKER_BAND_HEIGHT, PREGRASP_STANDOFF, marker_height

ARC_SAMPLES = 33  # points per visible arc: chord error r(1-cos(pi/64)) < 0.1 mm for r <= 0.1 m


class ImagePolygonStats(NamedTuple):
    """Area and centroid of a polygon in the image.

    area: [px^2]; u, v: centroid [px].
    """

    area: float
    u: float
    v: float


def marker_centre(base, height: float, marker: float | None = None) -> np.ndarray:
    """Marker centre (3,) in the world: on the object's axis at band mid-height (the grasp point),
    ``marker`` above the base (a scenario object's ``marker_height``), else ``marker_height(height)``."""
    base = np.asarray(base, dtype=float)
    return base + np.array([0.0, 0.0, marker_height(height) if marker is None else float(marker)])


def visible_arc_angles(axis_xy, radius: float, eye_xy, samples: int = ARC_SAMPLES) -> np.ndarray:
    """Angles (samples,) [rad] around a vertical cylinder of the surface visible from eye_xy.

    The visible arc spans +-acos(r/d) around the direction from the axis to the eye (d: horizontal
    distance eye-axis); its ends are the silhouette tangent lines.

    Raises:
        GeometryError: the eye is inside the cylinder (d <= r).
    """
    offset = np.asarray(eye_xy, dtype=float)[:2] - np.asarray(axis_xy, dtype=float)[:2]
    d = float(math.hypot(offset[0], offset[1]))
    if d <= radius * (1.0 + 1e-9):
        raise GeometryError(f"eye at {d:.4f} m from the axis is inside the cylinder of radius {radius} m")
    facing = math.atan2(offset[1], offset[0])
    half = math.acos(radius / d)
    return np.linspace(facing - half, facing + half, samples)


def visible_band_outline(axis_xy, radius: float, z_low: float, z_high: float, eye) -> np.ndarray:
    """Outline (2*ARC_SAMPLES, 3) in the world of the visible part of a vertical cylinder band.

    Top arc from one silhouette edge to the other, then the bottom arc back: a closed polygon
    whose projection is the band's projection (the visible surface is front-facing, so it is
    not self-occluded).
    """
    angles = visible_arc_angles(axis_xy, radius, eye)
    axis_xy = np.asarray(axis_xy, dtype=float)[:2]
    ring = axis_xy + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    top = np.column_stack([ring, np.full(len(angles), z_high)])
    bottom = np.column_stack([ring[::-1], np.full(len(angles), z_low)])
    return np.vstack([top, bottom])


def marker_outline(base, radius: float, height: float, eye) -> np.ndarray:
    """World outline (2*ARC_SAMPLES, 3) of the visible marker band of an object seen from eye (3,)."""
    centre = marker_centre(base, height)
    half = MARKER_BAND_HEIGHT / 2.0
    return visible_band_outline(centre[:2], radius, centre[2] - half, centre[2] + half, eye)


def face_band_outline(centre, half_width: float, eye) -> np.ndarray:
    """World outline (4, 3) of the marker band on the flat face of a box object seen face-on from
    eye (3,): the face ``half_width`` in front of the axis through ``centre`` (3,), toward the eye,
    ``2 half_width`` wide. The coordinator approaches a box square to the face whose width the
    fingers close on (services/coordinator/grasping.py), so this is what the pre-grasp pose sees."""
    centre = np.asarray(centre, dtype=float)
    toward = np.asarray(eye, dtype=float)[:2] - centre[:2]
    n = float(np.linalg.norm(toward))
    if n <= half_width * (1.0 + 1e-9):
        raise GeometryError(f"eye at {n:.4f} m from the axis is inside the box (half width {half_width} m)")
    toward = toward / n
    side = np.array([-toward[1], toward[0]])
    mid = centre[:2] + half_width * toward
    half = MARKER_BAND_HEIGHT / 2.0
    a, b = mid - half_width * side, mid + half_width * side
    return np.array([[*a, centre[2] + half], [*b, centre[2] + half], [*b, centre[2] - half], [*a, centre[2] - half]])


def project_points(K: np.ndarray, T_world_camera: np.ndarray, points_world) -> np.ndarray:
    """Pixel coordinates (N, 2) of world points (N, 3) through a pinhole camera.

    Raises:
        GeometryError: a point is not in front of the camera (camera z <= 0).
    """
    pts = np.atleast_2d(np.asarray(points_world, dtype=float))
    T_camera_world = invert(np.asarray(T_world_camera, dtype=float))
    cam = pts @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    if np.any(cam[:, 2] <= 1e-9):
        raise GeometryError("a point lies behind the camera; it has no projection")
    uvw = cam @ np.asarray(K, dtype=float).T
    return uvw[:, :2] / uvw[:, 2:3]


def polygon_stats(uv: np.ndarray) -> ImagePolygonStats:
    """Area [px^2] and centroid of a simple polygon (N, 2) by the shoelace formula."""
    x, y = uv[:, 0], uv[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    signed = 0.5 * float(np.sum(cross))
    if abs(signed) < 1e-12:
        return ImagePolygonStats(0.0, float(np.mean(x)), float(np.mean(y)))
    cu = float(np.sum((x + xn) * cross)) / (6.0 * signed)
    cv = float(np.sum((y + yn) * cross)) / (6.0 * signed)
    return ImagePolygonStats(abs(signed), cu, cv)


def projected_marker(K, T_world_camera, base, radius: float, height: float, shape: str = "cylinder") -> ImagePolygonStats:
    """Area and centroid of the marker band's projection, i.e. what an ideal detector measures.

    shape "box": the band on the face of a box object seen face-on (``face_band_outline``), ``radius``
    its half width."""
    eye = np.asarray(T_world_camera, dtype=float)[:3, 3]
    if shape == "box":
        outline = face_band_outline(marker_centre(base, height), radius, eye)
    else:
        outline = marker_outline(base, radius, height, eye)
    return polygon_stats(project_points(K, T_world_camera, outline))


def pregrasp_tool_pose(centre, approach_yaw: float, standoff: float = PREGRASP_STANDOFF) -> np.ndarray:
    """World pose (4, 4) of the tool at the pre-grasp pose for a marker centre (3,).

    The convention of the gripper and the coordinator (sim/gripper.py,
    services/coordinator/grasping.py): tool z (approach) horizontal along approach_yaw [rad],
    tool x straight down, the fingers closing along tool y = z x x. The camera image is then
    turned a quarter: u points down, v to the left of the approach. The tool point sits
    ``standoff`` [m] before the centre; moving the tool ``standoff`` along its z reaches it.
    """
    z_axis = np.array([math.cos(approach_yaw), math.sin(approach_yaw), 0.0])
    x_axis = np.array([0.0, 0.0, -1.0])
    y_axis = np.cross(z_axis, x_axis)
    R = np.column_stack([x_axis, y_axis, z_axis])
    return transform(R, np.asarray(centre, dtype=float) - standoff * z_axis)
