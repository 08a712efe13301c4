"""Benchmark of the arm control tick and of the IK solvers.

Run: .venv/bin/python tests/bench/bench_arm.py [--ticks N]

1. The full arm tick (``services.arm_control.step.arm_step``: FK + Jacobian,
   obstacle vectors, tool behaviours Eq. 22-32, IK build + solve, retract,
   fusion, final box) in a closed loop on the paper scenario: the platform
   parked 0.85 m before the bottle, the tool driven from a forward home to
   pre-grasp poses before the bottle, a new one every 4 s. Also FK+Jacobian
   alone.
2. The same IK problems (recorded from that loop) solved by the fast path
   (numpy active set), Clarabel's own API, and the cvxpy reference.

Prints median and p99 in microseconds, wall clock and (for the tick) the
thread's CPU time, which a loaded machine inflates less. Targets
(docs/arm.md): tick <= 250 us p50, <= 1 ms p99 on an unloaded core.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))

from services.arm_control.config import ArmConfig  # noqa: E402
from services.arm_control.obstacles import world_obstacles  # noqa: E402
from services.arm_control.step import ArmInputs, arm_step, base_in_world, initial_state  # noqa: E402
from shared import kinematics  # noqa: E402
from shared.geometry import rot_y, transform  # noqa: E402
from shared.ik import build_ik, solve_ik_box, solve_ik_clarabel, solve_ik_cvxpy  # noqa: E402
from shared.scenario import DEFAULT_SCENARIO, load_scenario  # noqa: E402


def _stats(name: str, seconds: list[float]) -> None:
    us = np.asarray(seconds) * 1e6
    print(f"{name:34s} n={len(us):5d}  median {np.median(us):8.1f} us   p99 {np.percentile(us, 99):8.1f} us")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--cvxpy-instances", type=int, default=200)
    args = parser.parse_args()

    sc = load_scenario(DEFAULT_SCENARIO)
    # Forward home (docs/arm.md §7): from robot.ARM_HOME, behind the base, front targets stall.
    home = np.array([0.0, -0.3, 0.0, 2.0, 0.0, -0.8, 0.0])
    config = ArmConfig(obstacles=world_obstacles(sc), q_home=home)
    bottle = sc.object("bottle").position
    pose = np.array([bottle[0] - 0.85, bottle[1], 0.0])  # the coordinator's stand distance
    rng = np.random.default_rng(1)
    dt = 1.0 / sc.rate

    def grasp_target() -> np.ndarray:
        # Horizontal approach along +x (tool x down), 10-20 cm before the bottle, 5-20 cm above the table.
        p = bottle + np.array([rng.uniform(-0.2, -0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.05, 0.2)])
        return transform(rot_y(np.pi / 2), p)  # columns: x down, y = +y, z = +x

    q = np.array(config.q_home)
    qd = np.zeros(7)
    state = initial_state()
    tick_times, tick_cpu, fk_times, problems = [], [], [], []
    target = grasp_target()
    for k in range(args.ticks):
        if k % 80 == 0:
            target = grasp_target()
        inputs = ArmInputs(dt, q, qd, True, pose, target, False, False, 1.0, 0.0, True)
        t0, c0 = time.perf_counter(), time.thread_time()
        state, out = arm_step(state, inputs, config)
        tick_times.append(time.perf_counter() - t0)
        tick_cpu.append(time.thread_time() - c0)
        t0 = time.perf_counter()
        frames, J = kinematics.frames_and_jacobian(q)
        fk_times.append(time.perf_counter() - t0)
        if len(problems) < args.cvxpy_instances and k % 5 == 0:
            problems.append(build_ik(q, qd, J, J @ out.qd + 0.02 * rng.normal(size=6), dt, config.ik))
        qd = out.qd
        q = q + dt * qd

    print(f"arm tick on {DEFAULT_SCENARIO.name}, {args.ticks} ticks, load average {os.getloadavg()[0]:.2f}")
    _stats("arm tick (arm_step), wall", tick_times)
    _stats("arm tick (arm_step), thread CPU", tick_cpu)
    _stats("FK + Jacobian", fk_times)
    T_world = base_in_world(pose) @ kinematics.tool_pose(q)
    print(f"final tool error to the last target: {np.linalg.norm(T_world[:3, 3] - target[:3, 3]) * 1000:.2f} mm, "
          f"IK failures {state.ik_failures}")
    for name, solver in (("IK solve: fast path (box)", solve_ik_box), ("IK solve: clarabel API", solve_ik_clarabel),
                         ("IK solve: cvxpy + clarabel", solve_ik_cvxpy)):
        times = []
        for problem in problems:
            t0 = time.perf_counter()
            solver(problem)
            times.append(time.perf_counter() - t0)
        _stats(name, times)
    diff = max(float(np.max(np.abs(solve_ik_box(p) - solve_ik_cvxpy(p)))) for p in problems)
    print(f"max |fast - cvxpy| over {len(problems)} instances: {diff:.2e} rad/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
