"""One-way latency of a 1 KiB message between two processes: the project's bus beside raw zenoh-python.

Run: .venv/bin/python tests/bench/bench_bus_latency.py [--count 2000] [--rate 500]

For each of (router, peer-to-peer) × (mobman bus, raw zenoh) a publisher
process sends ``count`` messages carrying CLOCK_MONOTONIC (shared by all
processes on Linux); this process receives them and prints p50/p99 of the
one-way latency. The mobman bus path includes msgpack encoding, schema
validation on receipt and the stamping; raw zenoh sends the bytes as they are.
"""

from __future__ import annotations

import argparse
import os
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from shared.bus import Bus, BusSettings  # noqa: E402
from shared.commands.bench import raw_zenoh_config  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402

PAYLOAD = 1024
KEY = "telemetry/bench/ping"


def publisher(args) -> None:
    """Child process: wait for the go file, then send the messages."""
    import zenoh

    connect = [args.connect] if args.connect else None
    listen = [args.listen] if args.listen else None
    filler = os.urandom(PAYLOAD - 60)
    if args.kind == "mobman":
        bus = Bus(BusSettings(robot="bench", mode=args.mode, connect=connect or [], listen=listen or []), name="bench-pub").open()
        send = lambda i: bus.publish(KEY, {"t_ns": time.monotonic_ns(), "i": i, "fill": filler}, check=False)
        close = bus.close
    else:
        session = zenoh.open(raw_zenoh_config(args.mode, connect, listen))
        pub = session.declare_publisher(f"mobman/bench/{KEY}", express=True, congestion_control=zenoh.CongestionControl.BLOCK)
        send = lambda i: pub.put(struct.pack("<qi", time.monotonic_ns(), i) + filler + b"\0" * 48)
        close = session.close
    go = Path(args.go)
    while not go.exists():
        time.sleep(0.01)
    period = 1.0 / args.rate
    next_t = time.perf_counter()
    for i in range(args.count):
        send(i)
        next_t += period
        delay = next_t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.5)
    close()


def measure(kind: str, topology: str, count: int, rate: float, tmp: Path) -> np.ndarray:
    import zenoh

    router = None
    port = free_port()
    if topology == "router":
        router = subprocess.Popen([sys.executable, "-m", "shared.commands.router", "--listen", f"tcp/127.0.0.1:{port}"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_port(port)
        pub_args = ["--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"]
        sub_mode, sub_connect, sub_listen = "client", [f"tcp/127.0.0.1:{port}"], []
    else:
        pub_args = ["--mode", "peer", "--listen", f"tcp/127.0.0.1:{port}"]
        sub_mode, sub_connect, sub_listen = "peer", [f"tcp/127.0.0.1:{port}"], []
    go = tmp / f"go-{kind}-{topology}"
    go.unlink(missing_ok=True)
    child = subprocess.Popen([sys.executable, __file__, "--role", "pub", "--kind", kind, "--count", str(count), "--rate", str(rate), "--go", str(go), *pub_args], cwd=ROOT)
    latencies: list[float] = []
    done = threading.Event()

    def record(t_ns: int) -> None:
        latencies.append((time.monotonic_ns() - t_ns) / 1e3)
        if len(latencies) >= count:
            done.set()

    if topology == "peer":
        time.sleep(1.0)  # the publisher must listen before we connect
    if kind == "mobman":
        bus = Bus(BusSettings(robot="bench", mode=sub_mode, connect=sub_connect, listen=sub_listen), name="bench-sub").open()
        bus.subscribe(KEY, lambda k, m: record(m["t_ns"]))
        close = bus.close
    else:
        session = zenoh.open(raw_zenoh_config(sub_mode, sub_connect, sub_listen))
        session.declare_subscriber("mobman/bench/" + KEY, lambda s: record(struct.unpack_from("<q", s.payload.to_bytes())[0]))
        close = session.close
    time.sleep(1.0)
    go.touch()
    done.wait(timeout=count / rate + 20)
    close()
    child.wait(30)
    if router is not None:
        router.terminate()
        router.wait(10)
    return np.array(latencies[50:])  # the first messages include connection warm-up


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--role", default="bench")
    parser.add_argument("--kind", default="mobman")
    parser.add_argument("--mode", default="peer")
    parser.add_argument("--connect")
    parser.add_argument("--listen")
    parser.add_argument("--go")
    parser.add_argument("--count", type=int, default=2000)
    parser.add_argument("--rate", type=float, default=500.0)
    args = parser.parse_args()
    if args.role == "pub":
        publisher(args)
        return
    tmp = Path(os.environ.get("TMPDIR", "/tmp"))
    print(f"one-way latency, {PAYLOAD} B messages, {args.count} per case at {args.rate:.0f} Hz (µs)")
    print(f"{'topology':10s} {'path':8s} {'n':>6s} {'p50':>8s} {'p99':>8s}")
    results = {}
    for topology in ("router", "peer"):
        for kind in ("raw", "mobman"):
            lat = measure(kind, topology, args.count, args.rate, tmp)
            results[(topology, kind)] = lat
            print(f"{topology:10s} {kind:8s} {lat.size:6d} {np.percentile(lat, 50):8.0f} {np.percentile(lat, 99):8.0f}", flush=True)
    for topology in ("router", "peer"):
        raw, ours = results[(topology, "raw")], results[(topology, "mobman")]
        print(f"{topology}: mobman/raw p50 ratio {np.percentile(ours, 50) / np.percentile(raw, 50):.2f}")


if __name__ == "__main__":
    main()
