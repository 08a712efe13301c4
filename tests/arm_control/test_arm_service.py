"""The service shell: message → ArmInputs mapping, and refusing bad settings at start-up."""

import subprocess
import sys

import numpy as np

from services.arm_control.service import arm_inputs
from shared.runtime import StepContext

JOINTS = {"q": np.arange(7) * 0.1, "qd": np.zeros(7), "stamp": 1.0, "seq": 3, "tick": 20}
POSE = {"x": 1.0, "y": 2.0, "theta": 0.5, "cov": np.eye(3), "lines_matched": 3}
PLAN = {"phase": "acquire", "task": 0, "platform_target": None, "tool_target": np.eye(4), "visual_servo": True}
WEIGHTS = {"w_mobile": 0.0, "w_acquisition": 0.8, "w_retract": -0.1}
MARKER = {"visible": True, "u": 160.0, "v": 120.0, "area": 400.0, "twist": np.array([0.01, 0.0, 0.02])}


def ctx(inputs, fresh):
    return StepContext(20, 1.0, 0.05, "lockstep", inputs, frozenset(fresh), frozenset(), np.random.default_rng(0))


def test_fresh_messages_map_to_arrays():
    keys = {"sensor/joints": JOINTS, "state/pose": POSE, "coord/plan": PLAN, "coord/weights": WEIGHTS,
            "perception/marker": MARKER}
    inp = arm_inputs(ctx(keys, keys))
    np.testing.assert_allclose(inp.q, JOINTS["q"])
    np.testing.assert_allclose(inp.pose, [1.0, 2.0, 0.5])
    np.testing.assert_allclose(inp.tool_target, np.eye(4))
    assert inp.visual_servo and inp.marker_visible and inp.joints_fresh and inp.weights_fresh
    assert inp.w_acquisition == 0.8 and inp.w_retract == -0.1 and not inp.stop
    assert inp.dt == 0.05


def test_stale_plan_drops_the_target_but_keeps_its_stop():
    keys = {"sensor/joints": JOINTS, "state/pose": POSE, "coord/plan": dict(PLAN, stop=True), "coord/weights": WEIGHTS,
            "perception/marker": MARKER}
    inp = arm_inputs(ctx(keys, {"sensor/joints", "state/pose", "coord/weights"}))
    assert inp.tool_target is None and not inp.visual_servo
    assert inp.stop
    assert not inp.marker_visible and inp.marker_twist is None


def test_missing_inputs_are_none():
    inp = arm_inputs(ctx({"sensor/joints": None, "state/pose": None, "coord/plan": None, "coord/weights": None,
                          "perception/marker": None}, set()))
    assert inp.q is None and inp.pose is None and inp.w_acquisition is None
    assert not inp.joints_fresh and not inp.weights_fresh and not inp.stop


def _run(*args):
    return subprocess.run([sys.executable, "-m", "services.arm_control", *args], capture_output=True, text=True, timeout=60)


def test_bad_arm_home_is_refused_with_exit_code_2():
    result = _run("--arm-home", "0.1,0.2")
    assert result.returncode == 2
    assert "expected 7 numbers" in result.stderr


def test_home_outside_the_limits_is_refused(tmp_path):
    result = _run("--arm-home", "0,0,0,3.0,0,0,0")
    assert result.returncode == 2
    assert "outside the IK joint limits" in result.stderr


def test_bad_scenario_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    result = _run("--scenario", str(bad))
    assert result.returncode == 2
    assert "bad.toml" in result.stderr
