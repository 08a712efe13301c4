"""A host-side observer of a running compose stack (Zenoh client of its router).

It records, with the host's receive time, the messages the fault tests judge
by: ``truth/state`` (the simulator's ground truth: platform v/omega, joint qd,
sim time t), ``clock`` and ``coord/plan``. Pure helpers below turn a recorded
series into stop latencies; they have their own unit tests.
"""

from __future__ import annotations

import threading
import time
from typing import NamedTuple, Sequence

import numpy as np

from shared.bus import Bus, BusSettings

# A platform slower than this counts as stopped (m/s, rad/s): below the
# simulator's encoder noise floor, far below any commanded speed.
PLATFORM_STILL_V = 0.01
PLATFORM_STILL_OMEGA = 0.02
# An arm whose fastest joint is slower than this counts as holding still (rad/s).
ARM_STILL_QD = 1e-3


class Sample(NamedTuple):
    """One received message: host monotonic receive time (s) and the decoded message."""

    received: float
    msg: dict


class StopLatency(NamedTuple):
    """How long after a fault the robot came to rest.

    sim_s: simulated seconds from the last sample before the fault to the
    first sample at rest (what the robot lived through); wall_s: host seconds
    from the fault to receiving that sample (includes any lag of a loaded
    host). None when it never came to rest in the series.
    """

    sim_s: float | None
    wall_s: float | None


def platform_still(msg: dict) -> bool:
    return abs(msg["v"]) < PLATFORM_STILL_V and abs(msg["omega"]) < PLATFORM_STILL_OMEGA


def arm_still(msg: dict) -> bool:
    return float(np.max(np.abs(np.asarray(msg["qd"], dtype=float)))) < ARM_STILL_QD


def stop_latency(samples: Sequence[Sample], fault_at: float, still, until: float | None = None) -> StopLatency:
    """Latency from ``fault_at`` (host monotonic s) until the robot is at rest *for good*.

    At rest for good: ``still`` holds for that sample and every later one
    received up to ``until`` (default: the last sample). A robot passing
    through zero speed and moving on is not at rest. The simulated start is
    the sim time ``t`` of the last sample received before the fault (the
    robot's state when it happened).
    """
    before = [s for s in samples if s.received <= fault_at]
    after = [s for s in samples if fault_at < s.received and (until is None or s.received <= until)]
    if not after or not still(after[-1].msg):
        return StopLatency(None, None)
    first_of_rest = len(after) - 1
    while first_of_rest > 0 and still(after[first_of_rest - 1].msg):
        first_of_rest -= 1
    rest = after[first_of_rest]
    t_fault = before[-1].msg["t"] if before else after[0].msg["t"]
    return StopLatency(round(rest.msg["t"] - t_fault, 3), round(rest.received - fault_at, 3))


def last_before(samples: Sequence[Sample], at: float) -> dict | None:
    """The last message received at or before ``at`` (host monotonic s)."""
    before = [s for s in samples if s.received <= at]
    return before[-1].msg if before else None


def stays(samples: Sequence[Sample], start: float, end: float, still) -> bool:
    """True when every sample received in [start, end] satisfies ``still`` (and there is one)."""
    window = [s for s in samples if start <= s.received <= end]
    return bool(window) and all(still(s.msg) for s in window)


class StackWatcher:
    """Records truth/state, clock and coord/plan of one robot from the compose router."""

    KEYS = ("truth/state", "clock", "coord/plan")

    def __init__(self, endpoint: str, robot: str = "mm1"):
        self._bus = Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="compose-test")
        self._lock = threading.Lock()
        self.series: dict[str, list[Sample]] = {k: [] for k in self.KEYS}
        self.alive: set[str] = set()  # services whose liveliness token the router holds

    def __enter__(self) -> "StackWatcher":
        self._bus.open()
        for key in self.KEYS:
            self._bus.subscribe(key, self._on_message)
        self._bus.watch_liveliness("alive/*", self._on_alive)
        return self

    def __exit__(self, *exc) -> None:
        self._bus.close()

    def _on_message(self, key: str, msg: dict) -> None:
        sample = Sample(time.monotonic(), msg)
        with self._lock:
            self.series[key].append(sample)

    def _on_alive(self, suffix: str, alive: bool) -> None:
        name = suffix.rsplit("/", 1)[-1]
        with self._lock:
            (self.alive.add if alive else self.alive.discard)(name)

    def is_alive(self, service: str) -> bool:
        with self._lock:
            return service in self.alive

    def samples(self, key: str) -> list[Sample]:
        with self._lock:
            return list(self.series[key])

    def last(self, key: str) -> dict | None:
        with self._lock:
            s = self.series[key]
            return s[-1].msg if s else None

    def phase(self) -> str | None:
        plan = self.last("coord/plan")
        return plan["phase"] if plan else None
