"""``mobman bench`` stage: the arm tick, its FK + Jacobian, the QP solve against a minimal QP, and pink.

Run: python -m services.arm_control.bench [--quick]. The closed loop is tests/bench/bench_arm.py's:
the platform parked 0.85 m before the paper scenario's bottle, the tool driven to pre-grasp poses
before it, a new one every 4 s. Floors: the QP fast path against one Cholesky solve of the same
problem (the least any QP solve of it costs); the arm tick against pink's differential-IK step
(``pin-pink``, the optional ``bench`` extra) on a 7-DOF arm with limits, when it is installed.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Iterator

import numpy as np

from services.arm_control.config import ArmConfig
from services.arm_control.obstacles import world_obstacles
from services.arm_control.step import ArmInputs, arm_step, base_in_world, initial_state
from shared import kinematics
from shared.benchmark import Row, missing, row, stage_main, time_calls
from shared.geometry import invert, rot_y, transform
from shared.ik import build_ik, solve_ik_box
from shared.ik.solve_box import spd_solve
from shared.scenario import DEFAULT_SCENARIO, load_scenario

FORWARD_HOME = np.array([0.0, -0.3, 0.0, 2.0, 0.0, -0.8, 0.0])  # docs/arm.md §7: front targets reachable


def closed_loop_config() -> ArmConfig:
    return ArmConfig(obstacles=world_obstacles(load_scenario(DEFAULT_SCENARIO)), q_home=FORWARD_HOME)


def closed_loop_targets(ticks: int, seed: int = 1) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(platform pose (3,), tool target (4, 4)) per tick: pre-grasp poses before the bottle, a new one every 80."""
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.object("bottle").position
    pose = np.array([bottle[0] - 0.85, bottle[1], 0.0])
    rng = np.random.default_rng(seed)
    target = None
    for k in range(ticks):
        if k % 80 == 0:
            p = bottle + np.array([rng.uniform(-0.2, -0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.05, 0.2)])
            target = transform(rot_y(np.pi / 2), p)
        yield pose, target


def run(quick: bool) -> list[Row]:
    config = closed_loop_config()
    ticks = 600 if quick else 3000
    dt = 0.05
    q, qd, state = FORWARD_HOME.copy(), np.zeros(7), initial_state()
    tick_s, problems = [], []

    for k, (pose, target) in enumerate(closed_loop_targets(ticks)):
        inputs = ArmInputs(dt, q, qd, True, pose, target, False, False, 1.0, 0.0, True)
        t0 = time.perf_counter()
        state, out = arm_step(state, inputs, config)
        tick_s.append(time.perf_counter() - t0)
        if k % 3 == 0:
            _, J = kinematics.frames_and_jacobian(q)
            problems.append(build_ik(q, qd, J, J @ out.qd, dt, config.ik))
        qd = out.qd
        q = q + dt * qd
    qs = [FORWARD_HOME + 0.1 * np.sin(0.01 * k + np.arange(7)) for k in range(50)]
    fk_s = time_calls(lambda k: kinematics.frames_and_jacobian(qs[k % 50]), len(tick_s))
    m = len(problems)
    qp_s = time_calls(lambda k: solve_ik_box(problems[k % m]), 3 * m)
    floor_s = time_calls(lambda k: spd_solve(problems[k % m].H, -problems[k % m].c), 3 * m)
    pink = pink_row(quick)
    arm_floor = pink.stage if pink.p50_us is not None else ""
    return [
        row("arm tick", tick_s[20:], floor=arm_floor,
            note="FK + Jacobian, obstacles, Eq. 22-33, IK build + solve, fusion, box; closed loop"),
        row("  FK + Jacobian", fk_s, note="shared.kinematics.frames_and_jacobian"),
        row("QP solve (IK fast path)", qp_s, floor="QP floor: one 7x7 Cholesky solve", note=f"{m} problems of the loop"),
        row("QP floor: one 7x7 Cholesky solve", floor_s, note="LAPACK dposv of the same H, c"),
        pink,
    ]


def pink_row(quick: bool) -> Row:
    """pink's IK step (services/arm_control/pink_peer.py) over the same targets, in its own closed loop;
    only when pin-pink (with Pinocchio and DAQP) is importable."""
    if any(importlib.util.find_spec(m) is None for m in ("pink", "pinocchio", "daqp")):
        return missing("pink IK step (peer)", "not installed (pip install -e '.[bench]')")
    from services.arm_control.pink_peer import PinkStep

    peer = PinkStep()
    q, dt, seconds = FORWARD_HOME.copy(), 0.05, []
    for pose, target in closed_loop_targets(600 if quick else 3000):
        T_base = invert(base_in_world(pose)) @ target
        t0 = time.perf_counter()
        qd = peer.step(q, T_base, dt)
        seconds.append(time.perf_counter() - t0)
        q = q + dt * qd
    return row("pink IK step (peer)", seconds[20:], note="pin-pink + DAQP: frame task, configuration and velocity limits")


if __name__ == "__main__":
    raise SystemExit(stage_main(run))
