"""KUKA LWR 4 joint model: velocity commands integrated under position/velocity/acceleration limits.

The limits are those of ``shared.kinematics``. A command that would break one is clipped, never
obeyed, and the clip is counted. The position limit is kept by braking in time: a joint never
moves faster than the speed from which it can still stop before its limit at full deceleration.
Pure math.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shared import kinematics, robot

# The link capsules are a robot fact (shared/robot.py): the simulator checks them, the viewer draws them.
LINK_CAPSULES = robot.LINK_CAPSULES
LINK_NAMES = robot.LINK_NAMES
GRIPPER_CAPSULE = len(LINK_CAPSULES) - 1

# Mass of each capsule (kg) at its midpoint, for the arm's centre of mass (balance drift).
LINK_MASSES = (2.5, 4.0, 3.5, 2.0, 1.5)


class SimArmState(NamedTuple):
    """q (7,) rad and qd (7,) rad/s."""

    q: np.ndarray
    qd: np.ndarray


class ArmLimitCounts(NamedTuple):
    """Joints whose command was clipped in the last step, per limit (0..7 each); invalid: non-finite."""

    velocity: int
    acceleration: int
    position: int
    invalid: int


def braking_speed(distance: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    """Largest speed v >= 0 with v*dt + v^2/(2a) <= distance: after this step the joint can still
    stop within the distance left to its limit (the discrete stop is shorter than the continuous one)."""
    d = np.maximum(distance, 0.0)
    return -accel * dt + np.sqrt((accel * dt) ** 2 + 2.0 * accel * d)


class VelocityBounds(NamedTuple):
    """Per-joint (7,) speed bounds for the next step, each (lower, upper) rad/s."""

    velocity: tuple[np.ndarray, np.ndarray]
    acceleration: tuple[np.ndarray, np.ndarray]
    position: tuple[np.ndarray, np.ndarray]

    def combined(self) -> tuple[np.ndarray, np.ndarray]:
        """The intersection; where the boxes do not meet, lower = upper."""
        upper = np.minimum.reduce([self.velocity[1], self.acceleration[1], self.position[1]])
        lower = np.maximum.reduce([self.velocity[0], self.acceleration[0], self.position[0]])
        return np.minimum(lower, upper), upper


def velocity_bounds(state: SimArmState, dt: float) -> VelocityBounds:
    """Velocity, acceleration and braking-to-the-position-limit boxes for the next joint speeds."""
    q, qd = state.q, state.qd
    vmax, amax, qmax = kinematics.VELOCITY_LIMITS, kinematics.ACCEL_LIMITS, kinematics.JOINT_LIMITS
    return VelocityBounds(
        velocity=(-vmax, vmax),
        acceleration=(qd - amax * dt, qd + amax * dt),
        position=(-braking_speed(q + qmax, amax, dt), braking_speed(qmax - q, amax, dt)),
    )


def step_arm(state: SimArmState, qd_cmd, dt: float) -> tuple[SimArmState, ArmLimitCounts]:
    """Apply the commanded joint speeds (7,) rad/s for dt s; non-finite entries count as 0.

    A clipped joint is counted under the limit that bound it (the tightest box on that side).
    """
    cmd = np.asarray(qd_cmd, dtype=float).reshape(kinematics.N_JOINTS)
    bad = ~np.isfinite(cmd)
    cmd = np.where(bad, 0.0, cmd)
    bounds = velocity_bounds(state, dt)
    lower, upper = bounds.combined()
    qd = np.clip(cmd, lower, upper)
    clipped = np.abs(qd - cmd) > 1e-12
    side = (cmd > qd).astype(int)  # 1: the upper bound bound it, 0: the lower
    boxes = np.stack([np.where(side == 1, b[1], -b[0]) for b in bounds])  # (3, 7), the binding side
    binding = np.argmin(boxes, axis=0)  # 0 velocity, 1 acceleration, 2 position
    hits = [int((clipped & (binding == i)).sum()) for i in range(3)]
    q = np.clip(state.q + qd * dt, -kinematics.JOINT_LIMITS, kinematics.JOINT_LIMITS)
    return SimArmState(q, qd), ArmLimitCounts(hits[0], hits[1], hits[2], int(bad.sum()))


def link_points(frames: np.ndarray) -> np.ndarray:
    """Capsule end points (n_capsules, 2, 3) from joint frames (9, 4, 4), in the frames' frame."""
    return np.array([[frames[a, :3, 3], frames[b, :3, 3]] for a, b, _ in LINK_CAPSULES])


def capsule_radii() -> np.ndarray:
    return np.array([r for _, _, r in LINK_CAPSULES])


def arm_com_in_base(q) -> np.ndarray:
    """Centre of mass (3,) of the arm in the arm-base frame (link masses at capsule midpoints)."""
    pts = link_points(kinematics.joint_frames(q))
    mids = pts.mean(axis=1)
    m = np.array(LINK_MASSES)
    return (m[:, None] * mids).sum(axis=0) / m.sum()


def arm_com_forward(q) -> float:
    """The arm CoM's forward offset (m) from the wheel axle, in the platform frame."""
    return float(robot.ARM_MOUNT[0] + arm_com_in_base(q)[0])


arm_base_in_world = robot.arm_base_in_world  # arm base (4, 4) in the world for a platform pose


def tool_in_world(x: float, y: float, theta: float, q) -> np.ndarray:
    """Tool centre point (4, 4) in the world: world <- platform <- arm base <- tool."""
    return arm_base_in_world(x, y, theta) @ kinematics.tool_pose(q)
