"""Schunk PG70 emulator: SMP over CAN, fingers at the PG70's speed, an object to block on, faults.

Transports: python-can's in-process ``virtual`` bus (unit tests) and slcan on a pty
(cross-process, the RMP emulator's ``SlcanPtyTransport``: python-can's virtual bus does
not cross processes).

The model: powered on unreferenced (motion commands are refused with "not referenced");
CMD_REFERENCE drives the fingers open to the stroke end and sets REFERENCED; MOVE_POS
moves to a position, MOVE_GRIP closes with a current limit; the fingers move at
``shared.robot.GRIPPER_SPEED`` and stop on an object of ``object_width`` mm (CMD_MOVE_BLOCKED)
or at the target (CMD_POS_REACHED). Every command is answered at once (OK or CMD_ERROR).

Run as its own process: ``python -m services.schunk_pg70.emulator [--module 12] [--object-width MM]``.
Prints ``READY <slave path>``, then reads commands on stdin: ``object MM|none``,
``error CODE`` (error state, motion stops, commands refused until CMD_ACK), ``silent`` /
``resume`` (no answers at all), ``garbage N`` (N malformed frames), ``stats``, ``quit``.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import can

from services.schunk_pg70 import protocol as p
from services.schunk_pg70.exceptions import MalformedFrame
from shared import robot
from shared.emulation import ThreadedEmulator, serve_fault_commands
from shared.slcan import SlcanPtyTransport

CYCLE_S = 0.002  # s, the emulator's motion step
SPEED_MM_S = robot.GRIPPER_SPEED * 1000.0  # opening speed (the simulator's PG70 figure)
REFERENCE_MM = p.PG70_STROKE_MM  # the PG70 references at the open end in this model


class VirtualTransport:
    """python-can virtual bus, in-process only."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)

    def send(self, ident: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False))

    def receive(self) -> list[tuple[int, bytes]]:
        out = []
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
        return out

    def close(self) -> None:
        self.bus.shutdown()


class Pg70Model:
    """Finger position and the SMP state machine; no I/O, stepped by the emulator's loop."""

    def __init__(self, object_width_mm: float | None = None) -> None:
        self.position = 30.0  # mm, wherever the fingers were at power-off
        self.target: float | None = None
        self.gripping = False
        self.referencing = False
        self.referenced = False
        self.error_code = 0
        self.object_width = object_width_mm
        self.current = 0.0
        self.last_end = p.Status(0)

    def status(self) -> p.Status:
        s = p.Status(0)
        if self.referenced:
            s |= p.Status.REFERENCED
        if self.target is not None:
            s |= p.Status.MOVING
        if self.error_code:
            s |= p.Status.ERROR
        return s | self.last_end

    def state(self) -> p.State:
        speed = SPEED_MM_S if self.target is not None else 0.0
        return p.State(self.position, speed, self.current, self.status(), self.error_code)

    def request(self, cmd: int, value: float | None) -> list[list[bytes]]:
        """The answer(s) to one request."""
        if cmd == p.Cmd.GET_STATE:
            return [p.encode_state(self.state())]
        if cmd == p.Cmd.CMD_ACK:
            self.error_code = 0
            return [p.encode_ok(cmd)]
        if self.error_code:
            return [p.encode_error(self.error_code)]
        if cmd == p.Cmd.CMD_STOP:
            self.target = None
            return [p.encode_ok(cmd)]
        if cmd == p.Cmd.CMD_REFERENCE:
            self._start(REFERENCE_MM, referencing=True)
            return [p.encode_ok(cmd)]
        if cmd in (p.Cmd.MOVE_POS, p.Cmd.MOVE_GRIP):
            if not self.referenced:
                return [p.encode_error(p.NOT_REFERENCED)]
            assert value is not None
            if cmd == p.Cmd.MOVE_POS and not 0.0 <= value <= p.PG70_STROKE_MM:
                return [p.encode_error(p.WRONG_PARAMETER)]
            if cmd == p.Cmd.MOVE_GRIP and not 0.0 < value <= p.PG70_MAX_CURRENT_A:
                return [p.encode_error(p.WRONG_PARAMETER)]
            self._start(value if cmd == p.Cmd.MOVE_POS else 0.0, gripping=cmd == p.Cmd.MOVE_GRIP)
            self.current = value if cmd == p.Cmd.MOVE_GRIP else 0.5
            return [p.encode_ok(cmd)]
        return [p.encode_error(p.WRONG_PARAMETER)]

    def _start(self, target: float, referencing: bool = False, gripping: bool = False) -> None:
        self.target, self.referencing, self.gripping = target, referencing, gripping
        self.last_end = p.Status(0)

    def fail(self, code: int) -> list[bytes]:
        self.error_code = code
        self.target = None
        self.current = 0.0
        return p.encode_error(code)

    def step(self, dt: float) -> list[bytes] | None:
        """Move the fingers; the motion-end message when a motion ends this step."""
        if self.target is None:
            return None
        travel = SPEED_MM_S * dt
        closing = self.target < self.position
        nxt = max(self.position - travel, self.target) if closing else min(self.position + travel, self.target)
        width = self.object_width
        if closing and width is not None and not self.referencing and self.position >= width >= nxt:
            self.position, self.target = width, None  # the fingers meet the object: blocked
            self.last_end = p.Status.MOVE_END
            return p.encode_motion_end(True, self.position)
        self.position = nxt
        if self.position != self.target:
            return None
        self.target = None
        if self.referencing:
            self.referenced, self.referencing = True, False
        if not self.gripping:
            self.current = 0.0
        self.last_end = p.Status.MOVE_END | p.Status.POS_REACHED
        return p.encode_motion_end(False, self.position)


class Pg70Emulator(ThreadedEmulator):
    thread_name = "pg70-emulator"

    def __init__(self, transport, module: int = 12, object_width_mm: float | None = None) -> None:
        self.transport = transport
        self.module = module
        self.model = Pg70Model(object_width_mm)
        self.silent = False
        self.garbage = 0
        self.requests = 0
        self.bad_requests = 0
        self._defrag = p.Defragmenter()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None

    @property
    def path(self) -> str | None:
        return getattr(self.transport, "path", None)

    def inject(self, command: str) -> None:
        parts = command.split()
        if not parts:
            raise ValueError("empty command")
        with self._lock:
            if parts[0] == "object" and len(parts) == 2:
                self.model.object_width = None if parts[1] == "none" else float(parts[1])
            elif parts[0] == "error" and len(parts) == 2:
                self._send(self.model.fail(int(parts[1], 0)))
            elif parts[0] == "silent":
                self.silent = True
            elif parts[0] == "resume":
                self.silent = False
            elif parts[0] == "garbage" and len(parts) == 2:
                self.garbage += int(parts[1])
            else:
                raise ValueError(f"unknown fault command {command!r}")

    def stats(self) -> dict:
        with self._lock:
            m = self.model
            return {"position_mm": m.position, "referenced": m.referenced, "moving": m.target is not None,
                    "error_code": m.error_code, "requests": self.requests, "bad_requests": self.bad_requests}

    def _send(self, frames: list[bytes]) -> None:
        if self.silent:
            return
        for data in frames:
            self.transport.send(p.reply_id(self.module), data)

    def _release(self) -> None:
        self.transport.close()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            frames = self.transport.receive()
            now = time.monotonic()
            with self._lock:
                for ident, data in frames:
                    self._handle(ident, data)
                end = self.model.step(now - last)
                if end is not None:
                    self._send(end)
                garbage, self.garbage = self.garbage, 0
                for i in range(garbage):  # alternately: a bad D-Len and a fragment out of order
                    self._send([b"\x07\x95\x01" if i % 2 == 0 else b"\x05\x85\x00\x00\x00\x00"])
            last = now
            time.sleep(CYCLE_S)

    def _handle(self, ident: int, data: bytes) -> None:
        if ident != p.command_id(self.module):
            return
        try:
            msg = self._defrag.feed(data)
            if msg is None:
                return
            cmd, value = p.decode_request(msg)
        except MalformedFrame:
            self.bad_requests += 1
            return
        self.requests += 1
        for answer in self.model.request(cmd, value):
            self._send(answer)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Schunk PG70 emulator (SMP, slcan on a pty)")
    parser.add_argument("--module", type=int, default=12, help="SMP module id (CAN ids 0x500/0x700 + id)")
    parser.add_argument("--object-width", type=float, default=None, help="mm; the fingers block on it when closing")
    args = parser.parse_args(argv)
    with Pg70Emulator(SlcanPtyTransport(), args.module, args.object_width) as emu:
        return serve_fault_commands(emu, emu.path)


if __name__ == "__main__":
    sys.exit(main())
