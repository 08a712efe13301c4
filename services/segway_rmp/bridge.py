"""RMP200 device side of the bridge: one thread reads status bursts and sends 0x413. Zenoh-free.

``RmpBridge.run(stop)``: connect (python-can interface from the settings), send
the start-up configuration, then loop: receive frames until the next command is
due, send it (zero when ``cmd/wheels`` is stale), repeat. A burst closed by 0x407
becomes ``on_odom(msg)``. If the adapter fails, the bus is reopened; the command
stream resumes with zero.

The independent safety layer (shared/safety.py): whatever ``cmd/wheels`` says, the forward
speed sent is capped by the protective field of the newest ``sensor/scan`` (``field.on_scan``),
so the base stops ``PROTECTIVE_MARGIN`` before what the laser sees, braking at ``robot.A_MAX``
after the scan's age plus one command period. Each capped 0x413 is counted
(``safety_platform_slowdowns``; ``protective_field_blind`` when the scan stopped coming).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from services.segway_rmp import protocol as p
from services.segway_rmp.exceptions import MalformedFrame
from shared import robot
from shared.safety import ProtectiveField
from shared.slcan import shutdown_can_bus

log = logging.getLogger("mobman.segway_rmp")

COUNTER_NAMES = (
    "frames", "odom", "commands_sent", "malformed_frames", "missing_frames", "timeouts",
    "device_lost_events", "stale_command_sends", "clipped_commands", "config_sends", "bus_errors", "callback_errors",
    "safety_platform_slowdowns", "protective_field_blind",
)


SEND_TIMEOUT = 0.05  # s; a hung adapter must not freeze the device loop (then: bus error, reconnect)
STATUS_EVERY = 10  # bursts per telemetry status message (10 Hz at the RMP's 100 Hz)


def status_message(cycle: p.RmpCycle) -> dict:
    """telemetry/segway_rmp/status: mode, batteries, torques, attitude, integrated yaw."""
    return {
        "operational_mode": cycle.operational_mode, "gain_schedule": cycle.gain_schedule,
        "ui_battery_v": cycle.ui_battery, "base_battery_v": cycle.base_battery,
        "torque_left_nm": cycle.torque_left, "torque_right_nm": cycle.torque_right,
        "pitch_rate": cycle.pitch_rate, "roll": cycle.roll, "roll_rate": cycle.roll_rate,
        "yaw": cycle.yaw, "dist_fore_aft": cycle.dist_fore_aft,
        "cmd_velocity": cycle.cmd_velocity, "cmd_turn_counts": cycle.cmd_turn_counts,
    }


@dataclass(frozen=True)
class RmpSettings:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 500000
    rate: float = 50.0  # Hz of 0x413 (the RMP wants 10-300 ms; 50-100 Hz is the brief)
    cmd_timeout: float = 0.2  # s: cmd/wheels older than this is stale (4 periods of 20 Hz control)
    turn_scale: str = "deg7.8"  # counts per turn unit of 0x413; sources disagree (docs/protocols.md)
    velocity_scale: int = 16  # config 10, ×1/16 of the RMP's maximum
    operational_mode: int = p.OperationalMode.TRACTOR
    device_timeout: float = 0.2  # s without a status frame: the RMP counts as lost
    config_retry: float = 0.5  # s between configuration resends while 0x406 disagrees
    reconnect_wait: float = 0.5  # s between attempts to reopen a failed adapter
    slcan_open_wait: float = 2.0  # s python-can waits after opening an slcan port (Arduino-style adapters reset on open)
    protective_field: bool = True  # cap the forward speed by sensor/scan (shared/safety.py)

    def __post_init__(self) -> None:
        if not 10.0 <= self.rate <= 100.0:
            raise ValueError(f"command rate {self.rate} Hz outside 10..100 (RMP: every 10-300 ms)")
        if self.turn_scale not in p.TURN_SCALES:
            raise ValueError(f"turn scale {self.turn_scale!r} not one of {sorted(p.TURN_SCALES)}")
        if not 0 <= self.velocity_scale <= 16:
            raise ValueError(f"velocity scale {self.velocity_scale} outside 0..16")


def wheel_command_to_counts(u_left: float, u_right: float, turn_scale: str, v_cap: float = math.inf) -> p.CommandCounts:
    """cmd/wheels (rev/s) -> 0x413 counts, within robot.V_MAX / YAW_RATE_MAX and the RMP's limits, and the
    forward speed within ``v_cap`` (m/s, the protective field's; reversing and turning are not capped)."""
    v_raw, w_raw = p.wheels_to_body(u_left, u_right)
    v = max(-robot.V_MAX, min(robot.V_MAX, v_raw, max(0.0, v_cap)))
    w = max(-robot.YAW_RATE_MAX, min(robot.YAW_RATE_MAX, w_raw))
    counts = p.command_counts(v, w, turn_scale)
    return p.CommandCounts(counts.velocity, counts.turn, counts.clipped or v != v_raw or w != w_raw)


def open_can_bus(settings: RmpSettings) -> can.BusABC:
    """The python-can bus the settings name (socketcan, slcan, virtual, ...)."""
    extra: dict[str, Any] = {"sleep_after_open": settings.slcan_open_wait} if settings.interface == "slcan" else {}
    status_only = [{"can_id": p.CYCLE_FIRST, "can_mask": 0x7F8, "extended": False}]  # 0x400-0x407, in the kernel on socketcan
    return can.Bus(interface=settings.interface, channel=settings.channel, bitrate=settings.bitrate,
                   can_filters=status_only, **extra)


class RmpBridge:
    def __init__(self, settings: RmpSettings, on_odom: Callable[[dict], None], bus_factory: Callable[[], can.BusABC] | None = None,
                 on_status: Callable[[dict], None] | None = None) -> None:
        self.settings = settings
        self.on_odom = on_odom
        self.on_status = on_status  # every STATUS_EVERY-th burst: the fields sensor/odom has no room for
        self.counters = {k: 0 for k in COUNTER_NAMES}
        self.device_lost = True
        self.reported_mode: int | None = None
        self._bus_factory = bus_factory or (lambda: open_can_bus(settings))
        self._bus: can.BusABC | None = None
        self._assembler = p.CycleAssembler()
        self._command: tuple[float, float, float] | None = None  # (u_left, u_right, monotonic receipt)
        self._pending_config: list[tuple[int, int]] = []
        self._last_config = -1e9
        self._last_rx = 0.0
        self.last_sent = p.DecodedCommand(0, 0, 0, 0)
        self.field = ProtectiveField()
        self.v_cap = math.inf  # m/s, the protective field's cap on the last command sent

    def set_command(self, u_left: float, u_right: float, now: float | None = None) -> None:
        """Latest cmd/wheels (rev/s); a single reference assignment, safe from a callback thread."""
        self._command = (float(u_left), float(u_right), time.monotonic() if now is None else now)

    def health(self) -> dict:
        field = "off" if not self.settings.protective_field else (
            "not armed (no sensor/scan yet)" if not self.field.armed else ("blind" if self.field.blind(time.monotonic()) else "armed"))
        return {**self.counters, "device_lost": int(self.device_lost),
                "operational_mode": -1 if self.reported_mode is None else self.reported_mode,
                "protective_field": field, "protective_free_m": round(min(self.field.free, 1e3), 3),
                "protective_v_cap": round(min(self.v_cap, 1e3), 3)}

    # --- pure-ish pieces, driven by run() and by tests ---
    def next_command(self, now: float) -> bytes:
        """Data of the 0x413 due now: the fresh command (or zero), with a configuration if one is pending."""
        cmd = self._command
        if cmd is None or now - cmd[2] > self.settings.cmd_timeout:
            counts = p.CommandCounts(0, 0, False)
            self.counters["stale_command_sends"] += 1
        else:
            self.v_cap = self.field.cap(now, 1.0 / self.settings.rate) if self.settings.protective_field else math.inf
            counts = wheel_command_to_counts(cmd[0], cmd[1], self.settings.turn_scale, self.v_cap)
            if p.wheels_to_body(cmd[0], cmd[1])[0] > self.v_cap:
                self.counters["safety_platform_slowdowns"] += 1
                if self.field.blind(now):
                    self.counters["protective_field_blind"] += 1
            elif counts.clipped:
                self.counters["clipped_commands"] += 1
        if not self._pending_config and self.reported_mode != self.settings.operational_mode and now - self._last_config > self.settings.config_retry:
            self._pending_config = self.startup_configuration()
        config_id, param = self._pending_config.pop(0) if self._pending_config else (0, 0)
        if config_id:
            self.counters["config_sends"] += 1
            self._last_config = now
        self.last_sent = p.DecodedCommand(counts.velocity, counts.turn, config_id, param)
        return p.encode_command(counts.velocity, counts.turn, config_id, param)

    def startup_configuration(self) -> list[tuple[int, int]]:
        s = self.settings
        return [(p.ConfigId.MAX_VELOCITY_SCALE, s.velocity_scale), (p.ConfigId.OPERATIONAL_MODE, int(s.operational_mode))]

    def handle_frame(self, ident: int, data: bytes, now: float) -> None:
        self.counters["frames"] += 1
        try:
            result = self._assembler.feed(ident, data)
        except MalformedFrame:
            self.counters["malformed_frames"] += 1
            return
        self._last_rx = now
        self.device_lost = False
        self.counters["missing_frames"] += result.missing
        if result.cycle is not None:
            self.reported_mode = result.cycle.operational_mode
            self.counters["odom"] += 1
            self._deliver(self.on_odom, p.odom_message(result.cycle))
            if self.on_status is not None and self.counters["odom"] % STATUS_EVERY == 0:
                self._deliver(self.on_status, status_message(result.cycle))

    def _deliver(self, callback: Callable[[dict], None], msg: dict) -> None:
        try:
            callback(msg)
        except Exception:  # a failing publisher must never stop the command stream
            self.counters["callback_errors"] += 1
            if self.counters["callback_errors"] in (1, 10, 100) or self.counters["callback_errors"] % 1000 == 0:  # rate-limited
                log.exception("publishing a status message failed (%d so far)", self.counters["callback_errors"])

    def check_device(self, now: float) -> None:
        if not self.device_lost and now - self._last_rx > self.settings.device_timeout:
            self.counters["timeouts"] += 1
            self.counters["device_lost_events"] += 1
            self.device_lost = True
            self.reported_mode = None  # configure again when it comes back

    # --- loop ---
    def _connect(self) -> None:
        self._bus = self._bus_factory()
        self._pending_config = self.startup_configuration()
        self._last_rx = time.monotonic()

    def _disconnect(self) -> None:
        shutdown_can_bus(self._bus)
        self._bus = None

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.settings.rate
        next_tx = time.monotonic()
        try:
            while not stop.is_set():
                if self._bus is None:
                    try:
                        self._connect()
                    except (can.CanError, OSError, ValueError):
                        self.counters["bus_errors"] += 1
                        self.device_lost = True
                        stop.wait(self.settings.reconnect_wait)
                        continue
                    next_tx = time.monotonic()
                try:
                    self._serve(next_tx)
                    now = time.monotonic()
                    if now >= next_tx:
                        self._bus.send(can.Message(arbitration_id=p.COMMAND_ID, data=self.next_command(now), is_extended_id=False), timeout=SEND_TIMEOUT)
                        self.counters["commands_sent"] += 1
                        next_tx += period
                        if next_tx < now:  # fell behind: keep the period, do not burst
                            next_tx = now + period
                    self.check_device(now)
                except (can.CanError, OSError):
                    self.counters["bus_errors"] += 1
                    self.device_lost = True
                    self._disconnect()
        finally:
            # Last words to the RMP: zero speed, so nothing stale stands.
            if self._bus is not None:
                try:
                    self._bus.send(can.Message(arbitration_id=p.COMMAND_ID, data=p.encode_command(0, 0), is_extended_id=False), timeout=SEND_TIMEOUT)
                except (can.CanError, OSError):
                    pass
            self._disconnect()

    def _serve(self, until: float) -> None:
        """Receive and decode frames until ``until`` (monotonic)."""
        assert self._bus is not None
        while True:
            remaining = until - time.monotonic()
            if remaining <= 0:
                return
            try:
                msg = self._bus.recv(timeout=remaining)
            except ValueError:  # slcan: a line python-can cannot parse
                self.counters["malformed_frames"] += 1
                continue
            if msg is None:
                return
            self.handle_frame(msg.arbitration_id, bytes(msg.data), time.monotonic())
