"""Benchmark of shared.dynamics: one platform tick (361 obstacles) and one tool tick (20 obstacles).

Run: .venv/bin/python tests/bench/bench_dynamics.py
Prints median (p50) and p99 in microseconds. Targets: <= 100 us p50 for each.
"""

from __future__ import annotations

import math
import time

import numpy as np

from shared.dynamics import PlatformParams, ToolParams, initial_platform_state, platform_step, tool_step
from shared.geometry import rot_z, transform


def _stats(samples):
    a = np.array(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_platform(n=20000):
    rng = np.random.default_rng(0)
    p = PlatformParams()
    d = rng.uniform(0.2, 8.0, 361)
    psi = np.linspace(-math.pi / 2, math.pi / 2, 361) + 0.3
    state = initial_platform_state(0.5)
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        r = platform_step(state, 0.3, 0.5, 4.0, True, d, psi, 0.05, p, rng)
        times.append(time.perf_counter() - t0)
        state = r.state if k % 200 else initial_platform_state(0.5)
    return _stats(times[100:])


def bench_tool(n=20000):
    rng = np.random.default_rng(1)
    p = ToolParams()
    n_obs = rng.uniform(-0.3, 0.3, (20, 3))
    T_cur = transform(R=rot_z(0.1), p=[0.5, 0.0, 0.4])
    T_des = transform(R=rot_z(0.6), p=[0.7, 0.2, 0.3])
    nu, w = np.array([0.05, 0.02, -0.01, 0.0, 0.0, 0.1]), np.array([0.5, 0.5])
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        r = tool_step(nu, w, T_cur, T_des, True, n_obs, 0.05, p, rng)
        times.append(time.perf_counter() - t0)
        w = r.w
    return _stats(times[100:])


if __name__ == "__main__":
    for name, fn in (("platform_step (361 obstacles)", bench_platform), ("tool_step (20 obstacles)", bench_tool)):
        p50, p99 = fn()
        print(f"{name:34s} p50 {p50:7.1f} us   p99 {p99:7.1f} us")
