"""Joint-position commanding for FRI: what to send back each cycle. Pure: arrays in, arrays out.

Rules (docs/protocols.md): outside CMD, or with the drives off, mirror the KRC's
commanded position + offset so both sides stay in step. In CMD, with quality >= OK
and a fresh ``cmd/arm``, integrate q̇ (clipped to the velocity limits) over the
command sample time and clip to the joint limits; otherwise hold the last command.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from services.kuka_fri import protocol as p
from shared.kinematics import JOINT_LIMITS, VELOCITY_LIMITS

LIMIT_MARGIN = np.radians(1.0)  # rad kept free of each joint limit: the KRC faults on touching it
DEFAULT_CYCLE = 0.001  # s, if the measurement carries no command sample time


class CommandDecision(NamedTuple):
    """joint_positions: (7,) rad to send; mode: "mirror", "hold" or "move"; reason: why not "move" ("" if moving)."""

    joint_positions: np.ndarray
    mode: str
    reason: str


def integrate_joint_command(q_cmd: np.ndarray, qd: np.ndarray, dt: float) -> np.ndarray:
    """q_cmd + clip(qd, ±VELOCITY_LIMITS)·dt, clipped to ±(JOINT_LIMITS − margin). (7,) -> (7,)."""
    qd = np.clip(np.asarray(qd, dtype=float), -VELOCITY_LIMITS, VELOCITY_LIMITS)
    bound = JOINT_LIMITS - LIMIT_MARGIN
    return np.clip(np.asarray(q_cmd, dtype=float) + qd * dt, -bound, bound)


def decide_command(measurement: np.ndarray, q_cmd: np.ndarray | None, qd: np.ndarray | None) -> CommandDecision:
    """The joint positions answering one measurement.

    measurement: a decoded FRI measurement record; q_cmd: (7,) the last position sent, or None
    before the first; qd: (7,) rad/s the fresh ``cmd/arm`` velocity, or None when stale/missing.
    """
    intf = measurement["intf"]
    mirror = p.mirrored_joint_positions(measurement)
    if int(intf["state"]) != p.FriState.CMD or int(measurement["robot"]["power"]) == 0:
        return CommandDecision(mirror, "mirror", "monitor mode" if int(intf["state"]) != p.FriState.CMD else "power off")
    held = mirror if q_cmd is None else np.asarray(q_cmd, dtype=float)
    if int(intf["quality"]) < p.FriQuality.OK:
        return CommandDecision(held, "hold", "quality below OK")
    if qd is None or not np.all(np.isfinite(qd)) or np.shape(qd) != (p.N_JOINTS,):
        return CommandDecision(held, "hold", "cmd/arm stale")
    dt = float(intf["desiredCmdSampleTime"])
    dt = dt if 0.0 < dt < 0.1 else DEFAULT_CYCLE
    return CommandDecision(integrate_joint_command(held, qd, dt), "move", "")


class JointVelocityEstimator:
    """qd from successive measured positions (finite difference over the sample time, low-passed).

    The KRC's float32 time stamp loses millisecond resolution after a few hours, so the
    interval is the sample time times the sequence gap instead.
    """

    def __init__(self, smoothing: float = 0.2) -> None:
        self.smoothing = smoothing  # weight of the newest difference; 0.2 at 1 kHz ≈ 5 ms time constant
        self._q: np.ndarray | None = None
        self.qd = np.zeros(p.N_JOINTS)

    def update(self, q: np.ndarray, dt: float) -> np.ndarray:
        """q: (7,) rad measured now; dt: s since the previous measurement. Returns qd (7,) rad/s."""
        q = np.asarray(q, dtype=float)
        if self._q is not None and dt > 0.0:
            raw = (q - self._q) / dt
            self.qd = (1.0 - self.smoothing) * self.qd + self.smoothing * raw
        self._q = q
        return self.qd.copy()
