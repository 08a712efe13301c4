"""Forward kinematics and geometric Jacobian of the KUKA LWR 4 with the gripper tool.

Standard Denavit-Hartenberg, all a_i = 0 (PROTOCOLS.md, "KUKA LWR 4 kinematics"):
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


# Constant part of each DH step: A_i = Rz(q_i) @ B_i with B_i = Tz(d_i) Rx(alpha_i).
_B = np.zeros((N_JOINTS, 4, 4))
_B[:, 0, 0] = 1.0
_B[:, 1, 1] = _COS_ALPHA
_B[:, 1, 2] = -_SIN_ALPHA
_B[:, 2, 1] = _SIN_ALPHA
_B[:, 2, 2] = _COS_ALPHA
_B[:, 2, 3] = DH_D
_B[:, 3, 3] = 1.0
_RZ_TEMPLATE = np.zeros((N_JOINTS, 4, 4))
_RZ_TEMPLATE[:, 2, 2] = 1.0
_RZ_TEMPLATE[:, 3, 3] = 1.0
_EYE4 = np.eye(4)


def joint_frames(q) -> np.ndarray:
    """Frames of the arm (9, 4, 4) in the arm-base frame.

    Index 0 is the arm base (identity), 1..7 the DH frames after each joint
    (7 = flange), 8 the tool centre point.
    """
    q = _check_q(q)
    cq, sq = np.cos(q), np.sin(q)
    rz = _RZ_TEMPLATE.copy()
    rz[:, 0, 0] = cq
    rz[:, 0, 1] = -sq
    rz[:, 1, 0] = sq
    rz[:, 1, 1] = cq
    A = rz @ _B  # (7, 4, 4): Rz(q) Tz(d) Rx(alpha), a = 0
    frames = np.empty((N_JOINTS + 2, 4, 4))
    frames[0] = _EYE4
    frames[1] = T = A[0]
    for i in range(1, N_JOINTS):
        T = np.matmul(T, A[i], out=frames[i + 1])  # frame i+1 = frame i · A_i, written in place
    frames[N_JOINTS + 1] = T
    frames[N_JOINTS + 1, :3, 3] += robot.TOOL_OFFSET * T[:3, 2]
    return frames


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
    frames = joint_frames(q)
    return _jacobian_from_frames(frames, frames[N_JOINTS + 1, :3, 3])


def tool_pose_and_jacobian(q) -> tuple[np.ndarray, np.ndarray]:
    """Tool pose (4, 4) and its Jacobian (6, 7), from one forward-kinematics pass."""
    frames = joint_frames(q)
    T = frames[N_JOINTS + 1]
    return T, _jacobian_from_frames(frames, T[:3, 3])


def frames_and_jacobian(q) -> tuple[np.ndarray, np.ndarray]:
    """All frames (9, 4, 4) (see :func:`joint_frames`) and the tool Jacobian (6, 7), one pass.

    For callers that need other link points too (obstacle distances of the elbow and wrist).
    """
    frames = joint_frames(q)
    return frames, _jacobian_from_frames(frames, frames[N_JOINTS + 1, :3, 3])


def point_jacobian(frames: np.ndarray, link: int, point) -> np.ndarray:
    """Linear-velocity Jacobian (3, 7) of a point rigidly attached to frame ``link``.

    ``frames`` is the output of :func:`joint_frames`; ``point`` is in the arm-base
    frame. Only joints 1..link move a point on frame ``link`` (link 8 = tool).
    """
    n = min(int(link), N_JOINTS)
    return _jacobian_from_frames(frames, np.asarray(point, dtype=float), n)[:3]
