"""Platform control in realtime over real Zenoh: the test publishes every input at 20 Hz.

Checks the age limit (default 3 control periods), that a NaN pose (dropped by the runtime as
not finite) stops the platform, the ramps, and that motion resumes once every input is fresh.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from shared import robot
from tests.conftest import wait_until

pytestmark = pytest.mark.integration

PERIOD = 0.05


class Feeder(threading.Thread):
    """Publishes pose/scan/plan/weights at 20 Hz; ``pose_mode`` is "ok", "silent" or "nan"."""

    def __init__(self, bus):
        super().__init__(daemon=True)
        self.bus = bus
        self.pose_mode = "ok"
        self.stop_event = threading.Event()

    def run(self):
        scan = {"ranges": np.full(181, 8.0), "angle_min": -math.pi / 2, "angle_increment": math.pi / 180,
                "range_max": 8.0}
        plan = {"phase": "move", "task": 0, "platform_target": [20.0, 0.0], "tool_target": None,
                "visual_servo": False}
        weights = {"w_mobile": 1.0, "w_acquisition": 0.0, "w_retract": 1.0}
        pose = {"x": 0.0, "y": 0.0, "theta": 0.0, "cov": np.eye(3) * 1e-4, "lines_matched": 4}
        while not self.stop_event.wait(PERIOD):
            self.bus.publish("sensor/scan", scan)
            self.bus.publish("coord/plan", plan)
            self.bus.publish("coord/weights", weights)
            if self.pose_mode == "ok":
                self.bus.publish("state/pose", pose)
            elif self.pose_mode == "nan":
                self.bus.publish("state/pose", dict(pose, x=float("nan")), check=False)


def speed(w):
    return 0.5 * (w["u_left"] + w["u_right"]) * math.pi * robot.WHEEL_DIAMETER


def test_realtime_age_limit_nan_and_resume(bus, launch):
    wheels, health, alive = [], {}, {}
    lock = threading.Lock()

    def on_wheels(_k, m):
        with lock:
            wheels.append(speed(m))

    bus.subscribe("cmd/wheels", on_wheels)
    bus.subscribe("health/platform_control", lambda _k, m: health.update(m))
    bus.watch_liveliness("alive/*", lambda s, up: alive.__setitem__(s.split("/", 1)[1], up))
    # the paper's layer alone: the feeder's target (20, 0) is far outside any map
    proc = launch("services.platform_control", "--time-mode", "realtime", "--rate", "20", "--route", "off")
    wait_until(lambda: alive.get("platform_control"), timeout=20, what="alive/platform_control")
    feeder = Feeder(bus)
    feeder.start()
    try:
        def v_now():
            with lock:
                return wheels[-1] if wheels else 0.0

        wait_until(lambda: v_now() > 0.5, timeout=20, what="the platform speeding up")
        for mode in ("silent", "nan"):
            feeder.pose_mode = mode
            with lock:
                start = len(wheels)
            wait_until(lambda: v_now() == 0.0, timeout=20, what=f"a stop with the pose {mode}")
            with lock:
                ramp = np.array(wheels[start - 1:])
            assert ramp[0] > 0.4
            assert np.all(np.diff(ramp) >= -robot.A_MAX * PERIOD - 1e-9), np.diff(ramp)  # never a jump
            # the last good pose stays fresh for 3 periods (the age limit), then the ramp only goes down
            first_down = int(np.argmax(np.diff(ramp) < -1e-9))
            assert first_down <= 10, ramp
            assert np.all(np.diff(ramp[first_down:]) <= 1e-9), ramp
            feeder.pose_mode = "ok"
            wait_until(lambda: v_now() > 0.5, timeout=20, what=f"motion resuming after the pose was {mode}")
        wait_until(lambda: health.get("drops", {}).get("not_finite", 0) > 0, timeout=10,
                   what="NaN poses counted as drops on health/platform_control")
        assert health["modes"].get("stale", 0) > 0 and health["modes"].get("run", 0) > 0
    finally:
        feeder.stop_event.set()
        feeder.join(2)
    assert proc.proc.poll() is None, proc.output()[-2000:]
