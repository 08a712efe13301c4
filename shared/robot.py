"""Physical description of the mobile manipulator, shared by the simulator and the controllers.

Frames (all right-handed, metres, radians):

* world: x right, y up (on the floor plan), z up from the floor.
* platform: origin on the floor between the two wheels, x forward, z up.
  Pose (x, y, theta) is the platform frame in the world.
* laser: the LMS291 scan plane, mounted at ``LASER_MOUNT`` in the platform frame,
  beams counted right to left (angle_min = -pi/2 for 180 degrees).
* arm base: the LWR 4 base flange, at ``ARM_MOUNT`` in the platform frame.
* tool: the gripper's tool centre point (between the fingertips), ``TOOL_OFFSET``
  along the flange z axis. The tool z axis is the approach direction.
* camera: the wrist camera, ``CAMERA_IN_TOOL`` in the tool frame; optical axis
  (camera z) along the tool z axis, image u along camera x, v along camera y.

The numbers are chosen to be close to the real robot (RMP200 data sheet,
KUKA LWR 4 DH table in docs/protocols.md, Schunk PG70 gripper); see docs/parameters.md.
"""

from __future__ import annotations

import math

import numpy as np

# --- Segway RMP200 -----------------------------------------------------------
WHEEL_DIAMETER = 0.48  # m, d_wheel of Eq. 9-12 (19" tyre)
WHEELBASE = 0.54  # m, d_wheelbase of Eq. 12 (track width)
FOOTPRINT_RADIUS = 0.40  # m, circle around the platform origin used for clearance
V_MAX = 1.0  # m/s, the controller's speed limit (the RMP itself allows 3.5 m/s)
A_MAX = 0.8  # m/s^2, linear acceleration limit enforced by platform control and the sim
YAW_RATE_MAX = 1.5  # rad/s
YAW_ACC_MAX = 3.0  # rad/s^2
COMMAND_TIMEOUT = 0.4  # s, the RMP holds a command this long, then treats it as zero
BRIDGE_COMMAND_TIMEOUT = 0.2  # s, the segway_rmp bridge sends zeros once cmd/wheels is this old
# m/s^2 (and rad/s^2), the RMP's stop when its commander is lost (a stale or missing command):
# 2.5 times A_MAX, the comfort limit platform control plans with, well within what a balancing
# RMP200 can brake (about 0.2 g, no wheel slip on a floor with mu > 0.3); the emulator ramps the
# same. From 0.4 m/s: 0.2 s to notice (BRIDGE_COMMAND_TIMEOUT) + 0.2 s of braking = at rest in 0.4 s.
EMERGENCY_DECEL = 2.0

# --- SICK LMS291 -------------------------------------------------------------
LASER_MOUNT = (0.25, 0.0, 0.30)  # x, y, z in the platform frame, facing forward
LASER_RANGE_MAX = 8.0  # m, the 8 m / cm mode
LASER_RESOLUTION = 0.01  # m, centimetre mode

# --- KUKA LWR 4 on the platform ----------------------------------------------
ARM_MOUNT = (0.05, 0.0, 0.62)  # x, y, z of the arm base in the platform frame (base z up)
TOOL_OFFSET = 0.16  # m, flange to the tool centre point (PG70 with fingers)
# The platform body the arm stands on: a cylinder of FOOTPRINT_RADIUS from the floor up to the arm
# base (ARM_MOUNT z). The arm's links other than its base column must stay out of it.
PLATFORM_BODY_HEIGHT = 0.62  # m
# rad, the retract configuration: folded forward over the base, the tool 0.42 m ahead of the
# arm base at 0.2 m above it, pointing down. docs/arm.md shows the older example (0, 0.6, 0, -1.6, 0, 0.9, 0),
# which folds the arm backwards (tool 0.55 m behind the base, outside the footprint) and
# leaves front targets at the elbow and wrist limits; see docs/arm.md.
ARM_HOME = (0.0, -0.3, 0.0, 2.0, 0.0, -0.8, 0.0)
# Joint accelerations are not given by KUKA for FRI; this is a conservative choice.
JOINT_ACCEL_LIMITS = tuple([math.radians(300.0)] * 7)  # rad/s^2

# --- Gripper (Schunk PG70) ---------------------------------------------------
GRIPPER_MAX_OPENING = 0.068  # m, stroke of the PG70 fingers
GRIPPER_SPEED = 0.08  # m/s, opening or closing speed
GRIPPER_TOLERANCE = 0.015  # m, how far off the finger axis an object may be and still be held

# --- Wrist camera ------------------------------------------------------------
CAMERA_WIDTH = 320
CAMERA_HEIGHT = 240
CAMERA_FOCAL_PX = 280.0  # focal length in pixels (about 60 degrees horizontal field of view)
CAMERA_IN_TOOL = (0.0, 0.0, -0.12)  # camera centre in the tool frame, behind the fingers


def camera_matrix() -> np.ndarray:
    """Pinhole intrinsics K (3x3) of the wrist camera."""
    return np.array(
        [
            [CAMERA_FOCAL_PX, 0.0, CAMERA_WIDTH / 2.0],
            [0.0, CAMERA_FOCAL_PX, CAMERA_HEIGHT / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )


def platform_to_world(x: float, y: float, theta: float) -> np.ndarray:
    """Homogeneous transform (4x4) of the platform frame in the world."""
    c, s = math.cos(theta), math.sin(theta)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


def arm_base_in_platform() -> np.ndarray:
    """Homogeneous transform (4x4) of the arm base in the platform frame."""
    T = np.eye(4)
    T[:3, 3] = ARM_MOUNT
    return T


def arm_base_in_world(x: float, y: float, theta: float) -> np.ndarray:
    """Arm base (4, 4) in the world for a platform pose: ``platform_to_world(x, y, theta) @
    arm_base_in_platform()`` written out (the platform turns about z, the mount only translates);
    the arm tick calls it every tick, where two np.eye and a product cost more than the maths."""
    c, s = math.cos(theta), math.sin(theta)
    mx, my, mz = ARM_MOUNT
    return np.array([[c, -s, 0.0, c * mx - s * my + x],
                     [s, c, 0.0, s * mx + c * my + y],
                     [0.0, 0.0, 1.0, mz],
                     [0.0, 0.0, 0.0, 1.0]])


def camera_in_tool() -> np.ndarray:
    """Homogeneous transform (4x4) of the camera in the tool frame."""
    T = np.eye(4)
    T[:3, 3] = CAMERA_IN_TOOL
    return T

# --- Green marker on graspable objects (shared by sim/camera.py and services/perception) ---
# Every graspable object carries a green label band around its body; a band looks the same
# from any horizontal approach direction, so the marker needs no orientation in the scenario.
MARKER_BAND_HEIGHT = 0.04  # m, height of the green band (a bottle label)
MARKER_HEIGHT_FRACTION = 0.5  # band centre at this fraction of the object height: the grasp height
# ... but never so low that a horizontal side grasp drags the wrist (capsule radius 0.055 m) and the
# gripper over the surface the object stands on: the band (and the grasp) sits at least this high
# above the object's base, as long as the fingers keep GRASP_TOP_MARGIN below the object's top.
SIDE_GRASP_MIN_HEIGHT = 0.075  # m: wrist capsule 0.055 m + 2 cm
GRASP_TOP_MARGIN = 0.02  # m, tool centre point at least this far below the object's top


def marker_height(object_height: float) -> float:
    """Height (m) of the marker band's centre above an object's base: where it is side-grasped.

    Half the height for tall objects (the paper's bottle: 0.125 m of 0.25 m); for short ones
    (under 0.15 m) raised to SIDE_GRASP_MIN_HEIGHT so the wrist and the gripper clear the surface,
    but kept GRASP_TOP_MARGIN below the top (docs/arm.md §7).
    """
    half = MARKER_HEIGHT_FRACTION * object_height
    return max(half, min(SIDE_GRASP_MIN_HEIGHT, object_height - GRASP_TOP_MARGIN))
# Pre-grasp pose of the visual servo: the tool point this far before the object's axis, on the
# horizontal line through the marker centre; the coordinator then moves the tool this far forward.
PREGRASP_STANDOFF = 0.10  # m

# Link capsules for collision checks: (first frame, last frame, radius m) between joint-frame
# origins of shared.kinematics.joint_frames (0 base, 2 shoulder, 4 elbow, 6 wrist, 7 flange, 8 tool).
# Radii are those of the LWR 4 housings (about 0.14 m across at the shoulder), rounded up.
LINK_CAPSULES = (
    (0, 2, 0.075),  # base column to the shoulder
    (2, 4, 0.070),  # upper arm
    (4, 6, 0.065),  # forearm
    (6, 7, 0.055),  # wrist
    (7, 8, 0.045),  # PG70 gripper body and fingers up to the tool centre point
)
LINK_NAMES = ("base_column", "upper_arm", "forearm", "wrist", "gripper")
