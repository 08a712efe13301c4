"""schunk_pg70 over real Zenoh: emulator process (SMP on slcan over a pty), bridge process on the router."""

import time

import numpy as np
import pytest

from shared import param_client, robot
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from tests.conftest import wait_until
from tests.sick_lms.emulator_process import EmulatorProcess

pytestmark = pytest.mark.integration


def test_reference_grasp_release_error_and_silence_over_zenoh(bus, launch, collector):
    alive, health = {}, {}
    bus.watch_liveliness("alive/*", lambda s, up: alive.__setitem__(s.split("/", 1)[1], up))
    bus.subscribe("health/schunk_pg70", lambda k, m: health.update(m))
    bus.subscribe("sensor/gripper", collector)
    pick = load_scenario(DEFAULT_SCENARIO).tasks[0].pick
    with EmulatorProcess("services.schunk_pg70.emulator", "--object-width", "60") as emu:
        launch("services.schunk_pg70", "--time-mode", "realtime", "--slcan-open-wait", "0.1", "--device-timeout", "0.5",
               env={"MOBMAN_INTERFACE": "slcan", "MOBMAN_CHANNEL": emu.address})
        wait_until(lambda: alive.get("schunk_pg70") is True, 30, what="alive/schunk_pg70")
        wait_until(lambda: health.get("referenced") == 1 and health.get("moving") == 0, 20, what="referenced")
        assert collector.last("sensor/gripper")["opening"] == pytest.approx(robot.GRIPPER_MAX_OPENING, abs=1e-4)
        # the bridge's run-time interface: its device state; no run-time parameters (settings are start-up only)
        reply = param_client.state(bus, "schunk_pg70")
        assert reply["state"]["referenced"] == 1 and reply["state"]["device"].startswith("PG70 module")
        assert param_client.list_params(bus, "schunk_pg70")[0]["params"] == []
        with pytest.raises(param_client.ServiceQueryError, match="no parameters"):
            param_client.set_params(bus, "schunk_pg70", {"frame_timeout": 1.0})
        plan = {"phase": "grasp", "task": 0, "platform_target": None, "tool_target": None, "visual_servo": False}

        def command(close: bool, until, what: str) -> None:
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline and not until():
                bus.publish("coord/plan", plan)
                bus.publish("cmd/gripper", {"close": close})
                time.sleep(0.05)
            assert until(), what

        command(True, lambda: collector.last("sensor/gripper")["holding"] == pick, "holding the bottle")
        assert collector.last("sensor/gripper")["opening"] == pytest.approx(0.060, abs=1e-4)
        command(False, lambda: collector.last("sensor/gripper")["opening"] > 0.0675, "open again")
        assert collector.last("sensor/gripper")["holding"] is None
        assert emu.send("error 0xDE") == "OK error 0xDE"
        wait_until(lambda: health.get("errors_reported", 0) >= 1 and health.get("acks_sent", 0) >= 2, 10,
                   what="error reported and acknowledged")
        assert emu.stats()["error_code"] == 0
        # Silence: lost within the device time-out, nothing published meanwhile; back after resume.
        emu.send("silent")
        wait_until(lambda: health.get("device_lost") == 1, 10, what="device lost")
        n = len(collector.messages("sensor/gripper"))
        time.sleep(1.0)
        assert len(collector.messages("sensor/gripper")) <= n + 1
        emu.send("resume")
        wait_until(lambda: health.get("device_lost") == 0, 10, what="device back")
        assert health["device_lost_events"] >= 1 and alive["schunk_pg70"]
        assert np.isfinite(health["state_rtt_p50_ms"]) and health["command_rtt_p50_ms"] > 0
