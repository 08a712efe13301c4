"""Perception's visual servo closed through the camera bridge (lockstep, real Zenoh, real OpenCV).

The chain of tests/perception/test_closed_loop.py with the simulator's own camera off
(``--camera-every 0``): the camera emulator renders the view of the simulator's true tool pose
(``truth/state`` of every tick) into a live image sequence numbered by tick; the camera bridge
(its own process) reads it with OpenCV's VideoCapture and publishes ``sensor/camera`` stamped
with that tick (``--sequence-ticks``); perception and arm_control run in lockstep on it. The
test's driver answers tick k only once perception's marker of tick k is out, so the camera hop
never falls behind the simulator however loaded the machine. Then the camera freezes: the
bridge reports it stalled, publishes nothing stale, and perception reports the marker unseen.
"""

from __future__ import annotations

import time

import pytest

from services.camera.emulator import CameraEmulator, TickedTruthFollower
from tests.conftest import wait_until
from tests.perception.closed_loop import (
    DEPTH_TOL,
    LATERAL_TOL,
    Driver,
    chain_args,
    make_scenario,
)

# Every tick waits for a render, a file and two processes: minutes on a loaded 2-core machine.
pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(900)]


class CameraPacedDriver(Driver):
    """Answers a tick only once the bridge has published that tick's frame and perception its marker
    (or 10 s passed), so the simulator never runs ahead of the camera hop."""

    def __init__(self, bus, start_tool):
        super().__init__(bus, start_tool)
        self.frame_ticks: set[int] = set()
        bus.subscribe("sensor/camera", lambda _k, m: self.frame_ticks.add(m["tick"]))

    def _truth(self, tick: int, timeout: float = 5.0) -> dict | None:
        truth = super()._truth(tick, timeout)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with self.lock:
                if tick in self.markers and tick in self.frame_ticks:
                    break
            time.sleep(0.001)
        return truth


def test_servo_converges_on_frames_from_the_camera_bridge(bus, launch, tmp_path):
    scenario, start = make_scenario(tmp_path)
    driver = CameraPacedDriver(bus, start)
    alive, health = {}, {}
    bus.watch_liveliness("alive/*", lambda suffix, up: alive.__setitem__(suffix.split("/", 1)[1], up))
    bus.subscribe("health/camera", lambda _k, m: health.update(m))
    arm_health: dict = {}
    bus.subscribe("health/arm_control", lambda _k, m: arm_health.update(m))
    emulator = CameraEmulator(tmp_path / "frames", TickedTruthFollower(bus, str(scenario)))
    args = chain_args(scenario)
    args["sim"] = [*args["sim"], "--camera-every", "0", "--wait-for", "perception,arm_control,camera"]
    # The frame of tick k comes after the clock of tick k (render, file, bridge): perception waits for it
    # up to 10 s instead of 3 s, or on a loaded machine it gives the camera up and steps without frames.
    perception = args["services.perception"]
    perception[perception.index("--lockstep-timeout") + 1] = "10.0"
    # The test answers a tick (plan, weights, pose) only once that tick's marker is in, so the arm
    # waits on the camera hop too: with 3 s it gave up under load, and a runtime that timed out on
    # an input stops waiting for it (docs/internals.md), so every later tick was a stale stop.
    arm = args["services.arm_control"]
    arm[arm.index("--lockstep-timeout") + 1] = "10.0"
    sim = args["sim"]
    sim[sim.index("--command-timeout") + 1] = "25.0"  # longer than the arm's own wait
    with emulator:
        procs = {"camera": launch("services.camera", "--time-mode", "lockstep", "--source", emulator.pattern,
                                  "--sequence-ticks")}
        procs.update({module: launch(module, *a) for module, a in args.items()})
        wait_until(lambda: all(alive.get(n) for n in ("sim", "camera", "perception", "arm_control")), 150,
                   what="sim, camera, perception and arm_control alive")  # imports are slow on a loaded machine
        result = driver.run(max_sim_s=10.0, hold_s=1.0, wall_timeout_s=700.0)
        # The bridge's last report while the loop ran (1 Hz): once the driver stops answering, no
        # frame comes and the bridge rightly reports itself stalled 0.5 s later.
        health_in_run = dict(health)
        for module, proc in procs.items():
            assert proc.proc.poll() is None, f"{module} died:\n{proc.output()[-2000:]}"
        first = result.history[0]
        assert first[1] > 0.04 and abs(first[2] - 0.10) < 0.01, f"did not start at the offset: {first}"
        assert result.converged, (
            f"not aligned after {result.ticks} ticks: lateral {result.final_lateral_m * 1e3:.1f} mm, "
            f"depth {result.final_depth_m * 1e3:.1f} mm; camera health {health}; arm health {arm_health}; "
            f"last markers {[(t, m.get('visible'), m.get('frame_stamp')) for t, m in sorted(driver.markers.items())[-5:]]}")
        assert result.final_lateral_m < LATERAL_TOL and abs(result.final_depth_m) < DEPTH_TOL
        print(f"converged at sim {result.sim_time_s:.2f} s after {result.ticks} ticks, {result.wall_time_s:.0f} s wall")
        with driver.lock:
            seen = [m["visible"] for t, m in sorted(driver.markers.items())[-20:]]
        assert all(seen), seen  # the marker seen through the bridge, tick after tick
        # frames through the bridge, as the bus delivered them (the 1 Hz health report lags up to a
        # second behind a loop that runs at 50 Hz on a quiet machine: it said 27 of them)
        with driver.lock:
            frames = len(driver.frame_ticks)
        assert frames > 30 and health_in_run.get("frames_published", 0) > 0, (frames, health_in_run)
        assert health_in_run["stalled"] == 0 and health_in_run["bad_frames"] == 0, health_in_run
        # The camera freezes (the same image again every tick): stalled, nothing stale, marker unseen.
        emulator.inject("freeze")
        wait_until(lambda: health.get("stalled") == 1, 15, what="camera stalled in health")
        published = health["frames_published"]
        frozen_from = max(driver.markers)
        driver_thread_markers = driver.run(max_sim_s=result.history[-1][0] + 0.5, hold_s=100.0, wall_timeout_s=120.0)
        assert driver_thread_markers.ticks > 0
        with driver.lock:
            later = [m for t, m in sorted(driver.markers.items()) if t > frozen_from + 2]
        assert later and not any(m["visible"] for m in later), [m["visible"] for m in later]
        assert health["frames_published"] <= published + 1 and health["frozen_frames"] > 0
