"""kuka_fri over real Zenoh: KRC emulator process on UDP loopback, bridge process on the router."""

import socket
import time

import numpy as np
import pytest

from shared import robot, safety
from tests.conftest import wait_until
from tests.sick_lms.emulator_process import EmulatorProcess

pytestmark = pytest.mark.integration


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_joints_flow_cmd_arm_moves_stale_holds_and_loss_is_reported(bus, launch, collector):
    alive = {}
    bus.watch_liveliness("alive/*", lambda s, up: alive.__setitem__(s.split("/", 1)[1], up))
    health = []
    bus.subscribe("health/kuka_fri", lambda k, m: health.append(m))
    bus.subscribe("sensor/joints", collector)
    port = free_udp_port()
    bridge = launch("services.kuka_fri", "--time-mode", "realtime", env={"MOBMAN_BIND": f"127.0.0.1:{port}"})
    wait_until(lambda: alive.get("kuka_fri") is True, 20, what="alive/kuka_fri")
    with EmulatorProcess("services.kuka_fri.emulator", "--remote", f"127.0.0.1:{port}", "--mon-cycles", "200") as emu:
        wait_until(lambda: emu.stats()["state"] == "CMD", 10, what="CMD mode")
        wait_until(lambda: collector.last("sensor/joints") is not None, 10, what="sensor/joints")
        np.testing.assert_allclose(collector.last("sensor/joints")["q"], robot.ARM_HOME, atol=1e-5)
        qd = np.array([0.2, -0.2, 0.1, 0.0, 0.0, 0.0, 0.3])
        end = time.monotonic() + 0.6
        while time.monotonic() < end:
            bus.publish("cmd/arm", {"qd": qd})
            time.sleep(0.05)
        moved = np.array(emu.stats()["q_msr"]) - robot.ARM_HOME
        still = qd == 0.0
        assert np.all(np.abs(moved[still]) < 1e-5)
        assert np.all(np.sign(moved[~still]) == np.sign(qd[~still]))
        assert np.all(np.abs(moved[~still]) > 0.005) and np.all(np.abs(moved) <= np.abs(qd) * 1.0 + 1e-5)
        # arm_control goes quiet: the bridge holds the position (messages still in flight on a loaded machine may land first)
        wait_until(lambda: health and health[-1]["hold_reason"] == "cmd/arm stale", 5, what="stale hold")

        def settled():
            q = np.array(emu.stats()["q_msr"])
            time.sleep(0.25)
            return np.allclose(emu.stats()["q_msr"], q, atol=1e-6)

        wait_until(settled, 5, what="position held")
        held = np.array(emu.stats()["q_msr"])
        time.sleep(0.3)
        np.testing.assert_allclose(emu.stats()["q_msr"], held, atol=1e-6)
        assert health[-1]["stale_command_cycles"] > 0
        wait_until(lambda: collector.last("sensor/joints")["qd"] is not None
                   and np.allclose(collector.last("sensor/joints")["qd"], 0.0, atol=1e-3), 5, what="qd back to zero")
        emu.send("drop 4")
        emu.send("garbage 1")
        wait_until(lambda: health[-1]["missing_frames"] >= 5 and health[-1]["bad_datagrams"] >= 1, 10, what="faults in health")
        emu.send("stop")
        wait_until(lambda: health[-1]["device_lost"] == 1, 10, what="device_lost")
        assert alive.get("kuka_fri") is True and bridge.proc.poll() is None
        emu.send("resume")
        wait_until(lambda: health[-1]["device_lost"] == 0, 10, what="controller back")


def test_cmd_arm_into_the_platform_is_held_and_counted_in_health(bus, launch):
    health = []
    bus.subscribe("health/kuka_fri", lambda k, m: health.append(m))
    port = free_udp_port()
    launch("services.kuka_fri", "--time-mode", "realtime", env={"MOBMAN_BIND": f"127.0.0.1:{port}"})
    with EmulatorProcess("services.kuka_fri.emulator", "--remote", f"127.0.0.1:{port}", "--mon-cycles", "200") as emu:
        wait_until(lambda: emu.stats()["state"] == "CMD", 10, what="CMD mode")
        qd = np.zeros(7)
        qd[1] = -0.5  # shoulder down: into the platform body within 0.5 rad
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            bus.publish("cmd/arm", {"qd": qd})
            time.sleep(0.05)
        q = np.array(emu.stats()["q_msr"])
        assert q[1] < robot.ARM_HOME[1] - 0.1 and 0.0 <= safety.body_clearance(q) <= 0.03
        wait_until(lambda: health and health[-1]["safety_arm_holds"] > 100, 5, what="holds in health")
        assert health[-1]["arm_guard"] == "on" and health[-1]["arm_body_clearance_m"] < 0.03
