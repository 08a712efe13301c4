"""Forward kinematics and geometric Jacobian of the KUKA LWR 4 with the gripper tool.

Standard Denavit-Hartenberg, all a_i = 0 (docs/protocols.md, "KUKA LWR 4 kinematics and limits"):
frame i is frame i-1 rotated by q_i about z, moved d_i along z, then rotated
alpha_i about the new x. Frame 7 is the flange; the tool centre point is
``shared.robot.TOOL_OFFSET`` further along the flange z axis.

All results are in the arm-base frame. Pure math: arrays in, arrays out.
"""

from __future__ import annotations

import math

import numpy as np

from shared import robot

N_JOINTS = 7

DH_D = np.array([0.3105, 0.0, 0.4, 0.0, 0.39, 0.0, 0.078])  # m
DH_ALPHA = np.array([math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, 0.0])

JOINT_LIMITS = np.radians([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0])  # rad, symmetric +-
VELOCITY_LIMITS = np.radians([110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0])  # rad/s
ACCEL_LIMITS = np.asarray(robot.JOINT_ACCEL_LIMITS, dtype=float)  # rad/s^2

_COS_ALPHA = np.cos(DH_ALPHA)
_SIN_ALPHA = np.sin(DH_ALPHA)
# Exact zeros instead of 6e-17 so q = 0 poses are clean.
_COS_ALPHA[np.abs(_COS_ALPHA) < 1e-12] = 0.0


def _check_q(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (N_JOINTS,):
        raise ValueError(f"joint vector must have shape (7,), got {q.shape}")
    return q


_DH = tuple(zip(_COS_ALPHA.tolist(), _SIN_ALPHA.tolist(), DH_D.tolist()))  # (cos alpha_i, sin alpha_i, d_i)
_BASE_FRAME = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def _chain(q) -> tuple[list[float], list[tuple[float, ...]]]:
    """The DH recursion on plain floats: frames 0..8 as one list (16 numbers each, row-major),
    and for each joint i its axis and origin (z and p of frame i-1), for the Jacobian.

    With a_i = 0, A_i = Rz(q_i) Tz(d_i) Rx(alpha_i) turns the axes x, y, z and the origin p
    of frame i-1 (the columns of its pose) into those of frame i:
    u = c y - s x, x' = c x + s y, y' = cos(alpha) u + sin(alpha) z,
    z' = cos(alpha) z - sin(alpha) u, p' = p + d z (c, s = cos q_i, sin q_i). Seven joints
    are too few for numpy: its per-call cost would be most of the time.
    """
    q = _check_q(q)
    x0, x1, x2, y0, y1, y2, z0, z1, z2, p0, p1, p2 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0
    flat = list(_BASE_FRAME)
    joints = []
    for c, s, (ca, sa, d) in zip(np.cos(q).tolist(), np.sin(q).tolist(), _DH):
        joints.append((z0, z1, z2, p0, p1, p2))
        p0, p1, p2 = p0 + d * z0, p1 + d * z1, p2 + d * z2
        u0, u1, u2 = c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2
        x0, x1, x2 = c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2
        y0, y1, y2, z0, z1, z2 = (ca * u0 + sa * z0, ca * u1 + sa * z1, ca * u2 + sa * z2,
                                  ca * z0 - sa * u0, ca * z1 - sa * u1, ca * z2 - sa * u2)
        flat += (x0, y0, z0, p0, x1, y1, z1, p1, x2, y2, z2, p2, 0.0, 0.0, 0.0, 1.0)
    off = robot.TOOL_OFFSET  # the tool centre point: the flange moved along its z axis
    flat += (x0, y0, z0, p0 + off * z0, x1, y1, z1, p1 + off * z1, x2, y2, z2, p2 + off * z2, 0.0, 0.0, 0.0, 1.0)
    return flat, joints  # type: ignore[return-value]  # six floats per joint: (z, p)


def joint_frames(q) -> np.ndarray:
    """Frames of the arm (9, 4, 4) in the arm-base frame.

    Index 0 is the arm base (identity), 1..7 the DH frames after each joint
    (7 = flange), 8 the tool centre point.
    """
    return np.array(_chain(q)[0]).reshape(N_JOINTS + 2, 4, 4)


def tool_pose(q) -> np.ndarray:
    """Tool centre point pose (4, 4) in the arm-base frame."""
    return joint_frames(q)[N_JOINTS + 1]


def _jacobian_from_frames(frames: np.ndarray, point: np.ndarray, n_joints: int = N_JOINTS) -> np.ndarray:
    """Geometric Jacobian (6, 7) of ``point`` for the joint axes in ``frames``.

    Joint i turns about the z axis of frame i-1. Joints beyond ``n_joints``
    do not move the point (columns are zero), which serves links before the tool.
    """
    J = np.zeros((6, N_JOINTS))
    z = frames[:n_joints, :3, 2].T  # (3, n) joint axes
    r = point[:, None] - frames[:n_joints, :3, 3].T  # (3, n) joint origin to point
    # z x r, written out: np.cross costs more than the product itself for 7 columns
    J[0, :n_joints] = z[1] * r[2] - z[2] * r[1]
    J[1, :n_joints] = z[2] * r[0] - z[0] * r[2]
    J[2, :n_joints] = z[0] * r[1] - z[1] * r[0]
    J[3:, :n_joints] = z
    return J


def jacobian(q) -> np.ndarray:
    """Geometric Jacobian (6, 7) of the tool point, rows [v; omega], in the arm-base frame."""
    return frames_and_jacobian(q)[1]


def tool_pose_and_jacobian(q) -> tuple[np.ndarray, np.ndarray]:
    """Tool pose (4, 4) and its Jacobian (6, 7), from one forward-kinematics pass."""
    frames, J = frames_and_jacobian(q)
    return frames[N_JOINTS + 1], J


def frames_and_jacobian(q) -> tuple[np.ndarray, np.ndarray]:
    """All frames (9, 4, 4) (see :func:`joint_frames`) and the tool Jacobian (6, 7), one pass.

    For callers that need other link points too (obstacle distances of the elbow and wrist).
    The Jacobian is :func:`_jacobian_from_frames` of the tool point, on plain floats like the frames.
    """
    flat, joints = _chain(q)
    tx, ty, tz = flat[-13], flat[-9], flat[-5]  # tool centre point (last frame, column 3)
    columns = []
    for zx, zy, zz, ox, oy, oz in joints:  # joint i turns about z of frame i-1: [z x (t - o); z]
        rx, ry, rz = tx - ox, ty - oy, tz - oz
        columns.append((zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx, zx, zy, zz))
    return np.array(flat).reshape(N_JOINTS + 2, 4, 4), np.array(columns).T


def point_jacobian(frames: np.ndarray, link: int, point) -> np.ndarray:
    """Linear-velocity Jacobian (3, 7) of a point rigidly attached to frame ``link``.

    ``frames`` is the output of :func:`joint_frames`; ``point`` is in the arm-base
    frame. Only joints 1..link move a point on frame ``link`` (link 8 = tool).
    """
    n = min(int(link), N_JOINTS)
    return _jacobian_from_frames(frames, np.asarray(point, dtype=float), n)[:3]
