"""Benchmark of perception: per-frame processing, camera rendering, servo convergence.

Run: .venv/bin/python tests/bench/bench_perception.py [--frames N] [--closed-loop]

1. Processing of one 320 x 240 frame (``services.perception.step.perceive``: HSV threshold,
   morphology, components, shape tests, moments, servo law) on frames rendered by
   ``sim.camera`` at random poses around the paper scenario's bottle; also the detector alone
   and the renderer (the simulator's cost per camera frame).
2. Convergence of the servo with an ideal arm (the tool moves exactly by the twist, 20 Hz):
   from 5 cm lateral and 10 cm depth offset, the simulated time until the tool is within 5 mm
   laterally and 1 cm in depth of the pre-grasp pose, and until perception says ``aligned``.
3. With --closed-loop: the same from the real chain over Zenoh (router, ``python -m sim``,
   ``python -m services.arm_control``, ``python -m services.perception``, lockstep), as in
   tests/perception/test_closed_loop.py: simulated and wall time to converge.

Prints median and p99.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))

from services.perception.detect import detect_marker  # noqa: E402
from services.perception.ibvs import desired_features  # noqa: E402
from shared.marker_geometry import marker_centre, pregrasp_tool_pose  # noqa: E402
from services.perception.step import PerceptionConfig, perceive  # noqa: E402
from shared.robot import camera_in_tool, camera_matrix  # noqa: E402
from shared.scenario import DEFAULT_SCENARIO, load_scenario  # noqa: E402
from sim.camera import render_camera  # noqa: E402


def _stats(name: str, seconds, unit: str = "ms", scale: float = 1e3) -> None:
    x = np.asarray(seconds) * scale
    print(f"{name:44s} n={len(x):5d}  median {np.median(x):8.2f} {unit}   p99 {np.percentile(x, 99):8.2f} {unit}")


def frame_benchmark(frames: int) -> None:
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    centre = marker_centre(bottle.position, bottle.height)
    K = camera_matrix()
    desired = desired_features(bottle.radius, bottle.height)
    config = PerceptionConfig()
    rng = np.random.default_rng(1)
    images = []
    render_s = []
    for _ in range(frames):
        standoff = rng.uniform(0.08, 0.8)
        reach = 0.3 * (standoff + 0.12)
        T = pregrasp_tool_pose(centre + [0.0, rng.uniform(-reach, reach), rng.uniform(-reach, reach)],
                               rng.uniform(-0.3, 0.3), standoff) @ camera_in_tool()
        t0 = time.perf_counter()
        images.append(render_camera(sc, {}, T, rng))
        render_s.append(time.perf_counter() - t0)
    for image in images[:20]:  # warm-up
        perceive(image, K, desired, config)
    detect_s, perceive_s = [], []
    for image in images:
        t0 = time.perf_counter()
        detect_marker(image)
        t1 = time.perf_counter()
        perceive(image, K, desired, config)
        t2 = time.perf_counter()
        detect_s.append(t1 - t0)
        perceive_s.append(t2 - t1)
    visible = sum(detect_marker(i).visible for i in images)
    print(f"frames with the marker visible: {visible}/{len(images)}")
    _stats("perceive (detect + servo), 320x240", perceive_s)
    _stats("detect_marker alone", detect_s)
    _stats("render_camera (sim side)", render_s[5:])


def kinematic_convergence(trials: int = 5) -> None:
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    K = camera_matrix()
    desired = desired_features(bottle.radius, bottle.height)
    config = PerceptionConfig()
    dt = 1.0 / sc.rate
    converged_s, aligned_s = [], []
    for trial in range(trials):
        goal = pregrasp_tool_pose(marker_centre(bottle.position, bottle.height), 0.0)
        sign = 1.0 if trial % 2 == 0 else -1.0
        T = goal.copy()
        T[:3, 3] += goal[:3, :3] @ np.array([0.05 * sign * (trial % 3 != 2), 0.05 * sign * (trial % 3 == 2), -0.10])
        rng = np.random.default_rng(trial)
        t_conv = t_aligned = None
        for k in range(400):
            report = perceive(render_camera(sc, {}, T @ camera_in_tool(), rng), K, desired, config)
            if report.aligned and t_aligned is None:
                t_aligned = k * dt
            err = goal[:3, :3].T @ (T[:3, 3] - goal[:3, 3])
            if t_conv is None and np.hypot(err[0], err[1]) < 0.005 and abs(err[2]) < 0.01:
                t_conv = k * dt
            if t_conv is not None and t_aligned is not None:
                break
            twist = report.servo.twist if report.servo is not None else np.zeros(3)
            T[:3, 3] += T[:3, :3] @ twist * dt
        converged_s.append(t_conv if t_conv is not None else np.inf)
        aligned_s.append(t_aligned if t_aligned is not None else np.inf)
    _stats("ideal-arm servo: time to 5 mm / 1 cm (sim)", converged_s, "s", 1.0)
    _stats("ideal-arm servo: time to 'aligned' (sim)", aligned_s, "s", 1.0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--closed-loop", action="store_true", help="also run the real chain over Zenoh (slow)")
    parser.add_argument("--runs", type=int, default=3, help="closed-loop runs")
    args = parser.parse_args()
    frame_benchmark(args.frames)
    kinematic_convergence()
    if args.closed_loop:
        from tests.perception.closed_loop import run_closed_loop

        sim_s, wall_s = [], []
        for run in range(args.runs):
            result = run_closed_loop(seed=run)
            print(f"  run {run}: converged={result.converged} sim {result.sim_time_s:.2f} s wall {result.wall_time_s:.2f} s "
                  f"final lateral {result.final_lateral_m * 1e3:.1f} mm depth {result.final_depth_m * 1e3:.1f} mm")
            sim_s.append(result.sim_time_s if result.converged else np.inf)
            wall_s.append(result.wall_time_s)
        _stats("closed loop over Zenoh: time to converge (sim)", sim_s, "s", 1.0)
        _stats("closed loop over Zenoh: wall time", wall_s, "s", 1.0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
