"""Simulator benchmarks.

1. Step time: World.step plus every sensor message (odom, joints, gripper, 181-beam scan, camera
   render, truth) and their msgpack encoding, in process, on the default scenario: median, p99.
2. Lockstep speed of the sim alone over real Zenoh (a router on loopback, ``python -m sim`` as a
   process, this script answering every tick at once with zero commands): simulated seconds per
   wall second, with the camera on every tick and off.

Run: .venv/bin/python tests/bench/bench_sim.py [--steps N] [--ticks N]
"""

from __future__ import annotations

import argparse
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from shared import codec  # noqa: E402
from shared.bus import Bus, BusSettings  # noqa: E402
from shared.scenario import DEFAULT_SCENARIO, load_scenario  # noqa: E402
from sim import sensors  # noqa: E402
from sim.camera import render_camera  # noqa: E402
from sim.world import Commands, World  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402


def stats(name: str, seconds: list[float]) -> None:
    ms = np.array(seconds) * 1e3
    print(f"{name:44s} n={len(ms):5d}  median {np.median(ms):7.3f} ms  p99 {np.percentile(ms, 99):7.3f} ms")


def bench_step(steps: int) -> None:
    sc = load_scenario(DEFAULT_SCENARIO)
    world = World.from_scenario(sc)
    laser, laser_rng, cam_rng = sensors.LaserConfig(), np.random.default_rng(1), np.random.default_rng(2)
    rng = np.random.default_rng(0)
    physics, sensing, total = [], [], []
    for k in range(steps):
        u = 0.3 + 0.1 * np.sin(k / 20.0)
        cmd = Commands(wheels=(u, u * 0.9), qd=0.2 * np.sin(k / 15.0 + np.arange(7)), close=bool(k % 100 > 50))
        t0 = time.perf_counter()
        world.step(cmd, 1.0 / sc.rate)
        t1 = time.perf_counter()
        msgs = [sensors.odom_message(world), sensors.joints_message(world), sensors.gripper_message(world),
                sensors.scan_message(world, laser, laser_rng),
                sensors.camera_message(render_camera(sc, world.objects, sensors.camera_pose(world), cam_rng)),
                sensors.truth_state(world)]
        for m in msgs:
            codec.encode(m)
        t2 = time.perf_counter()
        physics.append(t1 - t0)
        sensing.append(t2 - t1)
        total.append(t2 - t0)
        if rng.random() < 0.01:
            world.drain_events()
    print(f"step time, default scenario ({steps} steps, every sensor on)")
    stats("  World.step (physics, gripper, collisions)", physics)
    stats("  sensors + truth + encoding (camera incl.)", sensing)
    stats("  total per tick", total)


def bench_lockstep(endpoint: str, ticks: int, camera_every: int) -> None:
    robot = f"bench{os.getpid()}c{camera_every}"
    env = dict(os.environ, MOBMAN_ROBOT=robot, ZENOH_MODE="client", ZENOH_CONNECT=endpoint)
    clocks: queue.Queue = queue.Queue()
    arrivals: list[float] = []
    with Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="bench") as bus:
        bus.subscribe("clock", lambda _k, m: clocks.put((m["tick"], time.perf_counter())))
        bus.declare_token("alive/bench")
        proc = subprocess.Popen([sys.executable, "-m", "sim", "--max-ticks", str(ticks), "--wait-for", "bench",
                                 "--camera-every", str(camera_every)], cwd=ROOT, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        zero7 = [0.0] * 7
        try:
            while True:
                tick, at = clocks.get(timeout=30)
                arrivals.append(at)
                bus.publish("cmd/wheels", {"u_left": 0.0, "u_right": 0.0}, stamp=tick * 0.05, tick=tick)
                bus.publish("cmd/arm", {"qd": zero7}, stamp=tick * 0.05, tick=tick)
                bus.publish("cmd/gripper", {"close": False}, stamp=tick * 0.05, tick=tick)
                if tick >= ticks:
                    break
        finally:
            proc.wait(30)
    sc = load_scenario(DEFAULT_SCENARIO)
    wall = arrivals[-1] - arrivals[0]
    sim_s = ticks / sc.rate
    periods = np.diff(arrivals)
    label = "camera every tick" if camera_every == 1 else "camera off"
    print(f"lockstep, sim alone, {label}: {ticks} ticks = {sim_s:.1f} sim s in {wall:.2f} wall s "
          f"-> {sim_s / wall:.1f} sim s per wall s")
    stats(f"  tick period ({label})", list(periods))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--ticks", type=int, default=600)
    args = parser.parse_args()
    bench_step(args.steps)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, "-m", "shared.commands.router", "--listen", endpoint], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_port(port)
        bench_lockstep(endpoint, args.ticks, camera_every=1)
        bench_lockstep(endpoint, args.ticks, camera_every=0)
    finally:
        router.send_signal(signal.SIGTERM)
        router.wait(10)


if __name__ == "__main__":
    main()
