"""PG70 device side of the bridge: one thread polls GET_STATE and sends motion commands. Zenoh-free.

``Pg70Bridge.run(stop)``: connect (python-can interface from the settings), acknowledge,
reference, then loop at ``poll_rate``: ask GET_STATE, read the answers until the next poll,
send the motion the latest ``cmd/gripper`` asks for when the fingers are not already doing
it (close: MOVE_GRIP with the current limit; open: MOVE_POS to the open position). Each
state answer becomes ``on_state(msg)`` (``sensor/gripper``). A module in error is
acknowledged (every ``ack_retry`` s) and referenced again when it lost its reference;
one that does not answer for ``device_timeout`` counts as lost and nothing is published.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from services.schunk_pg70 import protocol as p
from services.schunk_pg70.exceptions import MalformedFrame
from shared import robot
from shared.slcan import shutdown_can_bus

log = logging.getLogger("mobman.schunk_pg70")

COUNTER_NAMES = (
    "frames", "states", "commands_sent", "command_oks", "malformed_frames", "timeouts", "device_lost_events",
    "errors_reported", "acks_sent", "references_sent", "blocked_events", "pos_reached_events", "bus_errors",
    "callback_errors", "foreign_frames",
)
SEND_TIMEOUT = 0.2  # s; a hung adapter must not freeze the loop (a loaded machine needs more than 50 ms)


@dataclass(frozen=True)
class Pg70Settings:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 500000
    module: int = 12  # SMP module id (0x500 + id / 0x700 + id)
    grip_current: float = 2.0  # A, MOVE_GRIP current limit (sets the grip force)
    open_mm: float = p.PG70_STROKE_MM  # mm, MOVE_POS target of "open"
    poll_rate: float = 20.0  # Hz of GET_STATE (and of sensor/gripper), the control rate
    answer_timeout: float = 0.1  # s for the answer to one request
    device_timeout: float = 0.5  # s without any answer: the module counts as lost
    ack_retry: float = 0.5  # s between acknowledgements of a module in error
    empty_close_mm: float = 2.0  # mm: closed further than this, the fingers hold nothing
    slcan_open_wait: float = 2.0  # s python-can waits after opening an slcan port
    reconnect_wait: float = 0.5  # s between attempts to reopen a failed adapter

    def __post_init__(self) -> None:
        if not 1 <= self.module <= 255:
            raise ValueError(f"module id {self.module} outside 1..255")
        if not 0.0 < self.grip_current <= p.PG70_MAX_CURRENT_A:
            raise ValueError(f"grip current {self.grip_current} A outside (0, {p.PG70_MAX_CURRENT_A}]")
        if not 0.0 < self.open_mm <= p.PG70_STROKE_MM:
            raise ValueError(f"open position {self.open_mm} mm outside (0, {p.PG70_STROKE_MM}]")
        if not 1.0 <= self.poll_rate <= 200.0:
            raise ValueError(f"poll rate {self.poll_rate} Hz outside 1..200")
        if not 0.0 < self.answer_timeout < self.device_timeout:
            raise ValueError("need 0 < answer timeout < device timeout")


def open_can_bus(settings: Pg70Settings) -> can.BusABC:
    extra: dict[str, Any] = {"sleep_after_open": settings.slcan_open_wait} if settings.interface == "slcan" else {}
    own = [{"can_id": p.reply_id(settings.module), "can_mask": 0x7FF, "extended": False},
           {"can_id": p.error_id(settings.module), "can_mask": 0x7FF, "extended": False}]
    return can.Bus(interface=settings.interface, channel=settings.channel, bitrate=settings.bitrate,
                   can_filters=own, **extra)


def gripper_message(state: p.State, grip_ended: bool, holding_name: str | None, settings: Pg70Settings) -> dict:
    """sensor/gripper of a state answer: opening (m) and the held object's name, as the simulator."""
    opening = float(np.clip(state.position_mm / 1000.0, 0.0, robot.GRIPPER_MAX_OPENING))
    holding = is_holding(state, grip_ended, settings)
    return {"opening": opening, "holding": (holding_name or "object") if holding else None}


def is_holding(state: p.State, grip_ended: bool, settings: Pg70Settings) -> bool:
    """Blocked on something: a grip that has ended (``grip_ended``), stopped short of closed, no error."""
    return grip_ended and not state.moving and not state.error and state.position_mm > settings.empty_close_mm


class Pg70Bridge:
    def __init__(self, settings: Pg70Settings, on_state: Callable[[dict], None],
                 bus_factory: Callable[[], can.BusABC] | None = None) -> None:
        self.settings = settings
        self.on_state = on_state
        self.counters = {k: 0 for k in COUNTER_NAMES}
        self.device_lost = True
        self.state: p.State | None = None
        self.holding_name: str | None = None  # set from outside: the object the mission expects to grasp
        self.rtt: deque[float] = deque(maxlen=500)  # s, GET_STATE request -> answer
        self.command_rtt: deque[float] = deque(maxlen=200)  # s, motion command -> OK
        self._bus_factory = bus_factory or (lambda: open_can_bus(settings))
        self._bus: can.BusABC | None = None
        self._defrag = {p.reply_id(settings.module): p.Defragmenter(), p.error_id(settings.module): p.Defragmenter()}
        self._want_close: bool | None = None  # latest cmd/gripper (None: none yet, the fingers stay)
        self._doing: bool | None = None  # the motion last accepted: True close, False open
        # The grip has ended: CMD_MOVE_BLOCKED came, or a state showed the fingers moving since the
        # MOVE_GRIP. Until then a standing state is the one before the motion began, not a grasp.
        self._grip_ended = False
        self._grip_moved = False
        self._pending: dict[int, float] = {}  # command -> send time, awaiting OK / CMD_ERROR
        self._state_asked: float | None = None
        self._last_rx = 0.0
        self._last_ack = -1e9
        self._referencing = False
        self.last_error_code = 0

    def set_command(self, close: bool) -> None:
        """Latest cmd/gripper; a single reference assignment, safe from a callback thread."""
        self._want_close = bool(close)

    def health(self) -> dict:
        s = self.state
        rtt = np.array(self.rtt) * 1e3 if self.rtt else None
        crtt = np.array(self.command_rtt) * 1e3 if self.command_rtt else None
        return {
            **self.counters, "device_lost": int(self.device_lost),
            "referenced": int(bool(s and s.referenced)), "moving": int(bool(s and s.moving)),
            "holding": int(bool(s and is_holding(s, self._doing is True and self._grip_ended, self.settings))),
            "error_code": self.last_error_code, "position_mm": float(s.position_mm) if s else -1.0,
            "state_rtt_p50_ms": float(np.median(rtt)) if rtt is not None else -1.0,
            "state_rtt_p99_ms": float(np.percentile(rtt, 99)) if rtt is not None else -1.0,
            "command_rtt_p50_ms": float(np.median(crtt)) if crtt is not None else -1.0,
        }

    # --- pieces driven by run() and by tests ---
    def _send(self, frames: list[bytes]) -> None:
        assert self._bus is not None
        for data in frames:
            self._bus.send(can.Message(arbitration_id=p.command_id(self.settings.module), data=data,
                                       is_extended_id=False), timeout=SEND_TIMEOUT)

    def _request(self, cmd: int, frames: list[bytes], now: float) -> None:
        self._send(frames)
        self._pending[cmd] = now
        self.counters["commands_sent"] += 1

    def handle_frame(self, ident: int, data: bytes, now: float) -> None:
        self.counters["frames"] += 1
        defrag = self._defrag.get(ident)
        if defrag is None:
            self.counters["foreign_frames"] += 1
            return
        try:
            msg = defrag.feed(data)
            if msg is None:
                return
            reply = p.decode_reply(msg)
        except MalformedFrame as exc:
            self.counters["malformed_frames"] += 1
            if self.counters["malformed_frames"] in (1, 10, 100) or self.counters["malformed_frames"] % 1000 == 0:
                log.warning("malformed frame 0x%03X %s (%d so far): %s", ident, data.hex(),
                            self.counters["malformed_frames"], exc)
            return
        self._last_rx = now
        if self.device_lost:
            log.info("PG70 module %d answers", self.settings.module)
        self.device_lost = False
        self._on_reply(reply, now)

    def _on_reply(self, reply: p.Reply, now: float) -> None:
        if isinstance(reply, p.State):
            if self._state_asked is not None:
                self.rtt.append(now - self._state_asked)
                self._state_asked = None
            self.state = reply
            self.counters["states"] += 1
            self.last_error_code = reply.error_code
            if reply.referenced:
                self._referencing = False
            if self._doing is True and reply.moving:
                self._grip_moved = True
            elif self._doing is True and self._grip_moved:
                self._grip_ended = True
            self._deliver(gripper_message(reply, self._doing is True and self._grip_ended, self.holding_name, self.settings))
        elif isinstance(reply, p.Ok):
            sent = self._pending.pop(reply.cmd, None)
            self.counters["command_oks"] += 1
            if sent is not None and reply.cmd in (p.Cmd.MOVE_GRIP, p.Cmd.MOVE_POS):
                self.command_rtt.append(now - sent)
        elif isinstance(reply, p.ErrorReport):
            self.counters["errors_reported"] += 1
            self.last_error_code = reply.code
            self._pending.clear()
            self._doing = None  # whatever was asked did not happen: ask again after the acknowledgement
            log.warning("PG70 error 0x%02X (%s)", reply.code, p.ERROR_NAMES.get(reply.code, "unknown code"))
        elif isinstance(reply, p.MotionEnd):
            self.counters["blocked_events" if reply.blocked else "pos_reached_events"] += 1
            if self._doing is True and p.Cmd.MOVE_GRIP not in self._pending:
                self._grip_ended = True

    def _deliver(self, msg: dict) -> None:
        try:
            self.on_state(msg)
        except Exception:  # a failing publisher must never stop the device loop
            self.counters["callback_errors"] += 1
            if self.counters["callback_errors"] in (1, 10, 100) or self.counters["callback_errors"] % 1000 == 0:
                log.exception("publishing sensor/gripper failed (%d so far)", self.counters["callback_errors"])

    def decide(self, now: float) -> None:
        """Send what the module needs now: acknowledgement, reference, or the wanted motion."""
        s = self.state
        if s is None or self.device_lost:
            return
        if s.error or self.last_error_code:
            if now - self._last_ack >= self.settings.ack_retry:
                self._request(p.Cmd.CMD_ACK, p.acknowledge(), now)
                self._last_ack = now
                self.last_error_code = 0  # the next state answer tells whether it took
                self.counters["acks_sent"] += 1
            return
        if not s.referenced:
            if not self._referencing:
                self._request(p.Cmd.CMD_REFERENCE, p.reference(), now)
                self._referencing = True
                self._doing = None
                self.counters["references_sent"] += 1
            return
        want = self._want_close
        if want is None or want == self._doing:
            return
        self._grip_ended = self._grip_moved = False
        if want:
            self._request(p.Cmd.MOVE_GRIP, p.move_grip(self.settings.grip_current), now)
        else:
            self._request(p.Cmd.MOVE_POS, p.move_pos(self.settings.open_mm), now)
        self._doing = want

    def check_device(self, now: float) -> None:
        if self._state_asked is not None and now - self._state_asked > self.settings.answer_timeout:
            self.counters["timeouts"] += 1
            self._state_asked = None
        for cmd, sent in list(self._pending.items()):
            if now - sent > self.settings.answer_timeout:
                del self._pending[cmd]
                self.counters["timeouts"] += 1
                if cmd in (p.Cmd.MOVE_GRIP, p.Cmd.MOVE_POS):
                    self._doing = None  # not confirmed: send it again
                if cmd == p.Cmd.CMD_REFERENCE:
                    self._referencing = False
        if not self.device_lost and now - self._last_rx > self.settings.device_timeout:
            self.counters["device_lost_events"] += 1
            self.device_lost = True
            self.state = None
            self._doing = None  # the module may come back powered-up: reference and move again
            self._referencing = False
            log.warning("PG70 module %d silent for %.2f s: lost", self.settings.module, self.settings.device_timeout)

    def poll(self, now: float) -> None:
        self._send(p.get_state())
        if self._state_asked is None:
            self._state_asked = now

    # --- loop ---
    def _connect(self) -> None:
        self._bus = self._bus_factory()
        self._last_rx = time.monotonic()
        self._send(p.acknowledge())  # clear whatever the module kept from before (the ipa320 driver does the same)
        self.counters["acks_sent"] += 1

    def _disconnect(self) -> None:
        shutdown_can_bus(self._bus)
        self._bus = None

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.settings.poll_rate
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
                try:
                    t0 = time.monotonic()
                    self.poll(t0)
                    self._serve(t0 + period, stop)
                    now = time.monotonic()
                    self.check_device(now)
                    self.decide(now)
                except (can.CanError, OSError):
                    self.counters["bus_errors"] += 1
                    self.device_lost = True
                    self._disconnect()
        finally:
            self._disconnect()

    def _serve(self, until: float, stop: threading.Event) -> None:
        assert self._bus is not None
        while not stop.is_set():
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
            now = time.monotonic()
            self.handle_frame(msg.arbitration_id, bytes(msg.data), now)
            if isinstance(self.state, p.State) and self._state_asked is None:
                self.decide(now)  # answer a state at once: the command round trip is not a poll period
