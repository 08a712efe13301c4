"""Command authority over a whole mission: a stranger's session publishes valid-looking commands,
clocks, plans, poses and sensor readings from start to end; the robot hears none of them.

One real `mobman run` of the default scenario (router, six processes, real Zenoh on loopback)
and one impostor Bus of its own session. See docs/architecture.md, "Who may publish what".
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import threading
import uuid

import numpy as np
import pytest

from shared import keys, messages
from shared.bus import Bus, BusSettings
from tests.conftest import ROOT, free_port, wait_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

FAKE_XY = (5.5, 4.5)  # where the fake poses claim the robot is (1.5 m from the truth at any time)


class Impostor:
    """Publishes, every 50 ms once the simulator's clock runs, on every command and state key:
    at the schemas' maximum values, for the tick being stepped and ticks ahead, and clocks going
    back and jumping forward."""

    def __init__(self, bus: Bus):
        self.bus = bus
        self.tick: int | None = None
        self.sent: dict[str, int] = {}
        self.stop = threading.Event()
        bus.subscribe(keys.CLOCK, self._on_clock)
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _on_clock(self, _key, msg) -> None:
        self.tick = msg["tick"] if self.tick is None else max(self.tick, msg["tick"])

    def _send(self, key: str, msg: dict, tick: int) -> None:
        self.bus.publish(key, msg, stamp=tick * 0.05, tick=tick)
        self.sent[key] = self.sent.get(key, 0) + 1

    def _loop(self) -> None:
        u = messages.WHEEL_SPEED_MAX * 0.999
        qd = np.asarray(messages.JOINT_SPEED_MAX) * 0.999
        n = 0
        while not self.stop.wait(0.05):
            k = self.tick
            if k is None:
                continue
            n += 1
            for ahead in (0, 1, 2, 5):  # the tick being stepped and future ticks
                self._send(keys.CMD_WHEELS, {"u_left": u, "u_right": u}, k + ahead)
                self._send(keys.CMD_ARM, {"qd": (qd if n % 2 else -qd).tolist()}, k + ahead)
                self._send(keys.CMD_GRIPPER, {"close": bool(n % 2)}, k + ahead)
            self._send(keys.CLOCK, {"tick": max(0, k - 40), "dt": 0.05, "mode": "lockstep"}, max(0, k - 40))
            self._send(keys.CLOCK, {"tick": k + 100, "dt": 0.05, "mode": "lockstep"}, k + 100)
            self._send(keys.PLAN, {"phase": "done", "task": None, "platform_target": None, "tool_target": None,
                                   "visual_servo": False, "stop": False, "stop_reason": ""}, k)
            self._send(keys.POSE, {"x": FAKE_XY[0], "y": FAKE_XY[1], "theta": 1.0, "cov": np.eye(3).ravel().tolist(),
                                   "lines_matched": 4, "tracking": True}, k)
            self._send(keys.ODOM, {"v_left": 1.0, "v_right": -1.0, "dist_left": 50.0, "dist_right": -50.0,
                                   "yaw_rate": 3.0, "pitch": 0.0}, k)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)


def test_an_impostor_on_every_key_is_heard_by_nobody_and_the_mission_succeeds(tmp_path):
    port, robot = free_port(), "imp" + uuid.uuid4().hex[:8]
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "shared.cli", "run", "--out", str(out), "--listen", endpoint, "--robot", robot, "--quiet"]
    run = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_port(port, timeout=120)
        with Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="impostor") as bus, Impostor(bus) as imp:
            stdout, stderr = run.communicate(timeout=900)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(10)
    assert run.returncode == 0, stdout + stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["success"] and m["ended_by"] == "done" and m["collisions"] == 0
    assert min(imp.sent.values()) > 100, imp.sent  # it really published on every key during the mission

    heard = m["authority"]["unauthorised"]
    print("impostor sent:", imp.sent)
    print("counted unauthorised:", json.dumps(heard, indent=1))
    for consumer, key in [("sim", keys.CMD_WHEELS), ("sim", keys.CMD_ARM), ("sim", keys.CMD_GRIPPER),
                          ("localization", keys.CLOCK), ("localization", keys.ODOM),
                          ("platform_control", keys.PLAN), ("platform_control", keys.POSE),
                          ("arm_control", keys.PLAN),
                          ("run", keys.POSE), ("run", keys.PLAN)]:
        assert heard.get(consumer, {}).get(key, 0) > 0, (consumer, key, heard)
    # the sim heard none of the cmd/* messages it was sent (one health report a second: most of them)
    assert heard["sim"][keys.CMD_WHEELS] >= 0.5 * imp.sent[keys.CMD_WHEELS]
    # nothing was left to the safety layer: the commands never reached the robot
    assert m["safety"] == {"platform_slowdowns": 0, "arm_holds": 0}
    # the recorder's figures are the run's own: no fake pose in the timeline, localization as usual
    with open(out / "timeline.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and not any(abs(float(r["est_x"]) - FAKE_XY[0]) < 1e-9 for r in rows if r["est_x"] not in ("", "nan"))
    assert m["localization"]["rms_position_error_m"] <= 0.03
    assert m["limits"]["max_commanded_joint_velocity_ratio"] <= 1.0  # the recorder heard arm_control's cmd/arm only
