"""3-DOF image-based visual servo (paper §V-A). Pure math: features in, tool twist out.

The tool orientation is held fixed, so only the tool position is servoed: the blob centre
drives the two lateral DOF, the blob size the approach (the paper: "Two of these dof are
controlled using the location of the blob, which should be centered in the image. The last
dof is controlled by the size of the blob.").

The camera is rigidly mounted with axes parallel to the tool's (``shared.robot.CAMERA_IN_TOOL``
is a pure translation along the tool z), so a tool-frame linear velocity is also the camera's
linear velocity. For a point at depth Z with normalised image coordinates (x, y), a camera
translating with (vx, vy, vz) sees (point-feature interaction matrix, translation part)

    x' = -vx / Z + x vz / Z,    y' = -vy / Z + y vz / Z,    and the area  a ~ 1 / Z^2.

The law (``servo_twist``) estimates the depth from the area, Z_hat = Z* sqrt(a* / a), and sets

    vx = k_lat Z_hat (x - x*),   vy = k_lat Z_hat (y - y*),   vz = k_depth (Z_hat - Z*),

i.e. the gains times the *offset* (Z_hat (x - x*), Z_hat (y - y*), Z_hat - Z*) to the goal, which makes the image error decay at the rate k_lat and the depth error at the rate k_depth;
the twist is then scaled down as a whole (direction kept) to at most ``max_speed``
(``shared.visual_servo.servo_law``). The offset is published with the frame's stamp so that the
arm can servo toward the goal the frame saw, whatever the latency (shared/visual_servo.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from shared.marker_geometry import marker_centre, pregrasp_tool_pose, projected_marker
from shared.robot import PREGRASP_STANDOFF, camera_in_tool, camera_matrix
from shared.visual_servo import servo_law


@dataclass(frozen=True)
class ServoParams:
    """Gains and limits of the visual servo."""

    gain_lateral: float = 1.5  # 1/s: 5 cm lateral error to 5 mm in ln(10)/1.5 = 1.5 s
    gain_depth: float = 1.0  # 1/s: the area-based depth is noisier than the centroid; approach gently
    max_speed: float = 0.10  # m/s, norm of the tool twist (a careful final approach)


class DesiredFeatures(NamedTuple):
    """Image features at the pre-grasp pose.

    u, v: marker centroid [px]; area: marker area [px^2]; depth: camera to the object's axis
    along the optical axis [m] (Z*); standoff: tool point to the object's axis [m].
    """

    u: float
    v: float
    area: float
    depth: float
    standoff: float


class ServoOutput(NamedTuple):
    """One servo step.

    twist: (3,) tool-frame linear velocity [m/s]. error_u, error_v: centroid minus desired [px];
    error_area: (a - a*) / a* (dimensionless); depth_estimate: Z_hat [m]; depth_error: Z_hat - Z*
    [m]; approach: whether the depth DOF was servoed; saturated: whether max_speed scaled the twist.
    """

    twist: np.ndarray
    error_u: float
    error_v: float
    error_area: float
    depth_estimate: float
    depth_error: float
    approach: bool
    saturated: bool
    offset: np.ndarray  # (3,) tool frame [m]: the displacement to the pre-grasp pose this frame sees
    gains: np.ndarray  # (3,) tool frame [1/s]: twist = gains * offset before the speed limit


ZERO_TWIST = np.zeros(3)


def desired_features(
    radius: float,
    height: float = 0.25,
    standoff: float = PREGRASP_STANDOFF,
    K: np.ndarray | None = None,
    T_tool_camera: np.ndarray | None = None,
    shape: str = "cylinder",
) -> DesiredFeatures:
    """Marker centroid and area seen at the pre-grasp pose, from the band model the camera draws.

    The object (radius, height [m]) stands at the origin; the tool is placed at
    ``pregrasp_tool_pose`` (approach along +x, ``standoff`` before the axis) and the marker band's
    visible outline is projected through K and the camera mount. The object height only fixes
    where the band is, not what it looks like, so any height gives the same features. shape "box":
    a box object of half width ``radius`` seen square to a face (shared.marker_geometry).
    """
    K = camera_matrix() if K is None else np.asarray(K, dtype=float)
    T_tool_camera = camera_in_tool() if T_tool_camera is None else np.asarray(T_tool_camera, dtype=float)
    base = np.zeros(3)
    T_world_camera = pregrasp_tool_pose(marker_centre(base, height), 0.0, standoff) @ T_tool_camera
    seen = projected_marker(K, T_world_camera, base, radius, height, shape)
    depth = float(standoff - T_tool_camera[2, 3])
    return DesiredFeatures(seen.u, seen.v, seen.area, depth, float(standoff))


def servo_twist(
    u: float,
    v: float,
    area: float,
    desired: DesiredFeatures,
    K: np.ndarray,
    params: ServoParams = ServoParams(),
    approach: bool = True,
    R_tool_camera: np.ndarray | None = None,
) -> ServoOutput:
    """Tool-frame linear velocity (3,) that moves the marker to (u*, v*) with area a* (§V-A).

    approach=False (e.g. the blob is cut by the image border, so its area is wrong) servoes the
    two lateral DOF only, with the depth taken as Z*. R_tool_camera (3, 3) maps the camera-frame
    velocity into the tool frame; default the mount of ``shared.robot.camera_in_tool()``.
    """
    R = camera_in_tool()[:3, :3] if R_tool_camera is None else np.asarray(R_tool_camera, dtype=float)
    # The camera's axes are parallel to the tool's (a signed permutation), so per-axis gains map too.
    gains = np.abs(R) @ np.array([params.gain_lateral, params.gain_lateral, params.gain_depth])
    if not (area > 0.0 and math.isfinite(area) and math.isfinite(u) and math.isfinite(v)):
        return ServoOutput(ZERO_TWIST.copy(), 0.0, 0.0, 0.0, 0.0, 0.0, False, False, ZERO_TWIST.copy(), gains)
    fx, fy = float(K[0, 0]), float(K[1, 1])
    error_u, error_v = u - desired.u, v - desired.v
    z_hat = desired.depth * math.sqrt(desired.area / area) if approach else desired.depth
    depth_error = z_hat - desired.depth
    offset_camera = np.array([z_hat * error_u / fx, z_hat * error_v / fy, depth_error if approach else 0.0])
    offset = R @ offset_camera if np.all(np.isfinite(offset_camera)) else offset_camera
    if not np.all(np.isfinite(offset)) or not math.isfinite(float(np.linalg.norm(gains * offset))):
        # A degenerate area (e.g. 1e-320 px) overflowed the depth estimate: command nothing.
        return ServoOutput(ZERO_TWIST.copy(), error_u, error_v, 0.0, 0.0, 0.0, False, False, ZERO_TWIST.copy(), gains)
    twist, saturated = servo_law(offset, gains, params.max_speed)
    return ServoOutput(twist, error_u, error_v, (area - desired.area) / desired.area, z_hat, depth_error,
                       approach, saturated, offset, gains)
