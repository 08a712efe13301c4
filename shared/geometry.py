"""Small rigid-body helpers: angles, rotations, homogeneous transforms. Pure math."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """Wrap an angle (or array of angles) to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform(R: np.ndarray | None = None, p=None) -> np.ndarray:
    """Homogeneous 4x4 transform from a rotation (3x3) and a translation (3)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous transform, without a general matrix inverse."""
    R = T[:3, :3]
    out = np.zeros((4, 4))
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    out[3, 3] = 1.0
    return out


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3) of a rotation matrix: R = exp([w]x), |w| <= pi."""
    # Plain floats: for one 3x3 matrix numpy's per-call overhead is most of the cost.
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    cos_angle = (r00 + r11 + r22 - 1.0) / 2.0
    if cos_angle > 1.0:  # clip to [-1, 1] (a NaN stays NaN)
        cos_angle = 1.0
    elif cos_angle < -1.0:
        cos_angle = -1.0
    angle = math.acos(cos_angle)
    skew = np.array([r21 - r12, r02 - r20, r10 - r01])
    if angle < 1e-9:
        return 0.5 * skew
    if math.pi - angle < 1e-6:
        # Near pi the skew part vanishes; take the axis from the symmetric part.
        M = (R + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(M)))
        axis = M[:, k] / math.sqrt(max(M[k, k], 1e-12))
        return angle * axis / np.linalg.norm(axis)
    return angle * skew / (2.0 * math.sin(angle))


def rotation_exp(w) -> np.ndarray:
    """Rotation matrix of an axis-angle vector (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    k = w / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def pose_error(T_cur: np.ndarray, T_des: np.ndarray) -> np.ndarray:
    """6-vector (dx, dy, dz, wx, wy, wz) taking T_cur to T_des, both expressed in the base frame."""
    dp = T_des[:3, 3] - T_cur[:3, 3]
    dw = rotation_log(T_des[:3, :3] @ T_cur[:3, :3].T)
    return np.concatenate([dp, dw])


def point_segment_distance(p, a, b) -> tuple[float, np.ndarray]:
    """Distance from point p to the segment a-b (any dimension), and the closest point."""
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom < 1e-18 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
    closest = a + t * ab
    return float(np.linalg.norm(p - closest)), closest


def on_the_way(along: np.ndarray, lateral: np.ndarray, length: float, radius: float) -> np.ndarray:
    """Mask of points "on the way" along a straight path of ``length`` from the origin: ahead
    (along >= 0) and closer than ``radius`` to the segment. Points are given by their coordinate
    along the path and their lateral distance from it (Eq. 18 and Eq. 30 on the way)."""
    beyond = np.clip(along - max(length, 0.0), 0.0, None)
    return (along >= 0.0) & (np.hypot(beyond, lateral) < radius)
