"""``mobman bench [--quick] [--out bench.json]``: how fast each stage of the system is on this machine.

One table, each stage with p50 / p99 and its ratio to a floor measured in the same run:

* bus hop: a 1 KiB message through the project's bus (msgpack, schema check) beside raw
  zenoh-python, half a ping-pong round trip to an echo process, peer to peer on loopback;
* simulator tick with every sensor on beside sensors off (``sim/bench.py``);
* localization update beside odometry prediction alone, perception per frame beside the HSV
  threshold, the platform tick, the arm tick beside pink's IK step (when ``pin-pink`` is installed),
  the IK QP beside one Cholesky solve (each ``services/<name>/bench.py``);
* without ``--quick``: the whole default mission in lockstep (``mobman run``), its clock seen from
  outside: simulated seconds per wall second of ticking, and the run's wall time.

Each stage runs as its own process (``python -m <module> --quick``), one after another, so
``shared/`` imports no service and a stage's imports do not weigh on the next. ``bench.json``
holds the rows, the machine's load and the command line.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from shared.benchmark import Row, missing, parse_rows, row

ROOT = Path(__file__).resolve().parents[2]
# (label, module): each prints its rows (shared.benchmark.stage_main)
STAGES = (
    ("simulator", "sim.bench"),
    ("localization", "services.localization.bench"),
    ("perception", "services.perception.bench"),
    ("platform control", "services.platform_control.bench"),
    ("arm control", "services.arm_control.bench"),
)
STAGE_TIMEOUT_S = 300.0
PING_KEY = "telemetry/bench/ping"
PONG_KEY = "telemetry/bench/pong"
PAYLOAD_BYTES = 1024


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _progress(text: str) -> None:
    print(f"mobman bench: {text}", file=sys.stderr, flush=True)


# --- bus hop -------------------------------------------------------------------------------------
def raw_zenoh_config(mode: str, connect=None, listen=None):
    """A plain zenoh-python config (no mobman Bus): the floor the bus hop is compared with."""
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(listen))
    return c


def echo(connect: str, robot: str) -> int:
    """The echo process: every ping (raw and through the bus) goes back as a pong, from the main
    thread (callbacks only queue). Ends on a raw ping of zero bytes."""
    import zenoh

    from shared.bus import Bus, BusSettings

    inbox: queue.Queue = queue.Queue()
    prefix = f"mobman/{robot}"
    with zenoh.open(raw_zenoh_config("peer", [connect], [])) as session, \
            Bus(BusSettings(robot=robot, mode="peer", connect=[connect]), name="bench-echo") as bus:
        pong = session.declare_publisher(f"{prefix}/raw/pong", express=True,
                                         congestion_control=zenoh.CongestionControl.BLOCK)
        session.declare_subscriber(f"{prefix}/raw/ping", lambda s: inbox.put(("raw", s.payload.to_bytes())))
        bus.subscribe(PING_KEY, lambda _k, m: inbox.put(("bus", m)))
        while True:
            kind, msg = inbox.get(timeout=120)
            if kind == "raw":
                if not msg:
                    return 0
                pong.put(msg)
            else:
                bus.publish(PONG_KEY, {"i": msg["i"], "fill": msg["fill"]})


def bus_rows(quick: bool) -> list[Row]:
    """Half the round trip of a 1 KiB ping-pong, raw zenoh-python (the floor) and the mobman bus."""
    import zenoh

    from shared.bus import Bus, BusSettings

    n = 300 if quick else 2000
    robot = f"bench{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    got: queue.Queue = queue.Queue()
    prefix = f"mobman/{robot}"
    with zenoh.open(raw_zenoh_config("peer", [], [endpoint])) as session, \
            Bus(BusSettings(robot=robot, mode="peer", connect=[endpoint]), name="bench") as bus:
        session.declare_subscriber(f"{prefix}/raw/pong", lambda s: got.put(s.payload.to_bytes()))
        bus.subscribe(PONG_KEY, lambda _k, m: got.put(m))
        ping = session.declare_publisher(f"{prefix}/raw/ping", express=True,
                                         congestion_control=zenoh.CongestionControl.BLOCK)
        child = subprocess.Popen([sys.executable, "-m", "shared.commands.bench", "--echo", endpoint, "--robot", robot],
                                 cwd=ROOT, stdout=subprocess.DEVNULL)
        try:
            fill = os.urandom(PAYLOAD_BYTES - 64)

            def raw(i: int) -> None:
                ping.put(i.to_bytes(4, "little") + fill)
                got.get(timeout=5)

            def through_bus(i: int) -> None:
                bus.publish(PING_KEY, {"i": i, "fill": fill})
                got.get(timeout=5)

            for attempt in range(100):  # until the echo process is up and matched
                try:
                    raw(0)
                    through_bus(0)
                    break
                except queue.Empty:
                    if attempt == 99 or child.poll() is not None:
                        return [missing("bus hop, raw zenoh", "the echo process did not answer")]
            out = {}
            for name, fn in (("raw", raw), ("bus", through_bus)):
                seconds = []
                for i in range(n):
                    t0 = time.perf_counter()
                    fn(i)
                    seconds.append((time.perf_counter() - t0) / 2.0)
                out[name] = seconds[20:]
            ping.put(b"")
        finally:
            try:
                child.wait(10)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
    return [
        row("bus hop, mobman bus (1 KiB)", out["bus"], floor="bus hop, raw zenoh (1 KiB)",
            note="half a ping-pong round trip, peer to peer; msgpack + schema check"),
        row("bus hop, raw zenoh (1 KiB)", out["raw"], note="half a ping-pong round trip, peer to peer"),
    ]


# --- the whole mission ---------------------------------------------------------------------------
def mission_rows(listen: str, out: Path) -> tuple[list[Row], dict]:
    """The default mission through ``mobman run`` in lockstep, its clock watched from outside."""
    import zenoh

    from shared.bus import Bus, BusSettings

    clocks: list[tuple[int, float]] = []
    robot = f"benchrun{os.getpid()}"
    env = dict(os.environ, MOBMAN_ROBOT=robot)
    proc = subprocess.Popen([sys.executable, "-m", "shared.cli", "run", "--quiet", "--listen", listen, "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    bus = Bus(BusSettings(robot=robot, mode="client", connect=[listen]), name="bench-mission")
    opened = False
    try:
        for _ in range(600):  # the run's router takes a moment to start
            if proc.poll() is not None:
                break
            try:
                bus.open()
                opened = True
                break
            except zenoh.ZError:
                time.sleep(0.2)
        if opened:
            bus.subscribe("clock", lambda _k, m: clocks.append((int(m["tick"]), time.perf_counter())))
        text, _ = proc.communicate(timeout=1800)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if opened:
            bus.close()
    try:
        metrics = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return [missing("mission, lockstep", f"no metrics.json (mobman run said: {text.strip()[-200:]})")], {}
    info = {k: metrics.get(k) for k in ("success", "ended_by", "sim_time_s", "wall_time_s")}
    rows = []
    if len(clocks) > 10:
        (k0, t0), (k1, t1) = clocks[0], clocks[-1]
        periods = np.diff([t for _, t in clocks])
        ticks = k1 - k0
        dt = float(metrics.get("sim_time_s", 0.0)) / max(k1, 1)
        info["realtime_factor"] = ticks * dt / (t1 - t0) if t1 > t0 else None
        rows.append(row("mission tick period, lockstep", list(periods),
                        note=f"default scenario; {info['realtime_factor']:.1f}x real time while ticking; "
                             f"sim {info['sim_time_s']} s in {info['wall_time_s']} s wall with start-up; "
                             f"{'SUCCESS' if info['success'] else 'FAILED'}"))
    else:
        rows.append(missing("mission tick period, lockstep", f"saw {len(clocks)} clock ticks; ended_by {info['ended_by']}"))
    return rows, info


# --- the table -----------------------------------------------------------------------------------
def _us(value: float | None) -> str:
    if value is None:
        return "—"
    return f"{value / 1000:.2f} ms" if value >= 1000 else f"{value:.1f} µs"


def table(rows: list[Row]) -> str:
    by_stage = {r.stage: r for r in rows}
    width = max(len(r.stage) for r in rows)
    lines = [f"{'stage':{width}s}  {'p50':>10s}  {'p99':>10s}  {'n':>5s}  {'×floor':>7s}  floor / note",
             "-" * (width + 60)]
    for r in rows:
        floor = by_stage.get(r.floor)
        ratio = ""
        if floor is not None and floor.p50_us and r.p50_us is not None:
            ratio = f"{r.p50_us / floor.p50_us:.1f}"
        tail = "; ".join(x for x in ((f"vs {r.floor}" if r.floor else ""), r.note) if x)
        lines.append(f"{r.stage:{width}s}  {_us(r.p50_us):>10s}  {_us(r.p99_us):>10s}  {r.n:>5d}  {ratio:>7s}  {tail}")
    return "\n".join(lines)


def run_stage(module: str, quick: bool) -> list[Row]:
    cmd = [sys.executable, "-m", module] + (["--quick"] if quick else [])
    try:
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=STAGE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return [missing(module, f"timed out after {STAGE_TIMEOUT_S:.0f} s")]
    rows = parse_rows(done.stdout)
    if done.returncode != 0 or not rows:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return rows + [missing(module, f"failed (exit {done.returncode}): {last}")]
    return rows


def run_bench(args: argparse.Namespace) -> int:
    started = time.monotonic()
    steps = [("bus hop", None)] + list(STAGES) + ([] if args.quick else [("mission", None)])
    rows: list[Row] = []
    mission: dict = {}
    for i, (label, module) in enumerate(steps, 1):
        _progress(f"[{i}/{len(steps)}] {label} ({time.monotonic() - started:.0f} s so far)")
        if label == "bus hop":
            rows += bus_rows(args.quick)
        elif label == "mission":
            listen = args.listen or f"tcp/127.0.0.1:{_free_port()}"
            with tempfile.TemporaryDirectory(prefix="mobman-bench-") as tmp:
                found, mission = mission_rows(listen, Path(tmp) / "run")
            rows += found
        else:
            assert module is not None
            rows += run_stage(module, args.quick)
    elapsed = time.monotonic() - started
    print(f"mobman bench{' --quick' if args.quick else ''}: {elapsed:.0f} s, load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} CPUs")
    print(table(rows))
    result = {"quick": bool(args.quick), "elapsed_s": round(elapsed, 1), "load_average": os.getloadavg(),
              "cpus": os.cpu_count(), "python": sys.version.split()[0], "mission": mission,
              "rows": [r._asdict() for r in rows]}
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"mobman bench: wrote {args.out}")
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="fewer samples and no mission (about 30 s)")
    p.add_argument("--out", default="bench.json", help="where to write the figures (default bench.json)")
    p.add_argument("--listen", help="router endpoint of the mission run (default: a free loopback port)")


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmark every stage on this machine: one table and bench.json")
    add_arguments(p)
    p.set_defaults(func=run_bench)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m shared.commands.bench")
    add_arguments(parser)
    parser.add_argument("--echo", help=argparse.SUPPRESS)  # the ping-pong partner (bus_rows)
    parser.add_argument("--robot", help=argparse.SUPPRESS)
    ns = parser.parse_args()
    raise SystemExit(echo(ns.echo, ns.robot) if ns.echo else run_bench(ns))
