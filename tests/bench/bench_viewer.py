"""The live Foxglove view's cost to the control loop, the viewer's CPU, and recording sizes.

Run: .venv/bin/python tests/bench/bench_viewer.py [--phase 6] [--cycles 4] [--scenario F]

One lockstep `mobman run` (the two-task scenario by default). While it runs, phases of --phase wall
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
from shared.commands.view import lower_priority  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402
from tests.viewer.foxglove_ws import watch  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


def descendants(pid: int) -> dict[int, str]:
    """Every process under ``pid`` (the run's router, simulator and services): pid -> a short name from its command line."""
    out: dict[int, str] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*/children"):
            for child in task.read_text().split():
                cmd = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
                words = [w.decode() for w in cmd if w]
                name = next((w for w in reversed(words) if not w.startswith("-")), "?")
                if "-m" in words:
                    name = " ".join(words[words.index("-m") + 1:words.index("-m") + 3])
                out[int(child)] = name
                todo.append(int(child))
    return out


def cpu_snapshot(pids: dict[int, str]) -> dict[int, float]:
    snap = {}
    for pid in pids:
        try:
            snap[pid] = cpu_seconds(pid)
        except (FileNotFoundError, ProcessLookupError):
            pass
    return snap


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
    ap.add_argument("--phase", type=float, default=6.0, help="wall seconds per phase")
    ap.add_argument("--cycles", type=int, default=4, help="OFF/ON cycles (fewer when the mission ends first)")
    ap.add_argument("--realtime", action="store_true",
                    help="run in real time (20 Hz) and measure the loop as the delay from each tick's clock to its cmd/wheels")
    ap.add_argument("--no-camera-client", action="store_true",
                    help="the client subscribes to every channel but the camera's image and calibration (then the viewer "
                    "does not take sensor/camera from Zenoh at all)")
    ap.add_argument("--scenario", default=str(ROOT / "shared/scenarios/two-tasks.toml"),
                    help="the mission to run; the longest bundled one by default, so that a quiet machine fits the cycles")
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
                        "--scenario", args.scenario, "--quiet", "--max-wall", "3000"]
                        + (["--realtime"] if args.realtime else []))
    wait_port(port, 60)
    with_fox, without_fox = tmp / "with.mcap", tmp / "without.mcap"
    recs = [start("rec-with", [sys.executable, "-m", "shared.cli", "record", "-o", str(with_fox), f"mobman/{robot}/**",
                               "--connect", endpoint, "--quiet", "--scenario", args.scenario]),
            start("rec-without", [sys.executable, "-m", "shared.cli", "record", "-o", str(without_fox), f"mobman/{robot}/**",
                                  "--connect", endpoint, "--quiet", "--no-foxglove"])]
    ticks: list[tuple[float, int]] = []
    wheels: dict[int, float] = {}  # tick -> arrival of its first cmd/wheels
    lock = threading.Lock()
    phases: list[dict] = []
    try:
        with Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="bench") as bus:
            def on_clock(_k, msg) -> None:
                with lock:
                    ticks.append((time.monotonic(), msg["tick"]))

            def on_wheels(_k, msg) -> None:
                if msg.get("tick") is not None:
                    with lock:
                        wheels.setdefault(msg["tick"], time.monotonic())

            bus.subscribe("clock", on_clock)
            bus.subscribe("cmd/wheels", on_wheels)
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
            # The benchmark's own WebSocket client stands in for a Foxglove on another machine: it must not
            # compete with the control processes either (the viewer lowers its own priority).
            lower_priority(True, 10)  # the viewer's own policy: SCHED_IDLE, else nice 10
            procs = descendants(run.pid)
            for cycle in range(args.cycles):
                if run.poll() is not None:
                    print(f"bench_viewer: the mission ended after {cycle} cycles", flush=True)
                    break
                t0, c0 = time.monotonic(), cpu_snapshot(procs)
                time.sleep(args.phase)
                phases.append({"name": f"OFF {cycle + 1}", "t0": t0, "t1": time.monotonic(), "cpu0": c0, "cpu1": cpu_snapshot(procs)})
                vport = free_port()
                viewer = start(f"viewer-{cycle}", [sys.executable, "-m", "shared.cli", "view", "--connect", endpoint, "--robot", robot,
                                                   "--port", str(vport), "--scenario", args.scenario])
                wait_port(vport, 60)
                marks: list[dict[int, float]] = []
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
                topics = tuple(t for t in fc.TOPICS if not (args.no_camera_client and t.startswith("/camera/")
                                                            and t != "/camera/annotations"))
                got = watch(vport, topics, args.phase, wait_channels=fc.TOPICS, timeout=120,
                            on_subscribed=lambda marks=marks: marks.append(cpu_snapshot(procs)))
                stop_cpu.set()
                sampler.join()
                phases.append({"name": f"ON {cycle + 1}", "t0": got.subscribed_at, "t1": got.ended_at, "client": got,
                               "cpu0": marks[0], "cpu1": cpu_snapshot(procs)})
                phases[-1]["cpu"] = cpu
                os.killpg(viewer.pid, signal.SIGTERM)
                viewer.wait(20)
            with lock:
                seen = list(ticks)
                answered = dict(wheels)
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
    pooled: dict[str, list[float]] = {"OFF": [], "ON": []}
    for ph in phases:
        sel = [(t, k) for t, k in seen if ph["t0"] <= t <= ph["t1"]]
        dts = [t2 - t1 for (t1, k1), (t2, k2) in itertools.pairwise(sel) if k2 == k1 + 1]
        ph["median"] = pct(dts, 50)
        pooled[ph["name"].split()[0]].extend(dts)
        print(f"  {ph['name']:<6} {len(dts):5d} ticks  median {1e3 * pct(dts, 50):7.1f} ms  p99 {1e3 * pct(dts, 99):7.1f} ms  "
              f"({len(dts) / max(ph['t1'] - ph['t0'], 1e-9):.2f} ticks/s)")
    for name, dts in pooled.items():
        print(f"  all {name:<3} {len(dts):5d} ticks  median {1e3 * pct(dts, 50):7.1f} ms  p99 {1e3 * pct(dts, 99):7.1f} ms")
    if args.realtime:
        print("  clock → cmd/wheels of the same tick (the loop's latency; real time: the period is fixed at 50 ms)")
        pooled_lat: dict[str, list[float]] = {"OFF": [], "ON": []}
        for ph in phases:
            lat = [answered[k] - t for t, k in seen if ph["t0"] <= t <= ph["t1"] and k in answered]
            pooled_lat[ph["name"].split()[0]].extend(lat)
            print(f"  {ph['name']:<6} {len(lat):5d} ticks  median {1e3 * pct(lat, 50):7.1f} ms  p99 {1e3 * pct(lat, 99):7.1f} ms")
        for name, lat in pooled_lat.items():
            print(f"  all {name:<3} {len(lat):5d} ticks  median {1e3 * pct(lat, 50):7.1f} ms  p99 {1e3 * pct(lat, 99):7.1f} ms")
        print(f"  latency ON/OFF: median {pct(pooled_lat['ON'], 50) / pct(pooled_lat['OFF'], 50):.3f}, "
              f"p99 {pct(pooled_lat['ON'], 99) / pct(pooled_lat['OFF'], 99):.3f}")
    print("\n   CPU time of the run's processes per tick (load-independent: what the loop itself spends), pooled by phase kind")
    per_tick: dict[str, dict[str, list[float]]] = {"OFF": {}, "ON": {}}
    for ph in phases:
        n = sum(1 for t, _ in seen if ph["t0"] <= t <= ph["t1"])
        kind = ph["name"].split()[0]
        for pid, name in procs.items():
            if pid in ph["cpu0"] and pid in ph["cpu1"] and n:
                per_tick[kind].setdefault(name, []).append((ph["cpu1"][pid] - ph["cpu0"][pid]) / n)
    for name in sorted(per_tick["OFF"]):
        off, on = per_tick["OFF"][name], per_tick["ON"].get(name, [])
        print(f"  {name:<36} OFF {1e3 * pct(off, 50):6.2f} ms/tick  ON {1e3 * pct(on, 50):6.2f} ms/tick  "
              f"ratio {pct(on, 50) / max(pct(off, 50), 1e-9):.3f}")
    ratios = [on["median"] / off["median"] for off, on in itertools.pairwise(phases)
              if off["name"].startswith("OFF") and on["name"].startswith("ON")]
    if ratios:
        print(f"  ON/OFF median ratio per cycle: {' '.join(f'{r:.3f}' for r in ratios)}; "
              f"median of ratios {float(np.median(ratios)):.3f}; p99 ratio (pooled) "
              f"{pct(pooled['ON'], 99) / pct(pooled['OFF'], 99):.3f}")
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
