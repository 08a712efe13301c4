"""The independent safety layer: what the simulated robot does whatever its commander says.

On the real robot these are the safety laser scanner's protective field (it slows the base
to a stop before anything in front of it) and a collision monitor on the arm; here they act
on the commands the simulator applies, after the schemas and the authority check, so a
wrong or rogue command that got through cannot drive the robot into the map.

* **Base (protective field).** From an exact scan of the laser (its own coarse beams, not the
  published noisy one: a safety scanner has its own evaluation), the free distance ahead of the
  footprint circle; the forward speed is capped so that, braking at ``robot.A_MAX`` after one
  tick of reaction, the base stops ``PROTECTIVE_MARGIN`` before it. The field only looks
  forward, as the laser does (the base does not reverse, Eq. 13).
* **Arm (held clear).** Where the arm would come to rest, braking at its joint acceleration
  limits from its next state under the command, is checked against the map (walls, obstacles,
  floor, the platform body; not the objects it grasps): if that is closer than ``ARM_MARGIN``
  and closer than the arm is now, the command is replaced by zero (the arm brakes to a hold).

Each intervention is counted (``World.counters``: ``safety_platform_slowdowns`` ticks,
``safety_arm_holds`` ticks), reported on ``health/sim`` and in metrics.json (``safety``).
The margins are below what the bundled missions use (the default mission: the platform stops
0.25 m from the table, the arm's links 3.8 cm, the gripper 4.5 mm from the objects), so they
do not act in a normal run.
"""

from __future__ import annotations

import math

import numpy as np

from shared import kinematics, robot

PROTECTIVE_MARGIN = 0.05  # m, the base stops at least this far before what the laser sees
PROTECTIVE_BEAMS = 61  # beams over 180 degrees (3 degrees apart): enough for a 0.8 m footprint at < 8 m
ARM_MARGIN = 0.002  # m, the arm is held before coming closer than this to the map


def braking_stop(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Joints (7,) where the arm comes to rest from (q, qd) braking every joint at its
    acceleration limit (robot.JOINT_ACCEL_LIMITS): q + qd |qd| / (2 a)."""
    a = np.asarray(robot.JOINT_ACCEL_LIMITS)
    return np.clip(q + qd * np.abs(qd) / (2.0 * a), -kinematics.JOINT_LIMITS, kinematics.JOINT_LIMITS)


def protective_angles() -> np.ndarray:
    return np.linspace(-math.pi / 2, math.pi / 2, PROTECTIVE_BEAMS)


def free_distance_ahead(ranges: np.ndarray, angles: np.ndarray, mount_x: float = robot.LASER_MOUNT[0],
                        radius: float = robot.FOOTPRINT_RADIUS) -> float:
    """How far (m) the footprint circle (radius, at the platform origin) can move straight
    forward before it touches a laser return. ``ranges``/``angles`` (N,): beams of a laser at
    ``mount_x`` on the platform's x axis, facing forward."""
    x = mount_x + ranges * np.cos(angles)
    y = ranges * np.sin(angles)
    inside = (np.abs(y) < radius) & (x > 0.0)
    if not np.any(inside):
        return math.inf
    front = np.sqrt(radius ** 2 - y[inside] ** 2)  # the circle's front edge at each lateral offset
    return float(max(0.0, np.min(x[inside] - front)))


def speed_cap(free: float, dt: float, decel: float = robot.A_MAX, margin: float = PROTECTIVE_MARGIN) -> float:
    """The largest forward speed (m/s) from which the base, reacting after one tick ``dt`` and then
    braking at ``decel``, stops ``margin`` before ``free``: v dt + v^2 / (2 decel) = free - margin."""
    room = free - margin
    if room <= 0.0:
        return 0.0
    if not math.isfinite(room):
        return math.inf
    a = 1.0 / (2.0 * decel)
    return float((-dt + math.sqrt(dt * dt + 4.0 * a * room)) / (2.0 * a))
