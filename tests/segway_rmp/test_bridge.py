"""The RMP bridge's device loop against the emulator: in-process virtual CAN bus, and slcan on a pty."""

import dataclasses
import math
import threading
import time
import uuid

import numpy as np
import pytest

from services.segway_rmp import protocol as p
from services.segway_rmp.bridge import RmpBridge, RmpSettings, wheel_command_to_counts
from services.segway_rmp.emulator import RmpEmulator, SlcanPtyTransport, VirtualTransport
from shared import robot, safety
from tests.conftest import wait_until


def test_next_command_goes_to_zero_when_stale():
    b = RmpBridge(RmpSettings(interface="virtual", channel="unused", cmd_timeout=0.2), lambda m: None)
    b.reported_mode = p.OperationalMode.TRACTOR  # configuration already confirmed
    assert p.decode_command(b.next_command(0.0))[:2] == (0, 0)  # nothing received yet
    b.set_command(0.5, 0.5, now=10.0)
    v = p.decode_command(b.next_command(10.1))
    assert v.velocity_counts == round(p.wheels_to_body(0.5, 0.5)[0] * 332) and v.turn_counts == 0
    assert p.decode_command(b.next_command(10.21))[:2] == (0, 0)
    assert b.counters["stale_command_sends"] == 2


def test_startup_configuration_rides_on_commands_until_confirmed():
    b = RmpBridge(RmpSettings(interface="virtual", channel="unused", velocity_scale=8), lambda m: None)
    b._pending_config = b.startup_configuration()
    sent = [p.decode_command(b.next_command(t)) for t in (0.0, 0.02, 0.04)]
    assert [(c.config_id, c.config_param) for c in sent] == [(10, 8), (16, 1), (0, 0)]
    assert b.next_command(0.6).hex()[8:] == "000a0008"  # not confirmed by 0x406 after 0.5 s: resent


def test_wheel_command_is_clipped_to_the_limits():
    counts = wheel_command_to_counts(10.0, 10.0, "deg7.8")
    assert counts.velocity == round(robot.V_MAX * 332) and counts.clipped
    counts = wheel_command_to_counts(-3.0, 3.0, "rad1024pi")
    assert counts.turn == round(robot.YAW_RATE_MAX * 1024 / 3.141592653589793) and counts.clipped


class Running:
    def __init__(self, transport, settings: RmpSettings):
        self.odom: list[dict] = []
        self.emu = RmpEmulator(transport)
        self.bridge = RmpBridge(settings, self.odom.append)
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

    @property
    def c(self):
        return self.bridge.counters

    def drive(self, u_left, u_right, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.bridge.set_command(u_left, u_right)
            time.sleep(0.02)


def virtual():
    channel = "rmp-" + uuid.uuid4().hex[:8]
    return VirtualTransport(channel), RmpSettings(interface="virtual", channel=channel, reconnect_wait=0.05)


def slcan():
    t = SlcanPtyTransport()
    return t, RmpSettings(interface="slcan", channel=t.path, slcan_open_wait=0.05, reconnect_wait=0.05)


@pytest.mark.parametrize("make", [virtual, slcan], ids=["virtual", "slcan"])
def test_configures_drives_and_stops_when_stale(make):
    with Running(*make()) as run:
        wait_until(lambda: run.emu.model.mode == p.OperationalMode.TRACTOR, what="tractor mode")
        assert run.emu.config_rx[:2] == [(10, 16), (16, 1)]
        run.drive(0.5, 0.6, 0.4)
        v, w = p.wheels_to_body(0.5, 0.6)
        assert run.emu.model.v == pytest.approx(v, abs=0.01) and run.emu.model.w == pytest.approx(w, abs=0.01)
        odom = run.odom[-1]
        assert odom["v_left"] == pytest.approx(v - w * robot.WHEELBASE / 2, abs=0.01)
        assert odom["yaw_rate"] == pytest.approx(w, abs=0.01)
        assert odom["dist_right"] > odom["dist_left"] > 0.0
        # no more cmd/wheels: zero goes out within cmd_timeout, the emulator stops (ramped)
        wait_until(lambda: run.emu.model.cmd_v_counts == 0 and run.emu.model.cmd_turn_counts == 0, timeout=3.0, what="zero command")
        wait_until(lambda: run.emu.model.v == 0.0, timeout=2.0, what="base at rest")
        assert run.c["stale_command_sends"] > 0
        n = run.c["commands_sent"]
        wait_until(lambda: run.c["commands_sent"] > n + 5, what="zero commands keep flowing")


@pytest.mark.parametrize("make", [virtual, slcan], ids=["virtual", "slcan"])
def test_malformed_and_missing_frames_are_counted(make):
    with Running(*make()) as run:
        wait_until(lambda: run.c["odom"] >= 5, what="odometry")
        run.emu.inject("garbage 4")
        run.emu.inject("drop 3")
        wait_until(lambda: run.c["malformed_frames"] >= 4 and run.c["missing_frames"] >= 3, what="faults counted")
        n = run.c["odom"]
        wait_until(lambda: run.c["odom"] > n + 5, what="odometry goes on")


def test_device_lost_keeps_sending_zero_and_reconfigures():
    with Running(*virtual()) as run:
        wait_until(lambda: run.emu.model.mode == p.OperationalMode.TRACTOR, what="tractor mode")
        run.emu.inject("stop")
        wait_until(lambda: run.bridge.device_lost, what="device lost")
        assert run.c["device_lost_events"] == 1 and run.bridge.health()["device_lost"] == 1
        n = run.c["commands_sent"]
        wait_until(lambda: run.c["commands_sent"] > n + 3, what="commands while lost")
        assert run.bridge.last_sent.velocity_counts == 0
        configs = len(run.emu.config_rx)
        run.emu.model.mode = p.OperationalMode.DISABLED  # as after a power cycle
        run.emu.inject("resume")
        wait_until(lambda: not run.bridge.device_lost and run.emu.model.mode == p.OperationalMode.TRACTOR, what="back and configured")
        assert len(run.emu.config_rx) > configs


def test_adapter_disappearing_is_survived():
    t, settings = slcan()
    with Running(t, settings) as run:
        wait_until(lambda: run.c["odom"] >= 3, what="odometry")
        run.emu.close()  # the USB adapter is pulled: the pty goes away
        wait_until(lambda: run.bridge.device_lost and run.c["bus_errors"] + run.c["timeouts"] >= 1, what="loss noticed")
        assert run.thread.is_alive()


def test_a_failing_publisher_is_counted_and_the_command_stream_goes_on():
    transport, settings = virtual()
    run = Running(transport, settings)

    def broken(_msg):
        raise RuntimeError("session closed")

    run.bridge.on_odom = broken
    with run:
        wait_until(lambda: run.c["callback_errors"] >= 5, what="publisher failures counted")
        n = run.c["commands_sent"]
        wait_until(lambda: run.c["commands_sent"] > n + 5, what="commands go on")
        assert run.thread.is_alive()


# --- the bridge's own safety layer: the protective field of sensor/scan (shared/safety.py) ---
def scan_with_wall(distance: float | None, beams: int = 181) -> dict:
    """An LMS291-like scan over 180 degrees: a wall across the way ``distance`` m ahead of the laser
    (None: no return anywhere)."""
    angles = np.linspace(-math.pi / 2, math.pi / 2, beams)
    ranges = np.full(beams, 8.0)
    if distance is not None:
        ahead = np.cos(angles) > 1e-3
        ranges[ahead] = np.minimum(8.0, distance / np.cos(angles[ahead]))
    return {"ranges": ranges, "angle_min": -math.pi / 2, "angle_increment": math.pi / (beams - 1), "range_max": 8.0}


def drive_with_scans(run, u_left, u_right, scan, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        run.bridge.field.on_scan(scan, time.monotonic())
        run.bridge.set_command(u_left, u_right)
        time.sleep(0.02)


def test_the_protective_field_slows_the_base_to_a_stop_before_the_wall():
    with Running(*virtual()) as run:
        wait_until(lambda: run.emu.model.mode == p.OperationalMode.TRACTOR, what="tractor mode")
        full = robot.V_MAX / (math.pi * robot.WHEEL_DIAMETER)  # rev/s for V_MAX straight ahead
        drive_with_scans(run, full, full, scan_with_wall(None), 0.3)  # nothing ahead: full speed goes out
        assert run.emu.model.cmd_v_counts == round(robot.V_MAX * 332) and run.c["safety_platform_slowdowns"] == 0
        # a wall 0.6 m ahead of the laser: 0.45 m of free way before the footprint circle
        free = 0.6 + robot.LASER_MOUNT[0] - robot.FOOTPRINT_RADIUS
        drive_with_scans(run, full, full, scan_with_wall(0.6), 0.3)
        v_sent = run.emu.model.cmd_v_counts / 332
        assert safety.speed_cap(free, 0.1) - 0.01 <= v_sent <= safety.speed_cap(free, 0.02) + 0.01, v_sent
        assert v_sent < 0.9 * robot.V_MAX
        n = run.c["safety_platform_slowdowns"]
        assert n >= 5 and run.bridge.health()["protective_field"] == "armed"
        # closer than the margin: forward is refused, turning on the spot and reversing are not
        drive_with_scans(run, full, full, scan_with_wall(robot.FOOTPRINT_RADIUS - robot.LASER_MOUNT[0] + 0.03), 0.3)
        assert run.emu.model.cmd_v_counts == 0 and run.emu.model.v == 0.0
        drive_with_scans(run, -0.3, 0.3, scan_with_wall(0.2), 0.3)
        assert run.emu.model.cmd_v_counts == 0 and run.emu.model.cmd_turn_counts != 0
        drive_with_scans(run, -0.3, -0.3, scan_with_wall(0.2), 0.3)
        assert run.emu.model.cmd_v_counts < 0
        print(f"protective field: wall 0.6 m ahead -> {v_sent:.3f} m/s sent for {robot.V_MAX} commanded; "
              f"{run.c['safety_platform_slowdowns']} capped commands")


def test_a_field_whose_scans_stop_stops_the_base():
    with Running(*virtual()) as run:
        wait_until(lambda: run.emu.model.mode == p.OperationalMode.TRACTOR, what="tractor mode")
        run.drive(0.5, 0.5, 0.3)  # no scan ever: the field is not armed (a bridge on the bench) and caps nothing
        assert run.emu.model.cmd_v_counts > 0 and run.bridge.health()["protective_field"].startswith("not armed")
        run.bridge.field.on_scan(scan_with_wall(None), time.monotonic())
        run.drive(0.5, 0.5, 0.2)
        assert run.emu.model.cmd_v_counts > 0
        run.drive(0.5, 0.5, safety.SCAN_TIMEOUT + 0.3)  # the laser went quiet
        assert run.emu.model.cmd_v_counts == 0 and run.c["protective_field_blind"] > 0
        assert run.bridge.health()["protective_field"] == "blind"


def test_the_field_can_be_switched_off():
    transport, settings = virtual()
    with Running(transport, dataclasses.replace(settings, protective_field=False)) as run:
        wait_until(lambda: run.emu.model.mode == p.OperationalMode.TRACTOR, what="tractor mode")
        drive_with_scans(run, 0.5, 0.5, scan_with_wall(0.3), 0.3)
        assert run.emu.model.cmd_v_counts == round(p.wheels_to_body(0.5, 0.5)[0] * 332)
        assert run.c["safety_platform_slowdowns"] == 0 and run.bridge.health()["protective_field"] == "off"


def test_driving_at_a_wall_at_full_speed_stops_before_it():
    """The commander says full speed ahead for 5 s; the laser sees a wall 2.0 m ahead, nearer as the
    emulated RMP drives (its own distance count): the base comes to rest the margin before it."""
    with Running(*virtual()) as run:
        wait_until(lambda: run.emu.model.mode == p.OperationalMode.TRACTOR, what="tractor mode")
        full = robot.V_MAX / (math.pi * robot.WHEEL_DIAMETER)
        start, wall = run.emu.model.dist_fore_aft, 2.0
        end, top = time.monotonic() + 5.0, 0.0
        while time.monotonic() < end:
            ahead = wall - (run.emu.model.dist_fore_aft - start)
            run.bridge.field.on_scan(scan_with_wall(ahead), time.monotonic())
            run.bridge.set_command(full, full)
            top = max(top, run.emu.model.v)
            time.sleep(0.01)
        gap = wall - (run.emu.model.dist_fore_aft - start) - (robot.FOOTPRINT_RADIUS - robot.LASER_MOUNT[0])
        assert run.emu.model.v == 0.0 and top > 0.5
        assert 0.5 * safety.PROTECTIVE_MARGIN <= gap <= 0.15, gap
        print(f"full speed at a wall: top {top:.2f} m/s, at rest {gap * 100:.1f} cm before it, "
              f"{run.c['safety_platform_slowdowns']} capped commands")
