"""The PG70 bridge's device loop against the emulator on python-can's virtual bus, and on slcan over a pty."""

import threading
import uuid

import pytest

from services.schunk_pg70 import protocol as p
from services.schunk_pg70.bridge import Pg70Bridge, Pg70Settings
from services.schunk_pg70.emulator import Pg70Emulator, VirtualTransport
from shared import robot
from tests.conftest import wait_until


class Running:
    def __init__(self, object_width=None, **settings):
        channel = f"pg70-{uuid.uuid4().hex[:8]}"
        self.states: list[dict] = []
        self.emu = Pg70Emulator(VirtualTransport(channel), module=12, object_width_mm=object_width)
        defaults = {"interface": "virtual", "channel": channel, "module": 12, "poll_rate": 50.0}
        self.bridge = Pg70Bridge(Pg70Settings(**{**defaults, **settings}), self.states.append)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.bridge.run, args=(self.stop,), daemon=True)

    def __enter__(self):
        self.emu.start()
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)
        self.emu.close()

    def referenced(self):
        wait_until(lambda: self.bridge.state is not None and self.bridge.state.referenced
                   and not self.bridge.state.moving, 10, what="referenced")

    @property
    def last(self):
        return self.states[-1]


def test_references_at_start_then_closes_on_an_object_and_reports_holding():
    with Running(object_width=40.0) as r:
        r.referenced()
        assert r.bridge.counters["references_sent"] == 1
        assert r.bridge.state.position_mm == pytest.approx(p.PG70_STROKE_MM)
        r.bridge.holding_name = "bottle"
        r.bridge.set_command(True)
        wait_until(lambda: r.last["holding"] == "bottle", 5, what="holding")
        assert r.last["opening"] == pytest.approx(0.040, abs=1e-4)
        assert r.bridge.counters["blocked_events"] == 1
        assert r.bridge.health()["holding"] == 1 and r.bridge.health()["command_rtt_p50_ms"] > 0
        # While closing, the opening shrank at the PG70's speed: never held before the fingers got there.
        assert all(s["holding"] is None for s in r.states if s["opening"] > 0.0405)
        r.bridge.set_command(False)
        wait_until(lambda: r.last["opening"] == pytest.approx(robot.GRIPPER_MAX_OPENING, abs=1e-4)
                   and not r.bridge.state.moving, 5, what="open")
        assert r.last["holding"] is None


def test_closing_on_nothing_is_not_holding():
    with Running(object_width=None) as r:
        r.referenced()
        r.bridge.set_command(True)
        wait_until(lambda: r.bridge.state.position_mm == 0.0 and not r.bridge.state.moving, 5, what="closed")
        assert r.last["holding"] is None and r.bridge.counters["pos_reached_events"] >= 2


def test_an_error_is_acknowledged_and_the_grasp_resumes():
    with Running(object_width=30.0) as r:
        r.referenced()
        r.emu.inject("error 0xDE")
        wait_until(lambda: r.bridge.counters["acks_sent"] >= 2, 5, what="acknowledged")
        assert r.bridge.counters["errors_reported"] >= 1
        r.bridge.set_command(True)
        wait_until(lambda: r.last["holding"] is not None, 5, what="holding after the acknowledgement")
        assert r.emu.stats()["error_code"] == 0 and r.bridge.health()["error_code"] == 0


def test_a_command_refused_in_error_is_sent_again_after_the_acknowledgement():
    with Running(object_width=30.0, ack_retry=0.3) as r:
        r.referenced()
        with r.emu._lock:
            r.emu.model.error_code = 0xD9  # error without telling: found by the next state answer
        r.bridge.set_command(True)
        wait_until(lambda: r.last["holding"] is not None, 5, what="holding")
        assert r.bridge.counters["acks_sent"] >= 2


def test_a_silent_module_is_lost_within_its_timeout_and_found_again():
    with Running(device_timeout=0.3) as r:
        r.referenced()
        r.emu.inject("silent")
        n = len(r.states)
        wait_until(lambda: r.bridge.device_lost, 2, what="lost")
        assert r.bridge.counters["device_lost_events"] == 1 and r.bridge.counters["timeouts"] >= 1
        published_while_lost = len(r.states)
        assert published_while_lost - n <= 2  # nothing published once silent (at most answers in flight)
        r.emu.inject("resume")
        wait_until(lambda: not r.bridge.device_lost and r.bridge.state is not None, 3, what="back")
        assert len(r.states) > published_while_lost


def test_a_module_that_lost_its_reference_is_referenced_again():
    with Running(object_width=30.0) as r:
        r.referenced()
        with r.emu._lock:
            r.emu.model.referenced = False  # a power cycle of the module
        wait_until(lambda: r.bridge.counters["references_sent"] >= 2, 3, what="second reference")
        r.referenced()


def test_malformed_frames_are_counted_and_survived():
    with Running(object_width=30.0) as r:
        r.referenced()
        r.emu.inject("garbage 20")
        wait_until(lambda: r.bridge.counters["malformed_frames"] >= 20, 3, what="garbage counted")
        r.bridge.set_command(True)
        wait_until(lambda: r.last["holding"] is not None, 5, what="holding after garbage")
        assert not r.bridge.device_lost


def test_bad_settings_are_refused():
    for bad in ({"grip_current": 9.0}, {"module": 0}, {"poll_rate": 0.1}, {"open_mm": 80.0}):
        with pytest.raises(ValueError):
            Pg70Settings(**bad)
