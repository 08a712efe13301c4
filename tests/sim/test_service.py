"""The simulator service over real Zenoh: lockstep determinism, no hang without commanders, realtime."""

from __future__ import annotations

import math
import queue
import threading

import numpy as np
import pytest

from shared import robot
from tests.conftest import wait_until

pytestmark = pytest.mark.integration

TICKS = 200


def command_for(tick: int) -> tuple[dict, dict, dict]:
    """A deterministic commander: drive and turn, wave the arm, close the gripper half way."""
    u = 0.4 / (math.pi * robot.WHEEL_DIAMETER)
    wheels = {"u_left": u * (1.0 - 0.3 * math.sin(tick / 15.0)), "u_right": u}
    arm = {"qd": [0.3 * math.sin(tick / 10.0 + j) for j in range(7)]}
    grip = {"close": tick >= TICKS // 2}
    return wheels, arm, grip


class Commander:
    """Answers every clock tick with the commands stamped with that tick, from its own thread
    (the subscriber callback only queues the tick: no Zenoh call inside a callback)."""

    def __init__(self, bus):
        self.bus = bus
        self.ticks: queue.Queue[int] = queue.Queue()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def on_clock(self, _key, msg):
        self.ticks.put(msg["tick"])

    def _run(self):
        while not self.stop.is_set():
            try:
                tick = self.ticks.get(timeout=0.05)
            except queue.Empty:
                continue
            wheels, arm, grip = command_for(tick)
            stamp = tick / 20.0
            self.bus.publish("cmd/wheels", wheels, stamp=stamp, tick=tick)
            self.bus.publish("cmd/arm", arm, stamp=stamp, tick=tick)
            self.bus.publish("cmd/gripper", grip, stamp=stamp, tick=tick)

    def __enter__(self):
        self.sub = self.bus.subscribe("clock", self.on_clock)
        self.thread.start()
        self.token = self.bus.declare_token("alive/test_commander")
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)
        self.sub.undeclare()
        self.token.undeclare()


def run_lockstep(bus, launch, collector, raw: list[bytes]):
    key = bus.key("truth/state")
    subs = [bus.subscribe_raw(key, lambda sample: raw.append(sample.payload.to_bytes())),
            bus.subscribe("sensor/scan", collector), bus.subscribe("sensor/camera", collector)]
    with Commander(bus):
        # A generous command timeout: on a loaded machine a late answer must not turn into a zero command.
        proc = launch("sim", "--max-ticks", str(TICKS), "--wait-for", "test_commander", "--camera-every", "10",
                      "--command-timeout", "10")
        assert proc.proc.wait(120) == 0, proc.output()
    wait_until(lambda: len(raw) >= TICKS + 1, timeout=10, what="all truth/state messages")
    for sub in subs:
        sub.undeclare()


def _without_src(payloads: list[bytes]) -> list[bytes]:
    from shared import codec
    out = []
    for p in payloads:
        msg = codec.decode(p)
        assert len(msg.pop("src")) == 32  # a Zenoh session id
        out.append(codec.encode(msg))
    return out


def test_lockstep_truth_stream_is_byte_identical_across_runs(bus, launch, collector):
    first: list[bytes] = []
    run_lockstep(bus, launch, collector, first)
    second: list[bytes] = []
    run_lockstep(bus, launch, type(collector)(), second)
    assert len(first) == len(second) == TICKS + 1
    # byte for byte but for the header's ``src``, the publishing session's id (shared/authority.py)
    assert _without_src(first) == _without_src(second)
    # The run really moved: drove, waved the arm and closed the gripper.
    from shared import codec
    last = codec.decode(first[-1])
    assert last["tick"] == TICKS and last["x"] > 1.5
    assert last["gripper_opening"] < robot.GRIPPER_MAX_OPENING


def test_published_scan_and_camera(bus, launch, collector):
    raw: list[bytes] = []
    run_lockstep(bus, launch, collector, raw)
    scans = collector.messages("sensor/scan")
    assert len(scans) == TICKS + 1
    first = next(s for s in scans if s["tick"] == 0)
    r = first["ranges"]
    assert r.shape == (181,)
    # From (1, 3, 0): laser at x = 1.25; bottom and top walls 3 m to the sides, the table at x = 3.6.
    tol = 5 * 0.01 + robot.LASER_RESOLUTION
    assert r[0] == pytest.approx(3.0, abs=tol) and r[-1] == pytest.approx(3.0, abs=tol)
    assert r[90] == pytest.approx(3.6 - 1.25, abs=tol)
    cams = collector.messages("sensor/camera")
    assert len(cams) == TICKS // 10 + 1
    assert cams[0]["image"].shape == (robot.CAMERA_HEIGHT, robot.CAMERA_WIDTH, 3)


def test_a_silent_commander_does_not_hang_the_clock(bus, launch, collector):
    bus.subscribe("clock", collector)
    bus.subscribe("truth/state", collector)
    bus.declare_token("alive/test_listener")
    proc = launch("sim", "--max-ticks", "5", "--command-timeout", "0.2", "--wait-for", "test_listener",
                  "--camera-every", "0")
    assert proc.proc.wait(60) == 0, proc.output()
    wait_until(lambda: len(collector.messages("truth/state")) >= 6, timeout=5, what="6 states")
    ticks = [m["tick"] for m in collector.messages("clock")]
    assert ticks == list(range(6))
    # Zero commands applied: the platform stood still, the arm stayed home.
    states = collector.messages("truth/state")
    assert states[-1]["x"] == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(states[-1]["q"], robot.ARM_HOME)


def test_realtime_steps_on_the_wall_clock_with_the_latest_command(bus, launch, collector):
    bus.subscribe("clock", collector)
    bus.subscribe("truth/state", collector)
    bus.declare_token("alive/test_listener")
    proc = launch("sim", "--time-mode", "realtime", "--max-ticks", "40", "--wait-for", "test_listener",
                  "--camera-every", "0")
    wait_until(lambda: collector.messages("clock"), timeout=20, what="the first clock")
    u = 0.3 / (math.pi * robot.WHEEL_DIAMETER)
    stop = threading.Event()

    def send():  # a realtime commander: 20 Hz, no tick
        while not stop.wait(0.05):
            bus.publish("cmd/wheels", {"u_left": u, "u_right": u}, tick=None)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        assert proc.proc.wait(60) == 0, proc.output()
    finally:
        stop.set()
        sender.join(2)
    clocks = collector.messages("clock")
    assert all(m["mode"] == "realtime" for m in clocks)
    assert clocks[-1]["tick"] == 40
    assert collector.messages("truth/state")[-1]["x"] > 1.1
