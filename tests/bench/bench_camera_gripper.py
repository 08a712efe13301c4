"""Camera and gripper bridge figures against their emulators.

Run: .venv/bin/python tests/bench/bench_camera_gripper.py [--seconds 8] [--only camera|gripper]

* camera, 320x240 and 640x480: the emulator (this process) writes a live image sequence at
  30 fps, each image stamped with its index in its first pixels; ``python -m services.camera``
  (own process, over a real router) reads it with VideoCapture and publishes sensor/camera;
  this process receives it. Frames/s received; latency = receipt here - the moment the
  emulator's file was complete (file -> VideoCapture -> undistort -> msgpack -> Zenoh -> here).
* gripper: the PG70 bridge's device loop against the emulator on python-can's virtual bus
  (one process); 40 alternating close/open commands: command round trip (MOVE_GRIP or MOVE_POS
  sent -> its OK) and the GET_STATE round trip of the 20 Hz poll.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.bench.bench_bridges import Stack, wait_for  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402


class SlowStack(Stack):
    """bench_bridges' Stack, waiting up to 120 s for the router (a loaded machine starts it slowly)."""

    def __init__(self) -> None:
        import os
        import subprocess

        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.robot = f"bench{os.getpid()}"
        self.procs = [subprocess.Popen([sys.executable, "-m", "shared.commands.router", "--listen", self.endpoint],
                                       cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        wait_port(self.port, 120.0)


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values), q))


def bench_camera(width: int, height: int, seconds: float) -> None:
    from services.camera.emulator import (
        CameraEmulator,
        MovingMarker,
        read_stamped_index,
    )

    source = MovingMarker(width, height, frames=10)
    with tempfile.TemporaryDirectory() as tmp:
        emu = CameraEmulator(Path(tmp), source, fps=30.0, stamp_index=True)
        emu.prime()
        stack = SlowStack()
        got: list[tuple[int, float]] = []
        lock = threading.Lock()

        def on_frame(_key, msg):
            now = time.time()
            index = read_stamped_index(msg["image"])
            with lock:
                got.append((index, now))

        try:
            with stack.bus() as bus, emu:
                bus.subscribe("sensor/camera", on_frame)
                stack.launch("services.camera", "--source", emu.pattern, "--size", f"{width}x{height}", "--fps", "30")
                wait_for(lambda: len(got) > 5, 120, "first frames")
                with lock:
                    got.clear()
                time.sleep(seconds)
                with lock:
                    frames = list(got)
                written = dict(emu.written_at)
        finally:
            stack.close()
    lat = [(t - written[i]) * 1e3 for i, t in frames if i in written]
    rate = len(frames) / seconds
    print(f"camera {width}x{height}: {rate:5.1f} frames/s received (emulator 30 fps), "
          f"latency median {pct(lat, 50):.1f} ms, p99 {pct(lat, 99):.1f} ms ({len(lat)} frames)", flush=True)


def bench_gripper(cycles: int = 40) -> None:
    from services.schunk_pg70.bridge import Pg70Bridge, Pg70Settings
    from services.schunk_pg70.emulator import Pg70Emulator, VirtualTransport

    channel = f"bench-{uuid.uuid4().hex[:8]}"
    emu = Pg70Emulator(VirtualTransport(channel), object_width_mm=66.0)  # 2 mm of travel: many commands
    states: list[dict] = []
    bridge = Pg70Bridge(Pg70Settings(interface="virtual", channel=channel, poll_rate=20.0), states.append)
    stop = threading.Event()
    thread = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    with emu:
        thread.start()
        wait_for(lambda: bridge.state is not None and bridge.state.referenced and not bridge.state.moving, 20, "referenced")
        for i in range(cycles):
            close = i % 2 == 0
            bridge.set_command(close)
            wait_for(lambda close=close: (states[-1]["holding"] is not None) if close else (states[-1]["opening"] > 0.0675
                                                                              and not bridge.state.moving), 10, "motion")
        stop.set()
        thread.join(5)
    cmd = np.array(bridge.command_rtt) * 1e3
    rtt = np.array(bridge.rtt) * 1e3
    print(f"gripper command round trip (MOVE -> OK, virtual CAN): median {np.median(cmd):.2f} ms, "
          f"p99 {pct(cmd, 99):.2f} ms ({len(cmd)} commands); GET_STATE round trip median {np.median(rtt):.2f} ms, "
          f"p99 {pct(rtt, 99):.2f} ms ({len(rtt)} polls)", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--only", choices=("camera", "gripper"))
    args = parser.parse_args()
    if args.only in (None, "camera"):
        bench_camera(320, 240, args.seconds)
        bench_camera(640, 480, args.seconds)
    if args.only in (None, "gripper"):
        bench_gripper()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
