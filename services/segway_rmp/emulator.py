"""Segway RMP200 emulator: a 100 Hz CAN burst, 0x413 commands, faults on demand.

Two transports: the in-process python-can ``virtual`` bus (unit tests), and slcan
over a pty (cross-process: python-can's virtual bus does not cross processes and
udp_multicast is not allowed). With slcan the bridge opens the pty's slave path
with ``--interface slcan --channel <path>``; the emulator speaks Lawicel ASCII on
the master.

The model follows docs/protocols.md: it holds a command for ``robot.COMMAND_TIMEOUT``
(0.4 s), then ramps speed and turn to zero; it moves only in tractor mode; it
starts disabled so the bridge's start-up configuration matters.

Run as its own process: ``python -m services.segway_rmp.emulator``. Prints
``READY <slave path>``, then reads commands on stdin: ``garbage N``, ``drop N``,
``stop``, ``resume``, ``stats`` (one JSON line), ``quit``.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass

import can
import numpy as np

from services.segway_rmp import protocol as p
from services.segway_rmp.exceptions import MalformedFrame
from shared import robot
from shared.emulation import ThreadedEmulator, serve_fault_commands
from shared.slcan import SlcanPtyTransport

CYCLE_S = 0.01  # the RMP sends its burst every 10 ms
RAMP_DECEL = robot.EMERGENCY_DECEL  # m/s^2 and rad/s^2 of the ramp to zero after a stale command
DROPPED_ID = 0x403  # the frame left out of a burst by the ``drop`` fault


class VirtualTransport:
    """python-can virtual bus, in-process only."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)

    def send(self, ident: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False))

    def send_malformed(self) -> None:
        self.bus.send(can.Message(arbitration_id=0x402, data=b"\x01\x02\x03", is_extended_id=False))

    def receive(self) -> list[tuple[int, bytes]]:
        out = []
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
        return out

    def close(self) -> None:
        self.bus.shutdown()


@dataclass
class RmpModel:
    """Base state. Velocities in m/s and rad/s, distances in m, yaw in rad."""

    turn_scale: str = "deg7.8"
    mode: int = p.OperationalMode.DISABLED
    velocity_scale: int = 16
    cmd_v: float = 0.0
    cmd_w: float = 0.0
    cmd_age: float = math.inf
    v: float = 0.0
    w: float = 0.0
    dist_left: float = 0.0
    dist_right: float = 0.0
    dist_fore_aft: float = 0.0
    yaw: float = 0.0
    cmd_v_counts: int = 0
    cmd_turn_counts: int = 0

    def apply(self, data: bytes) -> None:
        c = p.decode_command(data)
        self.cmd_v_counts, self.cmd_turn_counts = c.velocity_counts, c.turn_counts
        self.cmd_v = c.velocity_counts / p.RMP200.per_mps * self.velocity_scale / 16.0
        self.cmd_w = c.turn_counts / p.TURN_SCALES[self.turn_scale]
        self.cmd_age = 0.0
        if c.config_id == p.ConfigId.OPERATIONAL_MODE and c.config_param in (1, 2, 3):
            self.mode = c.config_param
        elif c.config_id == p.ConfigId.MAX_VELOCITY_SCALE and 0 <= c.config_param <= 16:
            self.velocity_scale = c.config_param
        elif c.config_id == p.ConfigId.RESET_INTEGRATORS:
            if c.config_param & 0x01:
                self.dist_right = 0.0
            if c.config_param & 0x02:
                self.dist_left = 0.0
            if c.config_param & 0x04:
                self.yaw = 0.0
            if c.config_param & 0x08:
                self.dist_fore_aft = 0.0

    def step(self, dt: float) -> None:
        self.cmd_age += dt
        held = self.cmd_age <= robot.COMMAND_TIMEOUT and self.mode == p.OperationalMode.TRACTOR
        if held:
            self.v, self.w = self.cmd_v, self.cmd_w
        else:  # ramp to zero, never a jump
            dv = RAMP_DECEL * dt
            self.v -= max(-dv, min(dv, self.v))
            self.w -= max(-dv, min(dv, self.w))
        half = self.w * robot.WHEELBASE / 2.0
        self.dist_left += (self.v - half) * dt
        self.dist_right += (self.v + half) * dt
        self.dist_fore_aft += self.v * dt
        self.yaw += self.w * dt

    def burst(self) -> list[tuple[int, bytes]]:
        s = p.RMP200
        per_rad = s.per_deg * 180.0 / math.pi
        half = self.w * robot.WHEELBASE / 2.0
        r = lambda x: int(round(x))  # noqa: E731
        return [
            (0x400, bytes(8)),
            (0x401, p.pack_slots(0, 0, 0, 0)),
            (0x402, p.pack_slots(r((self.v - half) * s.per_mps), r((self.v + half) * s.per_mps), r(self.w * per_rad), 0)),
            (0x403, p.pack_i32_slots(r(self.dist_left * s.per_m), r(self.dist_right * s.per_m))),
            (0x404, p.pack_i32_slots(r(self.dist_fore_aft * s.per_m), r(self.yaw / (2 * math.pi) * s.per_rev))),
            (0x405, p.pack_slots(0, 0, 0, 0)),
            (0x406, p.pack_slots(int(self.mode), 0, r((12.0 - 1.4) / 0.0125), r(72.0 * 4))),
            (0x407, p.pack_slots(self.cmd_v_counts, self.cmd_turn_counts, 0, 0)),
        ]


class RmpEmulator(ThreadedEmulator):
    """The model on a transport, in a thread at 100 Hz. ``inject(cmd)`` applies faults."""

    def __init__(self, transport, turn_scale: str = "deg7.8") -> None:
        self.transport = transport
        self.model = RmpModel(turn_scale=turn_scale)
        self.commands_rx: deque[float] = deque(maxlen=20000)  # monotonic receipt times of 0x413
        self.config_rx: list[tuple[int, int]] = []
        self.bad_commands = 0
        self.garbage = 0
        self.drop = 0
        self.stopped = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def path(self) -> str | None:
        return getattr(self.transport, "path", None)

    def inject(self, command: str) -> None:
        parts = command.split()
        if not parts:
            return
        n = int(parts[1]) if len(parts) > 1 else 1
        with self._lock:
            if parts[0] == "garbage":
                self.garbage += n
            elif parts[0] == "drop":
                self.drop += n
            elif parts[0] == "stop":
                self.stopped = True
            elif parts[0] == "resume":
                self.stopped = False
            else:
                raise ValueError(f"unknown fault command {command!r}")

    def stats(self) -> dict:
        with self._lock:
            t = np.array(self.commands_rx)
        dt = np.diff(t) if t.size > 2 else np.zeros(1)
        return {
            "commands": int(t.size), "bad_commands": self.bad_commands,
            "rate_hz": float(1.0 / np.median(dt)) if np.median(dt) > 0 else 0.0,
            "interval_p50_ms": float(np.percentile(dt, 50) * 1e3), "interval_p99_ms": float(np.percentile(dt, 99) * 1e3),
            "jitter_std_ms": float(np.std(dt) * 1e3),
            "mode": int(self.model.mode), "v": self.model.v, "w": self.model.w,
            "cmd_v_counts": self.model.cmd_v_counts, "cmd_turn_counts": self.model.cmd_turn_counts,
        }

    thread_name = "rmp-emulator"

    def _release(self) -> None:
        self.transport.close()


    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self._receive()
            now = time.monotonic()
            if now >= next_t:
                self._cycle()
                next_t += CYCLE_S
                if next_t < now - 0.1:
                    next_t = now
            time.sleep(max(0.0, min(0.001, next_t - time.monotonic())))

    def _receive(self) -> None:
        frames = self.transport.receive()
        now = time.monotonic()
        with self._lock:
            if self.stopped:
                return
            for ident, data in frames:
                if ident != p.COMMAND_ID:
                    continue
                try:
                    self.model.apply(data)
                except MalformedFrame:
                    self.bad_commands += 1
                    continue
                self.commands_rx.append(now)
                c = p.decode_command(data)
                if c.config_id:
                    self.config_rx.append((c.config_id, c.config_param))

    def _cycle(self) -> None:
        with self._lock:
            if self.stopped:
                return
            self.model.step(CYCLE_S)
            burst = self.model.burst()
            if self.drop:
                self.drop -= 1
                burst = [f for f in burst if f[0] != DROPPED_ID]
            garbage, self.garbage = self.garbage, 0
        for ident, data in burst:
            self.transport.send(ident, data)
        for _ in range(garbage):
            self.transport.send_malformed()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Segway RMP200 emulator (slcan on a pty)")
    parser.add_argument("--turn-scale", choices=sorted(p.TURN_SCALES), default="deg7.8")
    args = parser.parse_args(argv)
    with RmpEmulator(SlcanPtyTransport(), args.turn_scale) as emu:
        return serve_fault_commands(emu, emu.path)


if __name__ == "__main__":
    sys.exit(main())
