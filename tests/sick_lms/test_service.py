"""sick_lms over real Zenoh: emulator process on a pty, bridge process on the router."""

import pytest

from tests.conftest import wait_until
from tests.sick_lms.emulator_process import EmulatorProcess

pytestmark = pytest.mark.integration


def test_scans_flow_device_loss_is_reported_and_zenoh_side_stays_alive(bus, launch, collector):
    alive = {}
    bus.watch_liveliness("alive/*", lambda s, up: alive.__setitem__(s.split("/", 1)[1], up))
    health = []
    bus.subscribe("health/sick_lms", lambda k, m: health.append(m))
    bus.subscribe("sensor/scan", collector)
    with EmulatorProcess("services.sick_lms.emulator") as emu:
        bridge = launch("services.sick_lms", "--time-mode", "realtime", "--baud-switch-wait", "0.05",
                        "--scan-timeout", "0.3", env={"MOBMAN_PORT": emu.address, "MOBMAN_RESOLUTION": "0.5"})
        wait_until(lambda: len(collector.messages("sensor/scan")) >= 3, 20, what="scans")
        scan = collector.last("sensor/scan")
        assert scan["ranges"].shape == (361,) and scan["angle_min"] == pytest.approx(-1.5707963, abs=1e-6)
        assert scan["tick"] is None and scan["seq"] >= 2
        assert emu.send("garbage 30").startswith("OK")
        assert emu.send("bad_crc 2").startswith("OK")
        wait_until(lambda: health and health[-1]["crc_errors"] >= 2 and health[-1]["garbage_bytes"] >= 30, 10, what="faults in health")
        emu.send("stop")
        wait_until(lambda: health[-1]["device_lost"] == 1, 10, what="device_lost in health")
        n = len(health)
        wait_until(lambda: len(health) >= n + 2, 10, what="health keeps coming")
        assert alive.get("sick_lms") is True and bridge.proc.poll() is None
        emu.send("resume")
        count = len(collector.messages("sensor/scan"))
        wait_until(lambda: len(collector.messages("sensor/scan")) > count + 3, 20, what="scans again")
        wait_until(lambda: health[-1]["device_lost"] == 0, 10, what="device back in health")
    wait_until(lambda: health[-1]["device_lost"] == 1, 10, what="emulator process gone")
    assert bridge.proc.poll() is None

