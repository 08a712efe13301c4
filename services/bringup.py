"""Bring-up checks: talk to each device of the robot once, through the bridges' own codecs.

Each ``check_*`` opens its device, asks or listens once, closes it and returns a
``CheckResult`` (device, interface, answered, model/firmware where the protocol gives it,
latency, errors). Nothing here commands motion: the RMP, the LWR and the camera are only
listened to, the LMS is asked its status (0x31), the PG70 its state (GET_STATE). A device
held by a running bridge (serial port, UDP port) is reported as not answering, with the
reason. ``Emulators`` starts all five device emulators for a dry run.
"""

from __future__ import annotations

import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import can


@dataclass(frozen=True)
class CheckResult:
    device: str
    interface: str
    answered: bool
    model: str  # model / firmware / state the protocol reports; "-" where it reports none
    latency_ms: float | None  # request -> answer, or listen -> first message; None if none
    errors: str  # "-" when none


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"[:90]


def check_rmp(interface: str, channel: str, bitrate: int, timeout: float = 2.0, slcan_open_wait: float = 2.0) -> CheckResult:
    """Listen for one complete 0x400-0x407 status burst of the RMP (nothing is sent)."""
    from services.segway_rmp import protocol as p
    from services.segway_rmp.bridge import RmpSettings, open_can_bus
    from services.segway_rmp.exceptions import MalformedFrame

    where = f"CAN {interface}:{channel} @{bitrate}"
    try:
        bus = open_can_bus(RmpSettings(interface=interface, channel=channel, bitrate=bitrate, slcan_open_wait=slcan_open_wait))
    except (can.CanError, OSError, ValueError) as exc:
        return CheckResult("Segway RMP200", where, False, "-", None, _error_text(exc))
    assembler, malformed, t0 = p.CycleAssembler(), 0, time.monotonic()
    starts: list[float] = []
    try:
        while time.monotonic() - t0 < timeout:
            try:
                msg = bus.recv(timeout=0.05)
            except ValueError:
                malformed += 1
                continue
            if msg is None:
                continue
            if msg.arbitration_id == p.CYCLE_FIRST:
                starts.append(time.monotonic())
            try:
                result = assembler.feed(msg.arbitration_id, bytes(msg.data))
            except MalformedFrame:
                malformed += 1
                continue
            if result.cycle is not None and starts:
                period = f", burst every {(starts[-1] - starts[-2]) * 1e3:.1f} ms" if len(starts) >= 2 else ""
                return CheckResult("Segway RMP200", where, True, f"mode {result.cycle.operational_mode}{period}",
                                   (starts[0] - t0) * 1e3, f"{malformed} malformed frames" if malformed else "-")
    finally:
        bus.shutdown()
    return CheckResult("Segway RMP200", where, False, "-", None, f"no status burst in {timeout:.1f} s")


def check_lms(port: str, baud: int, timeout: float = 1.0) -> CheckResult:
    """Ask the LMS its status (0x31) at 9600 (power-on) and then at the operating rate."""
    from services.sick_lms import protocol as p
    from services.sick_lms.bridge import LmsBridge, LmsSettings
    from services.sick_lms.exceptions import LmsError

    where = f"serial {port}"
    bridge = LmsBridge(LmsSettings(port=port, baud=baud, reply_timeout=timeout, retries=2), lambda m: None)
    try:
        bridge._open()
    except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
        return CheckResult("SICK LMS291", where, False, "-", None, _error_text(exc))
    last = "no answer"
    try:
        for rate in dict.fromkeys((9600, baud)):
            assert bridge._ser is not None
            bridge._ser.baudrate = rate
            t0 = time.monotonic()
            try:
                tg = bridge.transact(p.request_status())
            except LmsError as exc:
                last = f"{rate} baud: {exc}"
                continue
            text = bytes(b for b in tg.data[:40] if 32 <= b < 127).decode("ascii") or tg.data[:8].hex()
            return CheckResult("SICK LMS291", f"{where} @{rate}", True, text, (time.monotonic() - t0) * 1e3, "-")
    finally:
        bridge.close()
    return CheckResult("SICK LMS291", where, False, "-", None, last[:90])


def check_fri(bind: str, timeout: float = 1.0) -> CheckResult:
    """Wait for one FRI measurement datagram from the KRC (not answered: one missed cycle in MON)."""
    from services.kuka_fri import protocol as p
    from services.kuka_fri.exceptions import BadDatagram

    where = f"UDP {bind}"
    try:
        host, port = p.parse_host_port(bind)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((host, port))
    except (OSError, ValueError) as exc:
        return CheckResult("KUKA LWR4 (FRI)", where, False, "-", None, _error_text(exc) + " (bridge running?)")
    sock.settimeout(0.05)
    t0, arrivals, errors = time.monotonic(), [], 0
    try:
        while time.monotonic() - t0 < timeout:
            try:
                buf, _ = sock.recvfrom(2048)
            except TimeoutError:
                continue
            try:
                m = p.decode_measurement(buf)
            except BadDatagram:
                errors += 1
                continue
            arrivals.append(time.monotonic())
            if len(arrivals) >= 2:
                intf = m["intf"]
                state = p.FriState(int(intf["state"])).name
                quality = p.FriQuality(int(intf["quality"])).name
                cycle = float(intf["desiredMsrSampleTime"]) * 1e3
                return CheckResult("KUKA LWR4 (FRI)", where, True, f"{state}, quality {quality}, cycle {cycle:.1f} ms",
                                   (arrivals[0] - t0) * 1e3, f"{errors} bad datagrams" if errors else "-")
    finally:
        sock.close()
    return CheckResult("KUKA LWR4 (FRI)", where, False, "-", None, f"no measurement in {timeout:.1f} s")


def check_camera(source: str, size: tuple[int, int], timeout: float = 2.0) -> CheckResult:
    """Open the camera and read one frame."""
    from services.camera.bridge import (
        CameraSettings,
        check_frame,
        open_capture,
        quiet_opencv,
        source_kind,
    )
    from services.camera.exceptions import CameraError

    quiet_opencv()
    where = f"{source_kind(source)} {source}"
    t0 = time.monotonic()
    try:
        cap, accepted = open_capture(CameraSettings(source=source, width=size[0], height=size[1]))
    except CameraError as exc:
        return CheckResult("camera", where, False, "-", None, str(exc)[:90])
    try:
        while time.monotonic() - t0 < timeout:
            ok, frame = cap.read()
            if ok:
                try:
                    check_frame(frame)
                except CameraError as exc:
                    return CheckResult("camera", where, True, accepted["backend"], (time.monotonic() - t0) * 1e3, str(exc)[:90])
                h, w = frame.shape[:2]
                return CheckResult("camera", where, True, f"{accepted['backend']} {w}x{h}", (time.monotonic() - t0) * 1e3, "-")
            time.sleep(0.005)
    finally:
        cap.release()
    return CheckResult("camera", where, False, accepted.get("backend", "-"), None, f"no frame in {timeout:.1f} s")


def check_pg70(interface: str, channel: str, bitrate: int, module: int, timeout: float = 1.0,
               slcan_open_wait: float = 2.0) -> CheckResult:
    """GET_STATE once: position, referenced, error code."""
    from services.schunk_pg70 import protocol as p
    from services.schunk_pg70.bridge import Pg70Settings, open_can_bus
    from services.schunk_pg70.exceptions import MalformedFrame

    where = f"CAN {interface}:{channel} id {module}"
    try:
        bus = open_can_bus(Pg70Settings(interface=interface, channel=channel, bitrate=bitrate, module=module,
                                        slcan_open_wait=slcan_open_wait))
    except (can.CanError, OSError, ValueError) as exc:
        return CheckResult("Schunk PG70", where, False, "-", None, _error_text(exc))
    defrag, malformed = p.Defragmenter(), 0
    try:
        t0 = time.monotonic()
        for data in p.get_state():
            bus.send(can.Message(arbitration_id=p.command_id(module), data=data, is_extended_id=False), timeout=0.2)
        while time.monotonic() - t0 < timeout:
            try:
                msg = bus.recv(timeout=0.02)
            except ValueError:
                malformed += 1
                continue
            if msg is None or msg.arbitration_id != p.reply_id(module):
                continue
            try:
                got = defrag.feed(bytes(msg.data))
                reply = p.decode_reply(got) if got is not None else None
            except MalformedFrame:
                malformed += 1
                continue
            if isinstance(reply, p.State):
                rtt = (time.monotonic() - t0) * 1e3
                state = f"SMP, {reply.position_mm:.1f} mm, {'referenced' if reply.referenced else 'not referenced'}"
                errs = [f"error 0x{reply.error_code:02X}"] if reply.error else []
                errs += [f"{malformed} malformed frames"] if malformed else []
                return CheckResult("Schunk PG70", where, True, state, rtt, ", ".join(errs) or "-")
    except (can.CanError, OSError) as exc:
        return CheckResult("Schunk PG70", where, False, "-", None, _error_text(exc))
    finally:
        bus.shutdown()
    return CheckResult("Schunk PG70", where, False, "-", None, f"no GET_STATE answer in {timeout * 1e3:.0f} ms")


def format_table(results: list[CheckResult]) -> str:
    rows = [("device", "interface", "answered", "model / firmware / state", "latency", "errors")]
    for r in results:
        rows.append((r.device, r.interface, "yes" if r.answered else "NO", r.model,
                     "-" if r.latency_ms is None else f"{r.latency_ms:.1f} ms", r.errors))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


class Emulators:
    """All five device emulators (a dry run of the bring-up): RMP and PG70 on slcan ptys, LMS on a pty,
    a KRC sending FRI to ``fri_bind``, the camera as a live image sequence. A context manager."""

    def __init__(self, fri_port: int) -> None:
        self.fri_bind = f"127.0.0.1:{fri_port}"
        self._tmp = tempfile.TemporaryDirectory(prefix="mobman-camera-")
        self._started: list = []

    def __enter__(self) -> Emulators:
        from services.camera.emulator import CameraEmulator, MovingMarker
        from services.kuka_fri.emulator import KrcEmulator
        from services.schunk_pg70.emulator import Pg70Emulator
        from services.segway_rmp.emulator import RmpEmulator
        from services.sick_lms.emulator import LmsEmulator
        from shared.slcan import SlcanPtyTransport

        self.rmp = RmpEmulator(SlcanPtyTransport())
        self.lms = LmsEmulator()
        self.krc = KrcEmulator(("127.0.0.1", int(self.fri_bind.rsplit(":", 1)[1])))
        self.camera = CameraEmulator(Path(self._tmp.name), MovingMarker(320, 240, frames=4), fps=30.0)
        self.pg70 = Pg70Emulator(SlcanPtyTransport(), module=12)
        self.camera.prime()
        for emu in (self.rmp, self.lms, self.krc, self.camera, self.pg70):
            emu.start()
            self._started.append(emu)
        return self

    def __exit__(self, *exc) -> None:
        for emu in reversed(self._started):
            emu.close()
        self._tmp.cleanup()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
