"""The arm tick against the code before issue 21's speed-up: commands within 1e-9 over a closed loop.

``data/closed_loop_reference.npz`` holds, per tick of a 500-tick closed loop (acquire, then visual
servo, then acquire holding an object; weights varying), the state and inputs the tick saw and the
command and tool weights it gave, recorded from services/arm_control/step.py at commit 1e90b19
(before the speed-up) with ``python -m tests.arm_control.test_step_reference --record``. The test
replays every tick from its recorded state, so rounding cannot grow along the loop.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from services.arm_control.bench import FORWARD_HOME, closed_loop_config, closed_loop_targets
from services.arm_control.step import ArmInputs, ArmState, arm_step, initial_state

DATA = Path(__file__).with_name("data") / "closed_loop_reference.npz"
TICKS = 500
TOLERANCE = 1e-9
HELD = np.array([0.0, 0.0, 0.12, 0.035])


def tick_inputs(k: int, q, qd, pose, target, rng) -> ArmInputs:
    """Acquire (0-299), servo on a small twist (300-399), acquire holding an object (400-)."""
    w_acq = 1.0 if k < 250 else 0.8 + 0.2 * np.sin(k / 9.0)
    w_ret = 0.0 if k < 250 else 0.5 - 0.5 * np.sin(k / 9.0)
    servo = 300 <= k < 400
    twist = rng.normal(0.0, 0.01, 3) if servo else None
    held = HELD if k >= 400 else None
    return ArmInputs(0.05, q, qd, True, pose, target, servo, False, float(w_acq), float(w_ret), True,
                     marker_visible=servo, marker_twist=twist, held=held)


def closed_loop():
    """Yields (state, inputs, new_state, outputs) per tick of the closed loop, with the code under test."""
    config = closed_loop_config()
    q, qd, state = FORWARD_HOME.copy(), np.zeros(7), initial_state()
    rng = np.random.default_rng(11)
    for k, (pose, target) in enumerate(closed_loop_targets(TICKS)):
        inputs = tick_inputs(k, q, qd, pose, target, rng)
        new_state, out = arm_step(state, inputs, config)
        yield state, inputs, new_state, out
        state, qd = new_state, out.qd
        q = q + 0.05 * qd


def _state_arrays(state: ArmState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    hold = state.hold_rotation if state.hold_rotation is not None else np.full((3, 3), np.nan)
    return state.qd_cmd, state.w_tool, hold, np.array([state.started, state.ik_failures, state.nan_stops, state.stale_stops])


def record() -> None:
    rows: dict[str, list] = {k: [] for k in ("qd_cmd", "w_tool", "hold", "flags", "q", "qd", "twist", "out_qd", "out_w")}
    for state, inputs, new_state, out in closed_loop():
        for key, value in zip(("qd_cmd", "w_tool", "hold", "flags"), _state_arrays(state)):
            rows[key].append(value)
        rows["q"].append(inputs.q)
        rows["qd"].append(inputs.qd)
        rows["twist"].append(inputs.marker_twist if inputs.marker_twist is not None else np.full(3, np.nan))
        rows["out_qd"].append(out.qd)
        rows["out_w"].append(new_state.w_tool)
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **{k: np.array(v, dtype=float) for k, v in rows.items()})
    print(f"wrote {DATA}")


def test_every_tick_gives_the_reference_command():
    ref = np.load(DATA)
    config = closed_loop_config()
    targets = list(closed_loop_targets(TICKS))
    rng = np.random.default_rng(11)
    moving = 0
    for k in range(TICKS):
        hold = ref["hold"][k]
        started, ik_failures, nan_stops, stale_stops = (int(x) for x in ref["flags"][k])
        state = ArmState(ref["qd_cmd"][k], ref["w_tool"][k], None if np.isnan(hold).all() else hold,
                         bool(started), ik_failures, nan_stops, stale_stops)
        pose, target = targets[k]
        inputs = tick_inputs(k, ref["q"][k], ref["qd"][k], pose, target, rng)
        if inputs.marker_twist is not None:
            np.testing.assert_array_equal(inputs.marker_twist, ref["twist"][k])  # the same inputs as recorded
        new_state, out = arm_step(state, inputs, config)
        np.testing.assert_allclose(out.qd, ref["out_qd"][k], rtol=0.0, atol=TOLERANCE, err_msg=f"tick {k}")
        np.testing.assert_allclose(new_state.w_tool, ref["out_w"][k], rtol=0.0, atol=TOLERANCE, err_msg=f"tick {k}")
        moving += bool(np.abs(out.qd).max() > 1e-3)
    assert moving > TICKS // 2  # the loop moves the arm: the comparison is not of resting commands


if __name__ == "__main__":
    if "--record" in sys.argv:
        record()
