"""Manipulator Retract behaviour in joint space, Eq. 33."""

from __future__ import annotations

import math

import numpy as np

from shared.dynamics.exceptions import DynamicsError, ShapeError


def retract_velocity(q_cur, q_home, lambda_retract: float, qd_max: float) -> np.ndarray:
    """Eq. 33: qd = lambda dq/|dq| min(qd_max/lambda, |dq|), dq = q_home - q_cur.

    Returns a new array of q_cur's shape [rad/s]; |qd| <= qd_max (norm, hence also per joint).
    At q_home (dq = 0) it returns zeros, not NaN.
    """
    q_cur = np.asarray(q_cur, dtype=float)
    q_home = np.asarray(q_home, dtype=float)
    if q_cur.shape != q_home.shape:
        raise ShapeError(f"q_cur and q_home must have one shape, got {q_cur.shape} and {q_home.shape}")
    if not (lambda_retract > 0.0 and qd_max > 0.0):
        raise DynamicsError(f"lambda_retract and qd_max must be > 0, got {lambda_retract}, {qd_max}")
    dq = q_home - q_cur
    norm = math.sqrt(float(dq @ dq))
    if norm < 1e-12:
        return np.zeros_like(dq)
    return dq * (lambda_retract * min(qd_max / lambda_retract, norm) / norm)
