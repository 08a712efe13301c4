"""Query round trips of the services' run-time interface during a lockstep mission.

Run: .venv/bin/python tests/bench/bench_params.py [--listen tcp/127.0.0.1:18310] [--rate 20]

Starts `mobman run` (default scenario, lockstep, its own router), and while it runs asks, at --rate
per second each: ``srv/<service>/state`` of platform_control and coordinator, and ``srv/platform_control/params``
set of ``tau`` to its current value (the whole path: validation in the callback, the reply, the change
applied at the next tick, its event). Prints p50 / p99 of the round trip (query sent → reply decoded)
and the parameters per service.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from shared.bus import Bus, BusSettings  # noqa: E402
from shared.param_client import ServiceQueryError, list_params, set_params, state  # noqa: E402
from tests.conftest import wait_port  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--listen", default="tcp/127.0.0.1:18310")
    ap.add_argument("--rate", type=float, default=20.0, help="asks per second of each kind")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench-params-"))
    port = int(args.listen.rsplit(":", 1)[1])
    run = subprocess.Popen([sys.executable, "-m", "shared.cli", "run", "--listen", args.listen, "--out", str(out), "--quiet"],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    misses = 0
    times: dict[str, list[float]] = {"state platform_control": [], "state coordinator": [], "params set platform_control": []}
    try:
        wait_port(port, timeout=120)
        with Bus(BusSettings(robot="mm1", mode="client", connect=[args.listen]), name="bench-params") as bus:
            deadline = time.monotonic() + 180
            listed: list[dict] = []
            while time.monotonic() < deadline and len(listed) < 5:
                try:
                    listed = list_params(bus, timeout=1.0)
                except ServiceQueryError:
                    time.sleep(0.2)
            period = 1.0 / args.rate
            misses = 0
            while run.poll() is None:
                t_next = time.monotonic() + period
                try:
                    for what, ask in (("state platform_control", lambda: state(bus, "platform_control", timeout=2.0)),
                                      ("state coordinator", lambda: state(bus, "coordinator", timeout=2.0)),
                                      ("params set platform_control",
                                       lambda: set_params(bus, "platform_control", {"tau": 0.1}, who="bench", timeout=2.0))):
                        t0 = time.perf_counter()
                        ask()
                        times[what].append(time.perf_counter() - t0)
                except ServiceQueryError:
                    if run.poll() is not None or misses > 20:
                        break  # the run is ending
                    misses += 1
                time.sleep(max(0.0, t_next - time.monotonic()))
    finally:
        if run.poll() is None:
            run.wait(600)
    print(f"query round trips during a lockstep run of the default scenario ({args.rate:g} asks/s each; run in {out})")
    for what, ts in times.items():
        if ts:
            ms = np.array(ts) * 1e3
            print(f"  {what:28s} n={len(ms):5d}  p50 {np.percentile(ms, 50):6.2f} ms  p99 {np.percentile(ms, 99):6.2f} ms")
    print(f"  unanswered asks: {misses}")
    print("parameters per service:")
    for reply in listed:
        names = [p["name"] for p in reply["params"]]
        print(f"  {reply['service']} ({len(names)}): {', '.join(names)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
