"""Recorder throughput (no loss) and the CPU cost of `mobman monitor` / `mobman record` on a full-system load.

Run: .venv/bin/python tests/bench/bench_recorder.py [--trials 5] [--seconds 10] [--load-scale 1]

1. writer: QueuedRecorder → MCAP file in-process, a message mix like the
   system's (odometry-sized, scan-sized, camera-sized payloads), as fast as a
   producer thread can enqueue; messages/s and MB/s per trial (median, p99),
   every message read back. Also the per-message RecordingWriter.write time.
2. zenoh: a router, publisher processes bursting through the project's bus
   (BLOCK congestion control), `mobman record` in its own process; recorded
   messages/s and MB/s, and the loss (must be 0).
3. cpu: a router and publishers emulating the full key space at the paper's
   20 Hz (times --load-scale): 14 control keys, a 361-beam scan, a 320x240
   camera, 5 telemetry keys, 7 health keys at 1 Hz. `mobman monitor` (live
   view, refreshing every second) and `mobman record` run on it; their CPU
   over each 1 s interval from /proc/<pid>/stat (median, p99, in % of one core).
"""

from __future__ import annotations

import argparse
import json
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

from shared.recording import QueuedRecorder, RecordingWriter, read_recording  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")
# (key suffix, payload bytes, share of messages) — roughly one tick of the system
MIX = [("sensor/odom", 150, 8), ("sensor/scan", 3000, 1), ("state/pose", 250, 4), ("sensor/camera", 230_500, 1)]


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q))


def report(name: str, values, unit: str) -> None:
    print(f"  {name:<38} median {pct(values, 50):10.2f} {unit:<6} p99 {pct(values, 99):10.2f} {unit}")


# --- 1. writer ------------------------------------------------------------------------
def bench_writer(trials: int, tmp: Path) -> None:
    print("1. QueuedRecorder -> MCAP, in-process (message mix of odom/scan/pose/camera sizes)")
    payloads = []
    for key, size, share in MIX:
        payloads += [(f"mobman/bench/{key}", msgpack.packb({"stamp": 1.0, "seq": 0, "pad": bytes(size)}))] * share
    n = 20_000
    rates, mbps = [], []
    for trial in range(trials):
        path = tmp / f"writer-{trial}.mcap"
        rec = QueuedRecorder(RecordingWriter(path))
        t0 = time.perf_counter()
        total = 0
        for i in range(n):
            key, data = payloads[i % len(payloads)]
            rec.enqueue(key, data, time.time_ns(), None)
            total += len(data)
        stats = rec.close()
        dt = time.perf_counter() - t0
        assert stats.written == n and stats.dropped == 0, stats
        assert len(read_recording(path).messages) == n
        rates.append(n / dt)
        mbps.append(total / dt / 1e6)
        path.unlink()
    report("throughput (enqueue to closed file)", rates, "msg/s")
    report("throughput", mbps, "MB/s")
    # Per-message cost of the file writer itself, small and camera-sized payloads.
    for label, size in (("write() of a 150 B message", 150), ("write() of a 230 kB camera frame", 230_500)):
        data = msgpack.packb({"stamp": 1.0, "pad": bytes(size)})
        times = []
        with RecordingWriter(tmp / "w.mcap") as w:
            for _ in range(2000 if size < 10_000 else 300):
                t0 = time.perf_counter()
                w.write("mobman/bench/x", data, time.time_ns())
                times.append((time.perf_counter() - t0) * 1e6)
        report(label, times, "us")


# --- helpers for the process benchmarks ------------------------------------------------
def cli_env(**extra) -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for var in ("MOBMAN_ROBOT", "ZENOH_MODE", "ZENOH_CONNECT", "ZENOH_CONFIG", "ZENOH_LISTEN"):
        env.pop(var, None)
    env.update(extra)
    return env


def start(argv, env, log: Path) -> subprocess.Popen:
    return subprocess.Popen(argv, cwd=ROOT, env=env, stdout=open(log, "wb"), stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout=30.0) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise TimeoutError(what)


class Router:
    def __init__(self, tmp: Path):
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = start([sys.executable, "-m", "shared.commands.router", "--listen", self.endpoint], cli_env(), tmp / "router.log")
        wait_port(self.port)

    def publisher(self, robot: str, name: str, keys: list[str], tmp: Path, burst: int = 0) -> subprocess.Popen:
        argv = [sys.executable, "-m", "tests.monitoring.rate_publisher", "--name", name, "--log", str(tmp / f"{name}.json")]
        argv += [a for k in keys for a in ("--key", k)]
        if burst:
            argv += ["--burst", str(burst)]
        env = cli_env(MOBMAN_ROBOT=robot, ZENOH_MODE="client", ZENOH_CONNECT=self.endpoint)
        return start(argv, env, tmp / f"{name}.log")

    def close(self):
        stop(self.proc, signal.SIGTERM)


# --- 2. zenoh end to end ---------------------------------------------------------------
def bench_zenoh(tmp: Path) -> None:
    print("2. mobman record over a router: burst publishers (BLOCK congestion control), recorder in its own process")
    router = Router(tmp)
    try:
        for label, keys, burst in (("odometry (150 B)", ["sensor/odom:0"], 20_000), ("camera (230 kB)", ["sensor/camera:0"], 400)):
            robot = f"bench{free_port()}"
            out = tmp / "burst.mcap"
            rec = start([sys.executable, "-m", "shared.cli", "record", "-o", str(out), f"mobman/{robot}/sensor/**", "--connect", router.endpoint],
                        cli_env(), tmp / "record.log")
            wait_for(lambda: "recording" in (tmp / "record.log").read_text(), 30, "recorder start")
            time.sleep(0.5)
            pub = router.publisher(robot, "burst", keys, tmp, burst=burst)
            wait_for(lambda: (tmp / "burst.log").exists(), 10, "publisher start")
            # The publisher idles after its burst; the recorder's file size stops growing when it is through.
            last, still = -1, 0
            while still < 6:
                time.sleep(0.5)
                size = out.stat().st_size if out.exists() else 0
                still = still + 1 if size == last and size > 0 else 0
                last = size
            stop(pub, signal.SIGTERM)
            stop(rec)
            contents = read_recording(out)
            msgs = [m for m in contents.messages if m.key.startswith(f"mobman/{robot}/sensor/")]
            span = (msgs[-1].log_time_ns - msgs[0].log_time_ns) / 1e9
            size = sum(len(m.data) for m in msgs)
            seqs = [msgpack.unpackb(m.data)["seq"] for m in msgs]
            lost = burst - len(set(seqs))
            print(f"  {label:<18} {len(msgs)} of {burst} recorded (lost {lost}, in order: {seqs == sorted(seqs)}), "
                  f"{len(msgs) / span:,.0f} msg/s, {size / span / 1e6:.1f} MB/s (publisher-limited)")
            out.unlink()
    finally:
        router.close()


# --- 3. CPU of monitor and recorder on a full-system load --------------------------------
# (name, payload bytes) of the control keys of docs/messages.md, one message each per tick
CONTROL_KEYS = [("clock", 60), ("odom", 150), ("joints", 200), ("gripper", 60), ("pose", 250), ("marker", 120),
                ("weights", 200), ("plan", 300), ("wheels", 60), ("arm", 120), ("gripper_cmd", 50), ("truth", 300),
                ("events", 50), ("scan", 3000)]


def full_system_keys(scale: float) -> list[list[str]]:
    """Publisher key lists (two processes) for the full key space at 20 Hz x scale.

    Schema keys would need valid messages; the load only needs their rates and
    sizes, so they go out as telemetry/load/<name> — except the camera, sent as a real frame.
    """
    hz = 20.0 * scale
    a = [f"telemetry/load/{name}:{hz:g}:{size}" for name, size in CONTROL_KEYS]
    b = [f"sensor/camera:{hz:g}"] + [f"telemetry/load/t{i}:{hz:g}:400" for i in range(5)]
    b += [f"telemetry/load/health{i}:1:400" for i in range(7)]
    return [a, b]


def sample_cpu(pids: dict[str, int], seconds: int) -> dict[str, list[float]]:
    last = {n: cpu_seconds(p) for n, p in pids.items()}
    t_last = time.monotonic()
    out: dict[str, list[float]] = {n: [] for n in pids}
    for _ in range(seconds):
        time.sleep(1.0)
        now = time.monotonic()
        for n, p in pids.items():
            c = cpu_seconds(p)
            out[n].append(100.0 * (c - last[n]) / (now - t_last))
            last[n] = c
        t_last = now
    return out


def bench_cpu(tmp: Path, seconds: int, scale: float) -> None:
    keys = full_system_keys(scale)
    n_keys = sum(len(k) for k in keys)
    print(f"3. CPU on a full-system load: {n_keys} keys at {20 * scale:g} Hz (health at 1 Hz), camera 230 kB at {20 * scale:g} Hz")
    router = Router(tmp)
    robot = f"load{free_port()}"
    pubs = [router.publisher(robot, f"load{i}", k, tmp) for i, k in enumerate(keys)]
    try:
        time.sleep(3.0)
        mon = start([sys.executable, "-m", "shared.cli", "monitor", "--connect", router.endpoint], cli_env(), tmp / "monitor.log")
        out = tmp / "load.mcap"
        rec = start([sys.executable, "-m", "shared.cli", "record", "-o", str(out), f"mobman/{robot}/**", "--connect", router.endpoint],
                    cli_env(), tmp / "record-load.log")
        time.sleep(3.0)  # past start-up (imports, session)
        cpu = sample_cpu({"monitor": mon.pid, "record": rec.pid}, seconds)
        # One --once --json snapshot: what the monitor measured on the same load.
        snap = json.loads(subprocess.run([sys.executable, "-m", "shared.cli", "monitor", f"mobman/{robot}/**", "--once", "--json", "--duration", "3",
                                          "--connect", router.endpoint], cwd=ROOT, env=cli_env(), capture_output=True, text=True, timeout=60).stdout)
        stop(mon)
        stop(rec)
        report("mobman monitor (live view) CPU", cpu["monitor"], "%")
        report("mobman record CPU", cpu["record"], "%")
        rates = {k.split("/", 2)[2]: v["rate_hz"] for k, v in snap["keys"].items()}
        total_rate = sum(rates.values())
        bw = sum(v["bandwidth_Bps"] for v in snap["keys"].values())
        print(f"  monitor --once saw {len(rates)} keys, {total_rate:.0f} msg/s, {bw / 1e6:.2f} MB/s; "
              f"its own CPU over the 3 s snapshot {snap['monitor']['cpu_percent']:.1f} %")
        contents = read_recording(out)
        print(f"  record: {len(contents.messages)} messages, file complete: {contents.complete}, {out.stat().st_size / 1e6:.1f} MB")
    finally:
        for p in pubs:
            stop(p, signal.SIGTERM)
        router.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--seconds", type=int, default=10, help="CPU sampling duration (s)")
    p.add_argument("--load-scale", type=float, default=1.0, help="multiply the 20 Hz system rate (lockstep runs faster than real time)")
    p.add_argument("--only", choices=("writer", "zenoh", "cpu"), default=None)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if args.only in (None, "writer"):
            bench_writer(args.trials, tmp)
        if args.only in (None, "zenoh"):
            bench_zenoh(tmp)
        if args.only in (None, "cpu"):
            bench_cpu(tmp, args.seconds, args.load_scale)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
