"""The live Foxglove view's cost to the control loop, the viewer's CPU, and recording sizes.

Run: .venv/bin/python tests/bench/bench_viewer.py [--phase 20] [--cycles 2] [--port-base 0]

One lockstep `mobman run` of the paper scenario. While it runs, phases of --phase wall
seconds alternate: OFF (no viewer) and ON (`mobman view` plus a Foxglove WebSocket
client subscribed to every channel, camera included, so the viewer converts everything).
Per phase:

* the control loop's period: in lockstep one tick is the whole loop (simulator →
  services → commands → simulator), so the wall time between consecutive `clock`
  ticks, seen by an independent subscriber, is the loop period; median and p99;
* ON: the viewer's CPU over each 1 s interval from /proc/<pid>/stat (% of one core),
  and the channels and rates the client received.

Two `mobman record` processes record the whole run (every key, camera included), one
with and one without (--no-foxglove) the Foxglove channels: bytes per simulated minute,
by channel group.
"""

from __future__ import annotations

import argparse
import itertools
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgpack
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from mcap.reader import make_reader  # noqa: E402

from shared import foxglove_convert as fc  # noqa: E402
from shared.bus import Bus, BusSettings  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402
from tests.viewer.foxglove_ws import watch  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


def env() -> dict:
    e = dict(os.environ, PYTHONUNBUFFERED="1")
    for var in ("MOBMAN_ROBOT", "ZENOH_MODE", "ZENOH_CONNECT", "ZENOH_CONFIG", "ZENOH_LISTEN"):
        e.pop(var, None)
    return e


def sizes(path: Path) -> tuple[dict[str, int], float]:
    """Payload bytes by group (msgpack camera, msgpack other, Foxglove image, Foxglove other) and simulated seconds covered."""
    groups = {"msgpack sensor/camera": 0, "msgpack other keys": 0, "foxglove /camera/image": 0, "foxglove other channels": 0}
    stamps = []
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            n = len(message.data)
            if channel.message_encoding == "msgpack":
                groups["msgpack sensor/camera" if channel.topic.endswith("/sensor/camera") else "msgpack other keys"] += n
                if channel.topic.endswith("/clock"):
                    stamps.append(msgpack.unpackb(message.data)["stamp"])
            else:
                groups["foxglove /camera/image" if channel.topic == "/camera/image" else "foxglove other channels"] += n
    return groups, (max(stamps) - min(stamps)) if len(stamps) > 1 else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--phase", type=float, default=20.0, help="wall seconds per phase")
    ap.add_argument("--cycles", type=int, default=2, help="OFF/ON cycles")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-viewer-"))
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    robot = f"b{port}"
    e = env()
    logs = []

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        log = open(tmp / f"{name}.log", "wb")  # noqa: SIM115 -- closed at the end, after the child exits
        logs.append(log)
        return subprocess.Popen(argv, cwd=ROOT, env=e, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    run = start("run", [sys.executable, "-m", "shared.cli", "run", "--listen", endpoint, "--robot", robot, "--out", str(tmp / "out"),
                        "--quiet", "--max-wall", "3000"])
    wait_port(port, 60)
    with_fox, without_fox = tmp / "with.mcap", tmp / "without.mcap"
    recs = [start("rec-with", [sys.executable, "-m", "shared.cli", "record", "-o", str(with_fox), f"mobman/{robot}/**",
                               "--connect", endpoint, "--quiet", "--scenario", str(ROOT / "shared/scenarios/paper.toml")]),
            start("rec-without", [sys.executable, "-m", "shared.cli", "record", "-o", str(without_fox), f"mobman/{robot}/**",
                                  "--connect", endpoint, "--quiet", "--no-foxglove"])]
    ticks: list[tuple[float, int]] = []
    lock = threading.Lock()
    phases: list[dict] = []
    try:
        with Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="bench") as bus:
            def on_clock(_k, msg) -> None:
                with lock:
                    ticks.append((time.monotonic(), msg["tick"]))

            bus.subscribe("clock", on_clock)
            deadline = time.monotonic() + 600
            while len(ticks) < 40 and time.monotonic() < deadline:
                if run.poll() is not None:  # e.g. the controllers were not alive within mobman run's start-up limit
                    print(f"bench_viewer: the run ended before its first ticks (exit {run.returncode}; {tmp / 'run.log'})")
                    return 1
                time.sleep(0.2)
            if len(ticks) < 40:
                print("bench_viewer: no ticks after 600 s")
                return 1
            print(f"bench_viewer: run up ({len(ticks)} ticks); phases of {args.phase:.0f} s, {args.cycles} OFF/ON cycles; load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
            for cycle in range(args.cycles):
                t0 = time.monotonic()
                time.sleep(args.phase)
                phases.append({"name": f"OFF {cycle + 1}", "t0": t0, "t1": time.monotonic()})
                vport = free_port()
                viewer = start(f"viewer-{cycle}", [sys.executable, "-m", "shared.cli", "view", "--connect", endpoint, "--robot", robot,
                                                   "--port", str(vport), "--scenario", str(ROOT / "shared/scenarios/paper.toml")])
                wait_port(vport, 60)
                cpu: list[float] = []
                stop_cpu = threading.Event()

                def sample_cpu(pid: int = viewer.pid, cpu: list = cpu, stop_cpu: threading.Event = stop_cpu) -> None:
                    last, lt = cpu_seconds(pid), time.monotonic()
                    while not stop_cpu.wait(1.0):
                        now, nt = cpu_seconds(pid), time.monotonic()
                        cpu.append(100.0 * (now - last) / (nt - lt))
                        last, lt = now, nt

                sampler = threading.Thread(target=sample_cpu, daemon=True)
                sampler.start()  # from the viewer's start: its CPU with a client subscribed to everything
                got = watch(vport, fc.TOPICS, args.phase, wait_channels=fc.TOPICS, timeout=120)
                stop_cpu.set()
                sampler.join()
                phases.append({"name": f"ON {cycle + 1}", "t0": got.subscribed_at, "t1": got.ended_at, "client": got})
                phases[-1]["cpu"] = cpu
                os.killpg(viewer.pid, signal.SIGTERM)
                viewer.wait(20)
            with lock:
                seen = list(ticks)
    finally:
        for r in recs:
            if r.poll() is None:
                os.killpg(r.pid, signal.SIGINT)
        for r in recs:
            r.wait(120)
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGTERM)
            run.wait(60)
        for log in logs:
            log.close()

    print("\n1. control-loop period (lockstep: wall time between consecutive clock ticks), per phase")
    for ph in phases:
        sel = [(t, k) for t, k in seen if ph["t0"] <= t <= ph["t1"]]
        dts = [t2 - t1 for (t1, k1), (t2, k2) in itertools.pairwise(sel) if k2 == k1 + 1]
        print(f"  {ph['name']:<6} {len(dts):5d} ticks  median {1e3 * pct(dts, 50):7.1f} ms  p99 {1e3 * pct(dts, 99):7.1f} ms  "
              f"({len(dts) / max(ph['t1'] - ph['t0'], 1e-9):.2f} ticks/s)")
    print("\n2. the viewer (ON phases)")
    for ph in phases:
        if "client" not in ph:
            continue
        c = ph["client"]
        print(f"  {ph['name']}: CPU median {pct(ph['cpu'], 50):.1f} %  p99 {pct(ph['cpu'], 99):.1f} % of one core "
              f"({len(ph['cpu'])} x 1 s); client ({c.subprotocol}) saw {len(c.channels)} channels")
        for topic in fc.TOPICS:
            msgs = c.messages.get(topic, [])
            size = np.mean([len(p) for _, _, p in msgs]) if msgs else 0
            print(f"    {topic:<22} {len(msgs):5d} msgs  {c.rate(topic):6.2f} Hz  {size:9.0f} B mean")
    print("\n3. recording size per simulated minute (every key, camera included)")
    for label, path in (("with Foxglove channels", with_fox), ("msgpack only (--no-foxglove)", without_fox)):
        groups, sim_s = sizes(path)
        file_mb = path.stat().st_size / 1e6
        print(f"  {label}: file {file_mb:.1f} MB over {sim_s:.1f} simulated s = {file_mb * 60 / sim_s:.1f} MB per simulated minute")
        for g, n in groups.items():
            if n:
                print(f"    {g:<26} {n / 1e6 * 60 / sim_s:8.2f} MB/sim-min")
    print(f"\n(logs and files in {tmp}; load average at the end {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
