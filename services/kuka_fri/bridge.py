"""FRI device side of the bridge: answer every measurement at once; Zenoh-free, one thread.

``FriBridge.run(stop)`` receives measurement datagrams on its UDP socket and
answers each from the same thread before doing anything else (decide_command is
a few microseconds). Joint states go to ``on_joints(msg)`` at ``publish_rate``;
``set_command(qd)`` takes the latest ``cmd/arm`` from any thread.

The independent safety layer (shared/safety.py, ``ArmGuard``): whatever ``cmd/arm`` says, the
bridge holds the arm's position when its braking stop would come within ``ARM_MARGIN`` of what
the bridge knows without a map, the floor and the platform body the arm stands on (fixed in the
arm's base frame). The map's obstacles would need the base's pose in the map, which only
localization's estimate gives, not a safety-rated source: the simulator's layer checks them, the
bridge does not. Each held cycle is counted (``safety_arm_holds``).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from services.kuka_fri import protocol as p
from services.kuka_fri.commander import CommandDecision, JointVelocityEstimator, decide_command
from services.kuka_fri.exceptions import BadDatagram
from shared.safety import ArmGuard

log = logging.getLogger("mobman.kuka_fri")

COUNTER_NAMES = (
    "measurements", "answers", "bad_datagrams", "missing_frames", "late_datagrams",
    "timeouts", "device_lost_events", "stale_command_cycles", "low_quality_cycles", "socket_errors", "callback_errors",
    "safety_arm_holds",
)
SAFETY_HOLD = "safety: too near the floor or the platform"


@dataclass(frozen=True)
class FriSettings:
    bind: tuple[str, int] = ("127.0.0.1", p.DEFAULT_PORT)
    cmd_timeout: float = 0.2  # s: cmd/arm older than this is stale (4 periods of the 20 Hz arm control)
    publish_rate: float = 100.0  # Hz of sensor/joints (FRI itself runs at up to 1 kHz)
    late_factor: float = 1.5  # a measurement later than this many sample times after the last is late
    device_timeout: float = 0.5  # s without a measurement: the controller counts as lost
    rt_priority: int = 0  # SCHED_FIFO priority of the UDP thread (1..99; 0 = normal scheduling)
    arm_guard: bool = True  # hold the arm clear of the floor and the platform body (shared/safety.py)


def _sample_time(m: np.ndarray) -> float:
    t = float(m["intf"]["desiredMsrSampleTime"])
    return t if 0.0 < t < 0.1 else 0.001


class FriBridge:
    def __init__(self, settings: FriSettings, on_joints: Callable[[dict], None]) -> None:
        self.settings = settings
        self.on_joints = on_joints
        self.counters = {k: 0 for k in COUNTER_NAMES}
        self.device_lost = True
        self.mode = "none"
        self.reason = "no measurement yet"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(settings.bind)
        self.address = self.sock.getsockname()
        self._send_seq = 0
        self._last_seq: int | None = None
        self._last_rx = 0.0
        self._last_pub = 0.0
        self._q_cmd: np.ndarray | None = None
        self._command: tuple[np.ndarray, float] | None = None  # (qd, monotonic receipt time)
        self._qd = JointVelocityEstimator()
        self.guard = ArmGuard()
        self.rt_priority = 0  # the SCHED_FIFO priority actually obtained

    def set_command(self, qd: np.ndarray, now: float | None = None) -> None:
        """Latest cmd/arm (7,) rad/s; a single reference assignment, safe from a callback thread."""
        self._command = (np.asarray(qd, dtype=float).copy(), time.monotonic() if now is None else now)

    def fresh_command(self, now: float) -> np.ndarray | None:
        cmd = self._command
        if cmd is None or now - cmd[1] > self.settings.cmd_timeout:
            return None
        return cmd[0]

    def health(self) -> dict:
        return {**self.counters, "device_lost": int(self.device_lost), "command_mode": self.mode, "hold_reason": self.reason,
                "rt_priority": self.rt_priority, "arm_guard": "on" if self.settings.arm_guard else "off",
                "arm_body_clearance_m": round(min(self.guard.clearance, 1e3), 4)}

    def close(self) -> None:
        self.sock.close()

    def handle_datagram(self, buf: bytes, sender: tuple[str, int], now: float) -> None:
        try:
            m = p.decode_measurement(buf)
        except BadDatagram:
            self.counters["bad_datagrams"] += 1
            return
        gap = self._check_timing(m, now)
        qd_cmd = self.fresh_command(now)
        decision = decide_command(m, self._q_cmd, qd_cmd)
        if decision.mode == "move" and self.settings.arm_guard:
            held = p.mirrored_joint_positions(m) if self._q_cmd is None else self._q_cmd
            if not self.guard.allows(held, qd_cmd, now):
                decision = CommandDecision(np.asarray(held, dtype=float), "hold", SAFETY_HOLD)
                self.counters["safety_arm_holds"] += 1
        self._q_cmd = decision.joint_positions
        self._send_seq = (self._send_seq + 1) & 0xFFFF
        try:
            self.sock.sendto(p.encode(p.build_answer(m, self._send_seq, decision.joint_positions)), sender)
            self.counters["answers"] += 1
        except OSError:
            self.counters["socket_errors"] += 1
        if decision.reason == "cmd/arm stale":
            self.counters["stale_command_cycles"] += 1
        elif decision.reason == "quality below OK":
            self.counters["low_quality_cycles"] += 1
        self.mode, self.reason = decision.mode, decision.reason
        q = m["data"]["msrJntPos"].astype(float)
        qd = self._qd.update(q, gap * _sample_time(m))
        if now - self._last_pub >= 1.0 / self.settings.publish_rate:
            self._last_pub = now
            try:
                self.on_joints({"q": q, "qd": qd})
            except Exception:  # a failing publisher must never stop the answers
                self.counters["callback_errors"] += 1
                if self.counters["callback_errors"] in (1, 10, 100) or self.counters["callback_errors"] % 1000 == 0:  # rate-limited
                    log.exception("publishing joints failed (%d so far)", self.counters["callback_errors"])

    def _check_timing(self, m: np.ndarray, now: float) -> int:
        """Count gaps and lateness; returns the sequence gap to the previous measurement (0: none)."""
        self.counters["measurements"] += 1
        seq = int(m["head"]["sendSeqCount"])
        gap = 0
        if self._last_seq is not None and not self.device_lost:
            gap = (seq - self._last_seq) & 0xFFFF
            if gap >= 0x8000:  # reordered or repeated: not a gap
                gap = 0
            if gap > 1:
                self.counters["missing_frames"] += gap - 1
            if gap and now - self._last_rx > self.settings.late_factor * _sample_time(m) * gap:
                self.counters["late_datagrams"] += 1
        self._last_seq = seq
        self._last_rx = now
        self.device_lost = False
        return gap

    def _enter_realtime(self) -> None:
        """SCHED_FIFO for the calling thread, if asked for and allowed (needs CAP_SYS_NICE)."""
        if self.settings.rt_priority <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.settings.rt_priority))
            self.rt_priority = self.settings.rt_priority
        except (OSError, AttributeError) as exc:  # not permitted, or not Linux: run, but say so
            log.warning("SCHED_FIFO %d refused (%s): normal scheduling", self.settings.rt_priority, exc)

    def run(self, stop: threading.Event) -> None:
        self._enter_realtime()
        self.sock.settimeout(0.05)
        while not stop.is_set():
            try:
                buf, sender = self.sock.recvfrom(2048)
            except TimeoutError:
                buf = None
            except OSError:  # e.g. ICMP port unreachable after the controller went away
                if stop.is_set():
                    break
                self.counters["socket_errors"] += 1
                stop.wait(0.01)
                continue
            now = time.monotonic()
            if buf is not None:
                self.handle_datagram(buf, sender, now)
            elif not self.device_lost and now - self._last_rx > self.settings.device_timeout:
                self.counters["timeouts"] += 1
                self.counters["device_lost_events"] += 1
                self.device_lost = True
                self.reason = "controller silent"
                self._q_cmd = None  # the arm may have been moved meanwhile: restart from its mirrored position
