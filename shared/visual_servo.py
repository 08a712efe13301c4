"""The visual servo's control law, and its compensation for the camera pipeline's latency.

Perception (services/perception/ibvs.py) measures, from one camera frame, the tool-frame
displacement that would bring the tool to the pre-grasp pose (the *offset*: the image errors
scaled by the estimated depth, and the depth error). The law turns an offset into a tool twist:

    v = G · offset,   G = diag(k_lat, k_lat, k_depth),   then scaled to ‖v‖ ≤ max_speed.

A frame is old by the time its twist reaches the arm: the render or exposure, the camera hop,
perception and the arm's own period. On the simulator in lockstep that is one tick; through a
real camera on a loaded machine it was 0.1–2 s, and a velocity law that keeps applying an old
error overshoots by the distance the tool moved meanwhile: the servo oscillated (docs/hardware.md).
The offset is a *place*, not a speed: the goal the frame saw is the tool pose when the frame was
taken, moved by the offset. The arm knows where its tool was then (its joint readings carry the
same clock's stamps), so it servoes toward that fixed goal (``compensated_offset``). With no
latency this is exactly the law above; with any latency it does not overshoot, because the goal
does not move with the tool.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np


def servo_law(offset: np.ndarray, gains: np.ndarray, max_speed: float) -> tuple[np.ndarray, bool]:
    """Tool twist (3,) [m/s] for a tool-frame ``offset`` (3,) [m]: G·offset, scaled as a whole
    (direction kept) to at most ``max_speed``. Returns (twist, saturated)."""
    twist = np.asarray(gains, dtype=float) * np.asarray(offset, dtype=float)
    speed = float(np.linalg.norm(twist))
    if not math.isfinite(speed):
        return np.zeros(3), False
    if speed > max_speed:
        return twist * (max_speed / speed), True
    return twist, False


def compensated_offset(offset_at_frame: np.ndarray, T_at_frame: np.ndarray, T_now: np.ndarray) -> np.ndarray:
    """The offset of the frame's goal from the tool now, in the tool frame now (3,).

    T_at_frame, T_now (4, 4): the tool pose (arm base frame) when the frame was taken and now.
    The goal is p_frame + R_frame · offset; seen from the tool now it is R_now^T (goal − p_now).
    """
    goal = T_at_frame[:3, 3] + T_at_frame[:3, :3] @ np.asarray(offset_at_frame, dtype=float)
    return T_now[:3, :3].T @ (goal - T_now[:3, 3])


class PoseHistory:
    """Recent tool poses by stamp, to look up where the tool was when a camera frame was taken.

    ``at(stamp)`` interpolates the position linearly between the two samples around ``stamp``
    (the rotation is the nearer sample's: the servo holds the tool orientation); a stamp after
    the newest sample gets the newest; a stamp older than the oldest kept sample (``span`` s)
    gets None — the frame is too old to be used.
    """

    def __init__(self, span: float = 3.0):
        self.span = float(span)
        self._stamps: deque[float] = deque()
        self._poses: deque[np.ndarray] = deque()

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp: float, T: np.ndarray) -> None:
        if not math.isfinite(stamp):
            return
        if self._stamps and stamp <= self._stamps[-1]:
            if stamp == self._stamps[-1]:
                return  # the same reading seen again
            self.clear()  # the clock went back (a restart): what is kept is of another run
        self._stamps.append(float(stamp))
        self._poses.append(np.array(T, dtype=float))
        while self._stamps and self._stamps[0] < stamp - self.span:
            self._stamps.popleft()
            self._poses.popleft()

    def clear(self) -> None:
        self._stamps.clear()
        self._poses.clear()

    def latest(self) -> np.ndarray | None:
        """The newest pose, or None before the first."""
        return self._poses[-1] if self._poses else None

    def at(self, stamp: float) -> np.ndarray | None:
        if not self._stamps or not math.isfinite(stamp) or stamp < self._stamps[0]:
            return None
        if stamp >= self._stamps[-1]:
            return self._poses[-1]
        stamps = self._stamps
        i = bisect.bisect_right(stamps, stamp)  # stamps[i-1] <= stamp < stamps[i]
        t0, t1 = stamps[i - 1], stamps[i]
        a = (stamp - t0) / (t1 - t0)
        T0, T1 = self._poses[i - 1], self._poses[i]
        T = np.array(T0 if a < 0.5 else T1)
        T[:3, 3] = (1.0 - a) * T0[:3, 3] + a * T1[:3, 3]
        return T
