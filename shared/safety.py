"""The independent safety layer's maths, shared by the simulator (sim/safety.py) and the actuator
bridges (services/segway_rmp, services/kuka_fri). Pure: arrays in, numbers out.

* **Protective field** (the base): the free distance ahead of the footprint circle from a laser
  scan, and the largest forward speed from which the base, reacting after ``dt`` and braking at
  ``decel``, stops ``PROTECTIVE_MARGIN`` before it. ``ProtectiveField`` is the bridge's version:
  it keeps the newest ``sensor/scan`` and caps the forward speed from it (its age counts as
  reaction time; a scan that stopped coming stops the base, as a safety scanner's own fault does).
* **Arm held clear**: where the arm comes to rest braking at its joint acceleration limits
  (``braking_stop``), and its clearance to what a bridge knows without a map: the floor and the
  platform body it stands on (``body_clearance``, in the platform frame).
"""

from __future__ import annotations

import math

import numpy as np

from shared import kinematics, robot

PROTECTIVE_MARGIN = 0.05  # m, the base stops at least this far before what the laser sees
ARM_MARGIN = 0.002  # m, the arm is held before coming closer than this to the map
SCAN_TIMEOUT = 0.5  # s: a field without a newer scan is blind, and the base is stopped (6 LMS291 periods at 13 Hz)
MIN_VALID_RANGE = 0.02  # m: nearer returns are the scanner's own error codes, not an obstacle
CAPSULE_SAMPLES = 5  # points along each link capsule for body_clearance


def braking_stop(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Joints (7,) where the arm comes to rest from (q, qd) braking every joint at its
    acceleration limit (robot.JOINT_ACCEL_LIMITS): q + qd |qd| / (2 a)."""
    a = np.asarray(robot.JOINT_ACCEL_LIMITS)
    return np.clip(q + qd * np.abs(qd) / (2.0 * a), -kinematics.JOINT_LIMITS, kinematics.JOINT_LIMITS)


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


def scan_free_distance(msg: dict) -> float:
    """``free_distance_ahead`` of a ``sensor/scan`` message; no return (``range_max`` or beyond) and
    the scanner's error codes (below MIN_VALID_RANGE) are no obstacle."""
    ranges = np.asarray(msg["ranges"], dtype=float)
    angles = float(msg["angle_min"]) + float(msg["angle_increment"]) * np.arange(ranges.size)
    valid = np.isfinite(ranges) & (ranges >= MIN_VALID_RANGE) & (ranges < float(msg["range_max"]))
    return free_distance_ahead(ranges[valid], angles[valid])


class ProtectiveField:
    """A bridge's protective field: the newest scan's free distance -> the forward speed cap.

    ``on_scan`` runs in a subscriber callback (a few hundred beams: microseconds of numpy),
    ``cap`` in the device loop. Before the first scan the field is not armed (a bridge without a
    laser, on the bench) and caps nothing; once armed, a scan older than ``timeout`` caps to 0.
    """

    def __init__(self, decel: float = robot.A_MAX, margin: float = PROTECTIVE_MARGIN, timeout: float = SCAN_TIMEOUT):
        self.decel, self.margin, self.timeout = decel, margin, timeout
        self._last: tuple[float, float] | None = None  # (free distance m, monotonic receipt)

    def on_scan(self, msg: dict, now: float) -> None:
        self._last = (scan_free_distance(msg), now)  # one reference assignment: safe across threads

    @property
    def armed(self) -> bool:
        return self._last is not None

    @property
    def free(self) -> float:
        """m ahead in the newest scan (inf before the first)."""
        return math.inf if self._last is None else self._last[0]

    def blind(self, now: float) -> bool:
        last = self._last
        return last is not None and now - last[1] > self.timeout

    def cap(self, now: float, reaction: float) -> float:
        """Forward speed cap (m/s) now: ``reaction`` (s, e.g. one command period) plus the scan's age
        before the base starts braking."""
        last = self._last
        if last is None:
            return math.inf
        age = now - last[1]
        if age > self.timeout:
            return 0.0
        return speed_cap(last[0], reaction + max(0.0, age), self.decel, self.margin)


def _capsule_points(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (n, 3) along every link capsule in the platform frame, their radii (n,) and capsule index (n,)."""
    frames = robot.arm_base_in_platform() @ kinematics.joint_frames(q)
    s = np.linspace(0.0, 1.0, CAPSULE_SAMPLES)
    pts, radii, index = [], [], []
    for i, (a, b, r) in enumerate(robot.LINK_CAPSULES):
        pa, pb = frames[a, :3, 3], frames[b, :3, 3]
        pts.append(pa + s[:, None] * (pb - pa))
        radii.append(np.full(CAPSULE_SAMPLES, r))
        index.append(np.full(CAPSULE_SAMPLES, i))
    return np.vstack(pts), np.concatenate(radii), np.concatenate(index)


def body_clearance(q: np.ndarray) -> float:
    """Least clearance (m) of the arm at joints q (7,) to the floor and to the platform body (a cylinder
    of FOOTPRINT_RADIUS up to PLATFORM_BODY_HEIGHT; the base column stands on it and is not checked
    against it). Negative: in contact."""
    pts, radii, index = _capsule_points(np.asarray(q, dtype=float))
    floor = pts[:, 2] - radii
    rho = np.hypot(pts[:, 0], pts[:, 1])
    out_h = rho - robot.FOOTPRINT_RADIUS  # > 0 outside the cylinder's side
    out_v = pts[:, 2] - robot.PLATFORM_BODY_HEIGHT  # > 0 above its top
    outside = np.hypot(np.maximum(out_h, 0.0), np.maximum(out_v, 0.0))
    inside = np.maximum(out_h, out_v)  # <= 0 inside: minus the depth to the nearest face
    body = np.where((out_h > 0.0) | (out_v > 0.0), outside, inside) - radii
    body = body[index != 0]
    return float(min(floor.min(), body.min() if body.size else math.inf))


GUARD_PERIOD = 0.02  # s between two verdicts of ArmGuard (a forward kinematics and capsule check is ~0.1-0.6 ms)


class ArmGuard:
    """A bridge's hold on the arm: may it go on at ``qd`` from ``q``?

    No if the arm's braking stop from where it will be at the next verdict (``q + qd GUARD_PERIOD``)
    comes closer than ``margin`` to the floor or the platform body, and closer than it is now (so a
    command that takes it away is always let through). The verdict is kept for ``period`` or until
    the command changes, so a 1 kHz loop pays for one check every ``period``.
    """

    def __init__(self, period: float = GUARD_PERIOD, margin: float = ARM_MARGIN):
        self.period, self.margin = period, margin
        self._verdict: tuple[bool, float, int] | None = None  # (allowed, when, id of the command judged)
        self.clearance = math.inf  # m, the arm's clearance at the last verdict

    def allows(self, q: np.ndarray, qd: np.ndarray, now: float) -> bool:
        v = self._verdict
        if v is not None and v[2] == id(qd) and now - v[1] < self.period:
            return v[0]
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        self.clearance = body_clearance(q)
        then = body_clearance(braking_stop(q + qd * self.period, qd))
        allowed = not (then < self.margin and then < self.clearance)
        self._verdict = (allowed, now, id(qd))
        return allowed
