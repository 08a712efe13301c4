"""Hardware-bridge figures against the device emulators, every part in its own process, over a real router.

Run: .venv/bin/python tests/bench/bench_bridges.py [--seconds 5] [--only fri|lms|rmp]

* FRI (normal scheduling, then SCHED_FIFO 20 for the bridge's UDP thread and the
  emulator's cycle thread, if permitted): the KRC emulator sends a measurement every 1 ms to ``python -m services.kuka_fri``
  (which also publishes sensor/joints at 100 Hz and takes cmd/arm at 20 Hz from this
  process); the emulator times each round trip (measurement sent -> answer received)
  and counts a miss when an answer has not come by the next cycle.
* LMS: ``python -m services.sick_lms`` against the LMS emulator, which paces its bytes
  to the baud rate (10 bits a byte) and the mirror (75 Hz at 1 deg, 32 Hz at 0.5 deg);
  scans/s counted on sensor/scan here, inter-scan interval p50/p99.
* RMP: ``python -m services.segway_rmp`` on slcan over a pty; the emulator records
  the arrival of each 0x413: rate, interval p50/p99, jitter (std).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from shared.bus import Bus, BusSettings  # noqa: E402
from tests.conftest import free_port, wait_port  # noqa: E402
from tests.sick_lms.emulator_process import EmulatorProcess  # noqa: E402


class Stack:
    """A router and service processes for one robot name."""

    def __init__(self) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.robot = f"bench{os.getpid()}"
        self.procs: list[subprocess.Popen] = []
        self.procs.append(subprocess.Popen([sys.executable, "-m", "shared.commands.router", "--listen", self.endpoint],
                                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        wait_port(self.port)

    def launch(self, module: str, *args: str, env: dict | None = None) -> subprocess.Popen:
        e = dict(os.environ, MOBMAN_ROBOT=self.robot, ZENOH_MODE="client", ZENOH_CONNECT=self.endpoint, **(env or {}))
        p = subprocess.Popen([sys.executable, "-m", module, "--time-mode", "realtime", *args], cwd=ROOT, env=e,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.procs.append(p)
        return p

    def bus(self) -> Bus:
        return Bus(BusSettings(robot=self.robot, mode="client", connect=[self.endpoint]), name="bench")

    def close(self) -> None:
        for p in reversed(self.procs):
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()


def wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise TimeoutError(what)


def bench_fri(seconds: float, rt_priority: int = 0) -> None:
    stack = Stack()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        stack.launch("services.kuka_fri", "--rt-priority", str(rt_priority), env={"MOBMAN_BIND": f"127.0.0.1:{port}"})
        time.sleep(1.5)  # let the bridge bind and join the router
        with stack.bus() as bus, EmulatorProcess("services.kuka_fri.emulator", "--remote", f"127.0.0.1:{port}", "--mon-cycles", "100",
                                            "--rt-priority", str(rt_priority)) as emu:
            wait_for(lambda: emu.stats()["answers"] > 500, 10, "FRI answers")
            stop = threading.Event()

            def arm() -> None:
                while not stop.wait(0.05):
                    bus.publish("cmd/arm", {"qd": np.full(7, 0.01)})

            t = threading.Thread(target=arm, daemon=True)
            t.start()
            before = emu.stats()
            time.sleep(seconds)
            after = emu.stats()
            stop.set()
            t.join()
        cycles = after["cycles"] - before["cycles"]
        misses = after["misses"] - before["misses"]
        sched = f"SCHED_FIFO {after['rt_priority']}" if after["rt_priority"] else "normal sched"
        print(f"fri  1 kHz, {sched}: {cycles} cycles in {seconds:.0f} s, round trip median {after['rtt_p50_ms']:.3f} ms, "
              f"p99 {after['rtt_p99_ms']:.3f} ms, missed answers {misses} ({misses / max(1, cycles):.2%})")
    finally:
        stack.close()


def bench_lms(seconds: float, baud: int, resolution: float) -> None:
    stack = Stack()
    try:
        with EmulatorProcess("services.sick_lms.emulator") as emu, stack.bus() as bus:
            stamps: list[float] = []
            bus.subscribe("sensor/scan", lambda k, m: stamps.append(time.monotonic()))
            stack.launch("services.sick_lms", "--port", emu.address, "--baud", str(baud), "--resolution", str(resolution))
            wait_for(lambda: len(stamps) > 5, 30, "scans")
            time.sleep(1.0)
            start = len(stamps)
            time.sleep(seconds)
            window = np.array(stamps[start:])
        dt = np.diff(window) * 1e3
        print(f"lms  {baud:6d} baud {resolution:.1f} deg: {len(window) / seconds:6.1f} scans/s, "
              f"interval median {np.median(dt):.1f} ms, p99 {np.percentile(dt, 99):.1f} ms")
    finally:
        stack.close()


def bench_rmp(seconds: float, rate: float) -> None:
    stack = Stack()
    try:
        with EmulatorProcess("services.segway_rmp.emulator") as emu, stack.bus() as bus:
            stack.launch("services.segway_rmp", "--interface", "slcan", "--channel", emu.address,
                         "--slcan-open-wait", "0.1", "--command-rate", str(rate))
            wait_for(lambda: emu.stats()["commands"] > 20, 20, "commands")
            stop = threading.Event()

            def wheels() -> None:
                while not stop.wait(0.05):
                    bus.publish("cmd/wheels", {"u_left": 0.3, "u_right": 0.3})

            t = threading.Thread(target=wheels, daemon=True)
            t.start()
            n0 = emu.stats()["commands"]
            time.sleep(seconds)
            s = emu.stats()
            stop.set()
            t.join()
        # the emulator keeps the last 20000 arrivals: all of a short run
        print(f"rmp  {rate:5.0f} Hz set: {(s['commands'] - n0) / seconds:6.1f} commands/s, interval median "
              f"{s['interval_p50_ms']:.2f} ms, p99 {s['interval_p99_ms']:.2f} ms, jitter (std) {s['jitter_std_ms']:.2f} ms")
    finally:
        stack.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--only", choices=("fri", "lms", "rmp"))
    args = parser.parse_args()
    if args.only in (None, "fri"):
        bench_fri(args.seconds)
        bench_fri(args.seconds, rt_priority=20)  # bridge and emulator threads; needs CAP_SYS_NICE
    if args.only in (None, "lms"):
        for baud, res in ((500000, 1.0), (500000, 0.5), (38400, 1.0), (38400, 0.5)):
            bench_lms(args.seconds, baud, res)
    if args.only in (None, "rmp"):
        for rate in (50.0, 100.0):
            bench_rmp(args.seconds, rate)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
