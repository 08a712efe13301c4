"""segway_rmp over real Zenoh: emulator process speaking slcan on a pty, bridge process on the router."""

import math
import time

import pytest

from services.segway_rmp import protocol as p
from tests.conftest import wait_until
from tests.sick_lms.emulator_process import EmulatorProcess

pytestmark = pytest.mark.integration


def test_wheels_to_can_odometry_back_stale_stop_and_device_loss(bus, launch, collector):
    alive = {}
    bus.watch_liveliness("alive/*", lambda s, up: alive.__setitem__(s.split("/", 1)[1], up))
    health = []
    bus.subscribe("health/segway_rmp", lambda k, m: health.append(m))
    bus.subscribe("sensor/odom", collector)
    bus.subscribe("telemetry/segway_rmp/status", collector)
    with EmulatorProcess("services.segway_rmp.emulator", "--turn-scale", "rad1024pi") as emu:
        bridge = launch("services.segway_rmp", "--time-mode", "realtime", "--slcan-open-wait", "0.1",
                        "--turn-scale", "rad1024pi",
                        env={"MOBMAN_INTERFACE": "slcan", "MOBMAN_CHANNEL": emu.address, "MOBMAN_COMMAND_RATE": "100"})
        wait_until(lambda: alive.get("segway_rmp") is True, 20, what="alive/segway_rmp")
        wait_until(lambda: emu.stats()["mode"] == p.OperationalMode.TRACTOR, 20, what="start-up configuration")
        v, w = p.wheels_to_body(0.4, 0.5)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            bus.publish("cmd/wheels", {"u_left": 0.4, "u_right": 0.5})
            time.sleep(0.05)
        stats = emu.stats()
        assert stats["cmd_v_counts"] == round(v * 332) and stats["cmd_turn_counts"] == round(w * 1024 / math.pi)
        odom = collector.last("sensor/odom")
        assert odom["yaw_rate"] == pytest.approx(w, abs=0.02)
        assert odom["v_right"] > odom["v_left"] > 0 and odom["tick"] is None
        status = collector.last("telemetry/segway_rmp/status")
        assert status["operational_mode"] == p.OperationalMode.TRACTOR and status["base_battery_v"] == pytest.approx(72.0)
        # platform_control goes quiet: zero within the bridge's 0.2 s time-out, long before the RMP's own 0.4 s
        wait_until(lambda: emu.stats()["cmd_v_counts"] == 0, 2.0, what="zero command")
        wait_until(lambda: emu.stats()["v"] == 0.0, 3.0, what="base at rest")
        wait_until(lambda: health and health[-1]["stale_command_sends"] > 0, 5, what="stale sends in health")
        emu.send("garbage 5")
        emu.send("drop 2")
        wait_until(lambda: health[-1]["malformed_frames"] >= 5 and health[-1]["missing_frames"] >= 2, 10, what="faults in health")
        emu.send("stop")
        wait_until(lambda: health[-1]["device_lost"] == 1, 10, what="device_lost")
        assert alive.get("segway_rmp") is True and bridge.proc.poll() is None
        emu.send("resume")
        wait_until(lambda: health[-1]["device_lost"] == 0, 10, what="device back")
    wait_until(lambda: health[-1]["device_lost"] == 1, 10, what="adapter gone")
    n = len(health)
    wait_until(lambda: len(health) > n + 1, 10, what="health goes on")
    assert bridge.proc.poll() is None


def test_the_bridge_hears_the_laser_and_slows_the_base_whatever_cmd_wheels_says(bus, launch):
    """Over Zenoh: sensor/scan with a wall 0.3 m before the footprint; cmd/wheels at the schema's
    maximum; the RMP receives a stop, and health/segway_rmp counts the interventions."""
    import numpy as np

    from shared import messages, robot
    health = []
    bus.subscribe("health/segway_rmp", lambda k, m: health.append(m))
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    wall = robot.FOOTPRINT_RADIUS - robot.LASER_MOUNT[0] + 0.03  # within the 5 cm margin: no way forward at all
    ranges = np.where(np.cos(angles) > 1e-3, np.minimum(8.0, wall / np.maximum(np.cos(angles), 1e-3)), 8.0)
    scan = {"ranges": ranges.tolist(), "angle_min": -math.pi / 2, "angle_increment": math.pi / 180, "range_max": 8.0}
    with EmulatorProcess("services.segway_rmp.emulator") as emu:
        launch("services.segway_rmp", "--time-mode", "realtime", "--slcan-open-wait", "0.1",
               env={"MOBMAN_INTERFACE": "slcan", "MOBMAN_CHANNEL": emu.address, "MOBMAN_COMMAND_RATE": "100"})
        wait_until(lambda: emu.stats()["mode"] == p.OperationalMode.TRACTOR, 20, what="start-up configuration")
        u = messages.WHEEL_SPEED_MAX
        sent = []
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            bus.publish("sensor/scan", scan)
            bus.publish("cmd/wheels", {"u_left": u, "u_right": u})
            sent.append(emu.stats()["cmd_v_counts"])
            time.sleep(0.05)
        assert sent[-1] == 0 and emu.stats()["v"] == 0.0, sent
        wait_until(lambda: health and health[-1]["safety_platform_slowdowns"] > 10, 5, what="interventions in health")
        assert health[-1]["protective_field"] == "armed"
        print(f"segway_rmp over Zenoh: {health[-1]['safety_platform_slowdowns']} commands capped; RMP velocity counts {sent[-5:]}")
