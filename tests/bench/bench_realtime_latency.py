"""Real time: from a tick's clock to the commands stamped with it, seen from outside, per trigger.

Run: .venv/bin/python tests/bench/bench_realtime_latency.py [--seconds 15] [--cycles 2]

Alternates `mobman run --realtime` of the default scenario with the services' real-time trigger
``clock`` (step when the tick's inputs are in; the default) and ``timer`` (a free-running timer per
service, the behaviour before issue 21), ``--cycles`` times each, and measures from a Zenoh client
of the run's router, for every tick k of ``--seconds`` wall seconds after the first 40 ticks:

* clock(k) -> the first ``state/pose`` of tick k (localization), ``coord/plan`` of tick k
  (coordinator), ``cmd/wheels`` of tick k (platform_control) and ``cmd/arm`` of tick k;
In ``timer`` mode a service stamps its outputs with the last clock it saw, whatever inputs it used,
so "stamped with tick k" there says when, not what it answered; in ``clock`` mode an output of tick
k was computed from the inputs of tick k (or k - lag).

* the path's own cost in the same run: one bus hop (a second client session of this process
  publishing to the first through the router: pub -> router -> sub) and each service's step
  compute p50 from ``health/<svc>``. ``cmd/wheels`` sits 4 hops from the clock
  (sim -> localization -> coordinator -> platform_control -> here) plus three steps.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from shared.bus import Bus, BusSettings  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402

KEYS = ("state/pose", "coord/plan", "cmd/wheels", "cmd/arm")
PATH_SERVICES = ("localization", "coordinator", "platform_control")


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


def one_run(trigger: str, seconds: float, tmp: Path) -> dict:
    port = free_port()
    endpoint, robot = f"tcp/127.0.0.1:{port}", f"rt{port}"
    env = dict(os.environ, PYTHONUNBUFFERED="1", MOBMAN_REALTIME_TRIGGER=trigger)
    for var in ("MOBMAN_ROBOT", "ZENOH_MODE", "ZENOH_CONNECT", "ZENOH_CONFIG", "ZENOH_LISTEN"):
        env.pop(var, None)
    log = open(tmp / f"run-{trigger}-{port}.log", "wb")  # noqa: SIM115 -- closed below
    run = subprocess.Popen([sys.executable, "-m", "shared.cli", "run", "--realtime", "--listen", endpoint, "--robot", robot,
                            "--out", str(tmp / f"out-{port}"), "--quiet", "--max-wall", "600"],
                           cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    clocks: dict[int, float] = {}
    arrivals: dict[str, dict[int, float]] = {k: {} for k in KEYS}
    health: dict[str, dict] = {}
    hops: list[float] = []
    lock = threading.Lock()
    try:
        wait_port(port, 60)
        with Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="bench") as bus:
            def on_clock(_k, msg) -> None:
                with lock:
                    clocks.setdefault(msg["tick"], time.monotonic())

            def on_key(key):
                def cb(_k, msg) -> None:
                    if msg.get("tick") is not None:
                        with lock:
                            arrivals[key].setdefault(msg["tick"], time.monotonic())
                return cb

            bus.subscribe("clock", on_clock)
            for key in KEYS:
                bus.subscribe(key, on_key(key))
            for name in PATH_SERVICES:
                bus.subscribe(f"health/{name}", lambda _k, m, name=name: health.__setitem__(name, m))
            sent: dict[int, float] = {}
            bus.subscribe("telemetry/bench/hop", lambda _k, m: hops.append(time.monotonic() - sent.get(m["n"], np.inf)))
            deadline = time.monotonic() + 300
            while len(clocks) < 40 and time.monotonic() < deadline and run.poll() is None:
                time.sleep(0.1)
            if len(clocks) < 40:
                raise RuntimeError(f"no ticks from the run ({tmp})")
            with lock:
                first = max(clocks) + 1
            t_end = time.monotonic() + seconds
            n = 0
            with Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="bench-hop") as hop_bus:
                time.sleep(0.5)  # the subscription reaches the router
                while time.monotonic() < t_end:
                    sent[n] = time.monotonic()
                    hop_bus.publish("telemetry/bench/hop", {"n": n})
                    n += 1
                    time.sleep(0.05)
            time.sleep(0.3)
            with lock:
                last = max(clocks)
                lat = {key: [arrivals[key][k] - clocks[k] for k in range(first, last + 1) if k in clocks and k in arrivals[key]]
                       for key in KEYS}
                ticks = sum(1 for k in range(first, last + 1) if k in clocks)
            counters = {name: health.get(name, {}).get("counters", {}) for name in PATH_SERVICES}
            compute = {name: health.get(name, {}).get("compute_p50_ms", float("nan")) for name in PATH_SERVICES}
    finally:
        os.killpg(run.pid, signal.SIGINT)
        try:
            run.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
        log.close()
    return {"trigger": trigger, "ticks": ticks, "lat": lat, "hop": [h for h in hops if np.isfinite(h)], "compute": compute,
            "counters": counters}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=15.0, help="wall seconds measured per run")
    ap.add_argument("--cycles", type=int, default=2, help="clock/timer pairs of runs")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-rt-"))
    print(f"bench_realtime_latency: {args.cycles} x (clock, timer) runs of {args.seconds:.0f} s; load {os.getloadavg()[0]:.1f}",
          flush=True)
    results = []
    for _ in range(args.cycles):
        for trigger in ("clock", "timer"):
            r = one_run(trigger, args.seconds, tmp)
            results.append(r)
            hop = pct(r["hop"], 50) * 1e3  # ms
            path = 4 * hop + sum(r["compute"].values())
            print(f"  {trigger:5s} {r['ticks']:4d} ticks  one hop p50 {hop:.2f} ms  path cost (4 hops + steps "
                  f"{'+'.join(f'{v:.2f}' for v in r['compute'].values())} ms) {path:.2f} ms", flush=True)
            for key in KEYS:
                ms = [v * 1e3 for v in r["lat"][key]]
                print(f"        clock -> {key:11s} p50 {pct(ms, 50):6.2f} ms  p99 {pct(ms, 99):6.2f} ms  ({len(ms)} ticks)")
            waits = {n: {k: v for k, v in c.items() if k.startswith("realtime_")} for n, c in r["counters"].items()}
            print(f"        counters {waits}", flush=True)
    for trigger in ("clock", "timer"):
        pooled = [v * 1e3 for r in results if r["trigger"] == trigger for v in r["lat"]["cmd/wheels"]]
        print(f"  all {trigger:5s} clock -> cmd/wheels p50 {pct(pooled, 50):6.2f} ms  p99 {pct(pooled, 99):6.2f} ms")
    print(f"(logs in {tmp}; load average at the end {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
