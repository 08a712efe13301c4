"""The monitoring tools against a real service: the simulator in real time, over a real router."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

import msgpack
import pytest

from shared.recording import read_recording
from tests.conftest import Process, wait_until
from tests.monitoring.test_monitor_integration import run_cli, wait_alive
from tests.monitoring.test_record_replay_integration import cli_env

pytestmark = pytest.mark.integration

SIM_KEYS = ("clock", "sensor/odom", "sensor/joints", "sensor/gripper", "sensor/scan", "truth/state")


def test_monitor_and_record_the_simulator(router, robot_name, bus, launch, tmp_path):
    launch("sim", "--time-mode", "realtime", "--camera-every", "4")
    wait_alive(bus, {"sim"}, timeout=60)
    ticks: list[tuple[float, int]] = []
    lock = threading.Lock()

    def on_clock(_key, msg):
        with lock:
            ticks.append((time.time(), msg["tick"]))

    bus.subscribe("clock", on_clock)
    wait_until(lambda: len(ticks) > 20, 60, what="the simulator's clock")

    out = tmp_path / "sim.mcap"
    rec = Process([sys.executable, "-m", "shared.cli", "record", "-o", str(out), f"mobman/{robot_name}/**", "--connect", router.endpoint],
                  cli_env(), tmp_path / "record.log")
    result = run_cli("monitor", f"mobman/{robot_name}/**", "--once", "--json", "--duration", "3", "--connect", router.endpoint)
    rec.proc.send_signal(signal.SIGINT)
    assert rec.proc.wait(30) == 0, rec.output()
    assert result.returncode == 0, result.stderr
    snap = json.loads(result.stdout)

    # The true clock rate while the monitor watched, from tick numbers seen by an independent subscriber.
    with lock:
        seen = [(t, k) for t, k in ticks if snap["started"] <= t <= snap["time"]]
    true_rate = (seen[-1][1] - seen[0][1]) / (seen[-1][0] - seen[0][0])
    prefix = f"mobman/{robot_name}/"
    for suffix in SIM_KEYS:
        entry = snap["keys"][prefix + suffix]
        assert entry["rate_hz"] == pytest.approx(true_rate, rel=0.10), (suffix, entry, true_rate)
        assert "sim" in entry["publishers"] + entry["publisher_services"], (suffix, entry)
    camera = snap["keys"][prefix + "sensor/camera"]
    assert camera["rate_hz"] == pytest.approx(true_rate / 4, rel=0.15)
    assert camera["size_mean_B"] > 230_000
    sim = next(s for s in snap["services"] if s["service"] == "sim" and s["robot"] == robot_name)
    assert sim["alive"] is True and sim["health"]["service"] == "sim"

    contents = read_recording(out)
    assert contents.complete
    recorded_ticks = [msgpack.unpackb(m.data)["tick"] for m in contents.messages if m.key == prefix + "clock"]
    assert len(recorded_ticks) > 20
    assert recorded_ticks == list(range(recorded_ticks[0], recorded_ticks[0] + len(recorded_ticks)))  # none lost
