"""shared.keystats: rate, bandwidth, size and age from arrival times and sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.keystats import SILENT_MIN_S, SILENT_PERIODS, KeyStats, KeyWindow, key_stats


def test_periodic_rate_and_bandwidth():
    t = np.arange(0.0, 10.0, 0.05)  # 20 Hz
    sizes = np.full(t.shape, 100)
    s = key_stats(t, sizes, now=t[-1] + 0.01, window_s=2.0)
    assert s.rate_hz == pytest.approx(20.0, rel=1e-9)
    assert s.bandwidth_Bps == pytest.approx(2000.0, rel=1e-9)
    assert s.size_mean == 100.0 and s.size_max == 100
    assert s.age_s == pytest.approx(0.01)
    assert s.total == t.size
    assert s.count == 40  # samples at 8.00 .. 9.95 s: the window starts at 7.96 s


@settings(max_examples=60, deadline=None)
@given(
    rate=st.floats(0.5, 500.0),
    phase=st.floats(0.0, 1.0),
    window=st.floats(1.0, 5.0),
)
def test_rate_is_exact_for_any_window_phase(rate, phase, window):
    period = 1.0 / rate
    t = np.arange(0.0, window + 3 * period + 2.0, period)
    now = t[-1] + phase * period
    s = key_stats(t, np.ones_like(t), now, window)
    if s.count >= 2:
        assert s.rate_hz == pytest.approx(rate, rel=1e-6)
    else:  # a window shorter than one period holds at most one sample
        assert s.rate_hz == 0.0


def test_size_stats_use_only_the_window():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    sizes = np.array([1000, 1000, 10, 20, 30])
    s = key_stats(t, sizes, now=4.0, window_s=2.0)
    assert s.count == 3
    assert s.size_mean == pytest.approx(20.0)
    assert s.size_max == 30


def test_stopped_publisher_goes_silent():
    t = np.arange(0.0, 5.0, 0.1)  # 10 Hz until t = 4.9
    live = key_stats(t, np.ones_like(t), now=5.0, window_s=2.0)
    assert live.rate_hz == pytest.approx(10.0)
    # 3 periods (0.3 s) is below the floor: a 0.45 s hiccup still counts as live
    hiccup = key_stats(t, np.ones_like(t), now=4.9 + 0.45, window_s=2.0)
    assert hiccup.rate_hz == pytest.approx(10.0)
    late = key_stats(t, np.ones_like(t), now=4.9 + SILENT_MIN_S + 0.05, window_s=2.0)
    assert late.rate_hz == 0.0 and late.bandwidth_Bps == 0.0
    assert late.age_s == pytest.approx(SILENT_MIN_S + 0.05)
    slow = np.arange(0.0, 10.0, 1.0)  # 1 Hz: silent after 3 periods
    assert key_stats(slow, np.ones_like(slow), now=9.0 + 2.9, window_s=5.0).rate_hz == pytest.approx(1.0)
    assert key_stats(slow, np.ones_like(slow), now=9.0 + SILENT_PERIODS + 0.1, window_s=5.0).rate_hz == 0.0
    gone = key_stats(t, np.ones_like(t), now=100.0, window_s=2.0)
    assert gone.count == 0 and gone.rate_hz == 0.0 and gone.age_s == pytest.approx(95.1)


def test_no_samples():
    s = key_stats(np.zeros(0), np.zeros(0), now=1.0, window_s=1.0)
    assert s == KeyStats(0, 0, 0.0, 0.0, 0.0, 0, math.inf)


@pytest.mark.parametrize(
    "times, sizes, window, message",
    [
        ([0.0, 1.0], [1], 1.0, "same length"),
        ([0.0, 1.0], [1, 1], 0.0, "window_s"),
        ([1.0, 0.0], [1, 1], 1.0, "non-decreasing"),
    ],
)
def test_bad_input_raises(times, sizes, window, message):
    with pytest.raises(ValueError, match=message):
        key_stats(np.array(times), np.array(sizes), 2.0, window)


def test_key_window_matches_batch_function():
    w = KeyWindow(window_s=1.0)
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.02, size=2000))
    sizes = rng.integers(10, 500, size=t.size)
    for ti, si in zip(t, sizes):
        w.add(float(ti), int(si))
    now = float(t[-1]) + 0.001
    expected = key_stats(t, sizes, now, 1.0)
    got = w.stats(now)
    assert got.total == 2000
    assert got.count == expected.count
    assert got.rate_hz == pytest.approx(expected.rate_hz)
    assert got.size_mean == pytest.approx(expected.size_mean)
    # The window keeps memory bounded: about window * rate samples, not all 2000.
    assert len(w._times) < 200


def test_key_window_tolerates_slightly_out_of_order_arrivals():
    w = KeyWindow(window_s=1.0)
    for t in [0.0, 0.1, 0.2, 0.19999, 0.3]:
        w.add(t, 5)
    s = w.stats(0.3)
    assert s.total == 5 and s.rate_hz > 0.0
