"""Rate, bandwidth, message size and age of a stream of samples on one key (pure).

The monitor feeds arrival times (s, any monotonic clock the caller picks) and
payload sizes (bytes); nothing here reads a clock. The rate is
(n - 1) / (t_last - t_first) over the samples inside the window: for a
periodic publisher this is unbiased whatever the window's phase, unlike
n / window, which is off by up to one sample per window.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np

# A key counts as silent (rate 0) when its last sample is older than this many
# of its own mean periods, and at least SILENT_MIN_S: a stopped publisher drops
# to 0 Hz quickly, while a scheduling hiccup of a loaded machine does not.
SILENT_PERIODS = 3.0
SILENT_MIN_S = 0.5


class KeyStats(NamedTuple):
    """Statistics of one key over a window.

    count: samples inside the window; total: samples ever seen;
    rate_hz: samples per second [Hz]; bandwidth_Bps: payload bytes per second [B/s];
    size_mean, size_max: payload size [B] inside the window (last size if the
    window is empty); age_s: time since the last sample [s] (inf if none).
    """

    count: int  # type: ignore[assignment]  # the field shadows tuple.count on purpose: it is the sample count
    total: int
    rate_hz: float
    bandwidth_Bps: float
    size_mean: float
    size_max: int
    age_s: float


def key_stats(times: np.ndarray, sizes: np.ndarray, now: float, window_s: float, total: int | None = None) -> KeyStats:
    """Statistics of the samples at ``times`` (n,) s with payload ``sizes`` (n,) B, seen at ``now``.

    Only samples in [now - window_s, now] count towards rate and size. ``total``
    defaults to n.

    Raises:
        ValueError: mismatched shapes, a non-positive window, or unsorted times.
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    sizes = np.asarray(sizes, dtype=float).reshape(-1)
    if times.shape != sizes.shape:
        raise ValueError(f"times {times.shape} and sizes {sizes.shape} must have the same length")
    if not window_s > 0.0:
        raise ValueError(f"window_s must be > 0 s, got {window_s}")
    if times.size > 1 and np.any(np.diff(times) < 0.0):
        raise ValueError("times must be non-decreasing")
    total = int(times.size if total is None else total)
    if times.size == 0:
        return KeyStats(0, total, 0.0, 0.0, 0.0, 0, float("inf"))

    age = max(0.0, float(now - times[-1]))
    inside = times >= now - window_s
    t_in, s_in = times[inside], sizes[inside]
    if t_in.size == 0:
        return KeyStats(0, total, 0.0, 0.0, float(sizes[-1]), int(sizes[-1]), age)

    size_mean = float(s_in.mean())
    size_max = int(s_in.max())
    rate = 0.0
    span = float(t_in[-1] - t_in[0])
    if t_in.size >= 2 and span > 0.0:
        rate = (t_in.size - 1) / span
        if age > max(SILENT_PERIODS / rate, SILENT_MIN_S):
            rate = 0.0
    return KeyStats(int(t_in.size), total, rate, rate * size_mean, size_mean, size_max, age)


class KeyWindow:
    """Sliding window of (arrival time, size) for one key; feed with ``add``, read with ``stats``.

    Not thread-safe: one owner (the monitor's main loop) adds and reads.
    """

    def __init__(self, window_s: float = 2.0):
        if not window_s > 0.0:
            raise ValueError(f"window_s must be > 0 s, got {window_s}")
        self.window_s = window_s
        self.total = 0
        self._times: deque[float] = deque()
        self._sizes: deque[int] = deque()
        self._last_size = 0
        self._last_time = float("-inf")

    def add(self, t: float, size: int) -> None:
        """Record a sample that arrived at ``t`` s with ``size`` bytes; older samples leave the window."""
        # A clock may not go back, but two threads' samples can arrive out of order by a hair.
        t = max(t, self._last_time)
        self._last_time = t
        self._times.append(t)
        self._sizes.append(int(size))
        self._last_size = int(size)
        self.total += 1
        self._prune(t)

    def _prune(self, now: float) -> None:
        horizon = now - self.window_s
        # Keep one sample before the window so the last age is always known.
        while len(self._times) > 1 and self._times[0] < horizon:
            self._times.popleft()
            self._sizes.popleft()

    def stats(self, now: float) -> KeyStats:
        """Statistics at ``now`` s (same clock as ``add``)."""
        self._prune(now)
        return key_stats(np.fromiter(self._times, float), np.fromiter(self._sizes, float), now, self.window_s, self.total)
