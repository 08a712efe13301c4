"""Per-joint velocity box of the IK (docs/protocols.md, "The inverse kinematics of the paper's ref. [23]").

The box for the next control period h is the intersection of what the
acceleration limit can reach from the current velocity, the velocity limit,
and the position bound: the fastest velocity from which the joint can still
brake to a stop before its position limit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class VelocityBox(NamedTuple):
    """Joint velocity bounds [rad/s], each (7,); ``lower <= upper`` holds elementwise."""

    lower: np.ndarray
    upper: np.ndarray


def braking_velocity_bound(distance: np.ndarray, accel: np.ndarray, h: float) -> np.ndarray:
    """Fastest velocity toward a limit ``distance`` away that can still stop in time [rad/s].

    Discrete grid of period h: the joint moves h·v this step, then slows by
    a·h per step. Stopping after j further steps covers
    ``h(j+1)v − a h² j(j+1)/2``, so ``v_j = distance/(h(j+1)) + a h j/2``. The
    true braking distance is the largest of these, so the bound is the least
    v_j, whose real minimiser is ``j* = sqrt(2 distance/(a h²)) − 1``; the two
    grid points around it are "this step and the next". A negative distance
    (already past the limit) gives ``distance/h``: back to the limit in one step.
    """
    distance = np.asarray(distance, dtype=float)
    accel = np.asarray(accel, dtype=float)
    positive = np.maximum(distance, 0.0)
    # j0 + 1 = max(floor(j*), 0) + 1 = max(floor(j* + 1), 1); a negative distance gives j0 = 0.
    k0 = np.maximum(np.floor(np.sqrt(positive * (2.0 / (h * h)) / accel)), 1.0)
    half_ah = 0.5 * h * accel
    v0 = distance / (h * k0) + half_ah * (k0 - 1.0)
    v1 = distance / (h * (k0 + 1.0)) + half_ah * k0
    # distance <= 0 gives k0 = 1, so v0 = distance/h exactly, and v1 = distance/(2h) + a h/2 is larger.
    return np.minimum(v0, v1)


def velocity_box(
    q: np.ndarray,
    qd: np.ndarray,
    h: float,
    joint_limits: np.ndarray,
    velocity_limits: np.ndarray,
    accel_limits: np.ndarray,
) -> VelocityBox:
    """Velocity box for the next period (7,) each: acceleration reach ∩ velocity limit ∩ position bound.

    Args:
        q: joint positions [rad] (7,).
        qd: current (last commanded) joint velocities [rad/s] (7,).
        h: control period [s].
        joint_limits: symmetric position limits [rad] (7,).
        velocity_limits: [rad/s] (7,).
        accel_limits: [rad/s²] (7,).

    Where the bounds cross (upper < lower, e.g. too fast to brake within the
    acceleration limit) lower is set to upper: the position limit wins.
    """
    n = q.shape[0]
    # Both sides in one call: distances to the upper limits, then to the lower ones.
    pos = braking_velocity_bound(np.concatenate([joint_limits - q, q + joint_limits]), np.concatenate((accel_limits, accel_limits)), h)
    reach = h * accel_limits
    upper = np.minimum(np.minimum(qd + reach, velocity_limits), pos[:n])
    lower = np.maximum(np.maximum(qd - reach, -velocity_limits), -pos[n:])
    return VelocityBox(np.minimum(lower, upper), upper)
