"""slcan (Lawicel ASCII), the serial protocol of USB-CAN adapters: frame codec and an emulated adapter.

Shared by the bridges whose devices sit on CAN (the RMP200, the PG70) and their
emulators: an emulator serves the adapter side on a pty, the bridge opens the
pty with python-can's ``slcan`` interface, so bridge and emulator run as
separate processes exactly as on the robot.
"""

from __future__ import annotations

import os
import select
import tty

from shared.exceptions import MobmanError


class MalformedSlcanLine(MobmanError, ValueError):
    """An slcan line that is not a standard data frame: what came and why."""


def slcan_frame(arbitration_id: int, data: bytes) -> bytes:
    """``t<id:3 hex><dlc><data hex>\\r`` for a standard 11-bit frame."""
    if not 0 <= arbitration_id <= 0x7FF or len(data) > 8:
        raise MalformedSlcanLine(f"id 0x{arbitration_id:x} with {len(data)} bytes cannot be a standard frame")
    return f"t{arbitration_id:03X}{len(data)}{bytes(data).hex().upper()}\r".encode()


def parse_slcan_frame(line: bytes) -> tuple[int, bytes]:
    """Parse one ``t...`` line (without its \\r). Raises MalformedSlcanLine."""
    try:
        text = line.decode("ascii")
        if not text.startswith("t") or len(text) < 5:
            raise ValueError("not a standard data frame")
        ident, dlc = int(text[1:4], 16), int(text[4])
        data = bytes.fromhex(text[5:])
        if len(data) != dlc:
            raise ValueError(f"dlc {dlc} but {len(data)} bytes")
    except ValueError as exc:
        raise MalformedSlcanLine(f"slcan line {line!r}: {exc}") from exc
    return ident, data


class SlcanPtyTransport:
    """The adapter side of slcan on a pty master: answers set-up commands, relays frames."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo before the bridge opens it
        self.path = os.ttyname(self.slave)
        self._buf = bytearray()
        self.opened = False
        self.malformed_rx = 0

    def send(self, ident: int, data: bytes) -> None:
        if self.opened:
            os.write(self.master, slcan_frame(ident, data))

    def send_malformed(self) -> None:
        if self.opened:
            os.write(self.master, b"t40Z8000000000000000\r")  # a non-hex identifier

    def receive(self) -> list[tuple[int, bytes]]:
        out = []
        while select.select([self.master], [], [], 0.0)[0]:
            try:
                chunk = os.read(self.master, 4096)
            except OSError:
                break  # slave side closed: wait for the next opener
            if not chunk:
                break
            self._buf.extend(chunk)
        while (end := self._buf.find(b"\r")) >= 0:
            line = bytes(self._buf[:end])
            del self._buf[: end + 1]
            if line.startswith(b"t"):
                try:
                    out.append(parse_slcan_frame(line))
                except MalformedSlcanLine:
                    self.malformed_rx += 1
                    os.write(self.master, b"\a")
                    continue
                os.write(self.master, b"z\r")
            else:
                self._setup(line)
        return out

    def _setup(self, line: bytes) -> None:
        if line in (b"O", b"L"):
            self.opened = True
        elif line == b"C":
            self.opened = False
        os.write(self.master, b"\r")  # S6, Y, C, O ... all acknowledged

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def shutdown_can_bus(bus) -> None:
    """Shut a python-can bus down if there is one; a bus that is already gone (the adapter unplugged) is fine."""
    if bus is None:
        return
    import can  # only the CAN bridges call this

    try:
        bus.shutdown()
    except (can.CanError, OSError):
        pass  # nothing left to close
