"""arm_control over real Zenoh with the simulator: acquire, then retract, driven by the test.

The test plays coordinator and localization: on every ``clock`` tick it
publishes the plan (a tool target), the weights of Eq. 2, the pose, and zero
wheel and gripper commands so the lockstep simulator does not wait for them.
"""

import math
import queue
import threading

import numpy as np
import pytest

from services.arm_control.step import base_in_world
from shared import kinematics
from shared.geometry import rotation_log
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from tests.conftest import wait_until

pytestmark = pytest.mark.integration


class Driver:
    """Publishes the coordinator's side of the arm's inputs, once per simulator tick, off the callback thread."""

    def __init__(self, bus, pose, target):
        self.bus = bus
        self.pose = pose
        self.target = target
        self.weights = (1.0, 0.0)  # (w_acquisition, w_retract)
        self.send_weights = True  # False: the coordinator's weights go silent
        self.ticks: queue.Queue = queue.Queue()
        self.last_tick = -1
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def on_clock(self, _key, msg):
        self.ticks.put((msg["tick"], msg["stamp"]))  # nothing but a hand-over in the callback

    def _run(self):
        while not self.stopping.is_set():
            try:
                tick, stamp = self.ticks.get(timeout=0.1)
            except queue.Empty:
                continue
            w_acq, w_ret = self.weights
            x, y, theta = self.pose
            pub = lambda key, msg: self.bus.publish(key, msg, stamp=stamp, tick=tick)  # noqa: E731
            pub("state/pose", {"x": x, "y": y, "theta": theta, "cov": np.eye(3) * 1e-4, "lines_matched": 4})
            pub("coord/plan", {"phase": "acquire" if w_acq > 0.5 else "retract", "task": 0, "platform_target": None,
                               "tool_target": self.target, "visual_servo": False})
            if self.send_weights:
                pub("coord/weights", {"w_mobile": 0.0, "w_acquisition": w_acq, "w_retract": w_ret})
            pub("cmd/wheels", {"u_left": 0.0, "u_right": 0.0})
            pub("cmd/gripper", {"close": False})
            self.last_tick = tick


def test_acquire_then_retract_through_the_simulator(bus, launch, collector):
    sc = load_scenario(DEFAULT_SCENARIO)
    home = np.asarray(sc.robot.arm_home, dtype=float)
    pose = np.asarray(sc.robot.start, dtype=float)  # the platform stays where it starts
    # a reachable goal: the offsets kept 0.2 rad inside the joint limits (the home has joint 4 near its limit)
    margin = kinematics.JOINT_LIMITS - 0.2
    q_goal = np.clip(home + np.array([0.3, -0.2, 0.2, -0.3, 0.1, -0.2, 0.1]), -margin, margin)
    target = base_in_world(pose) @ kinematics.tool_pose(q_goal)

    driver = Driver(bus, pose, target)
    bus.subscribe("clock", driver.on_clock)
    bus.subscribe("truth/state", collector)
    bus.subscribe("cmd/arm", collector)
    bus.subscribe("telemetry/arm_control/tool", collector)
    driver.thread.start()
    try:
        arm = launch("services.arm_control", "--time-mode", "lockstep", "--scenario", str(DEFAULT_SCENARIO))
        launch("sim", "--time-mode", "lockstep", "--scenario", str(DEFAULT_SCENARIO), "--camera-every", "0",
               "--wait-for", "arm_control", "--command-timeout", "1.0")

        def tool_error():
            truth = collector.last("truth/state")
            if truth is None:
                return None
            T = np.asarray(truth["tool_pose"])
            return (np.linalg.norm(T[:3, 3] - target[:3, 3]),
                    math.degrees(np.linalg.norm(rotation_log(target[:3, :3] @ T[:3, :3].T))))

        def reached():
            err = tool_error()
            return err is not None and err[0] < 0.005 and err[1] < 1.0

        wait_until(reached, timeout=90.0, what=f"tool at the target (arm log: {arm.log_path})")
        acquired_at = driver.last_tick

        driver.weights = (0.0, 1.0)

        def home_again():
            truth = collector.last("truth/state")
            return truth is not None and truth["tick"] > acquired_at and np.max(np.abs(np.asarray(truth["q"]) - home)) < 0.01

        wait_until(home_again, timeout=90.0, what="arm back home")
    finally:
        driver.stopping.set()
        driver.thread.join(2.0)

    truth = collector.last("truth/state")
    counters = truth["counters"]
    assert counters["arm_velocity_clips"] == 0
    assert counters["arm_accel_clips"] == 0
    assert counters["arm_position_clips"] == 0
    assert counters["arm_invalid_commands"] == 0
    assert not truth["collision"]
    commands = np.array([m["qd"] for m in collector.messages("cmd/arm")])
    assert np.all(np.abs(commands) <= kinematics.VELOCITY_LIMITS + 1e-6)
    telemetry = collector.messages("telemetry/arm_control/tool")
    assert any(t["mode"] == "acquire" for t in telemetry)
    assert all(t["ik_failures"] == 0 for t in telemetry)


def test_realtime_weights_going_silent_ramp_the_arm_to_a_stop(bus, launch, collector):
    sc = load_scenario(DEFAULT_SCENARIO)
    home = np.asarray(sc.robot.arm_home, dtype=float)
    pose = np.asarray(sc.robot.start, dtype=float)
    # A target far enough that the arm is still moving fast when the weights stop.
    margin = kinematics.JOINT_LIMITS - 0.2
    target = base_in_world(pose) @ kinematics.tool_pose(np.clip(home + np.array([0.8, -0.5, 0.6, -0.6, 0.4, -0.5, 0.4]), -margin, margin))
    driver = Driver(bus, pose, target)
    bus.subscribe("clock", driver.on_clock)
    bus.subscribe("cmd/arm", collector)
    bus.subscribe("telemetry/arm_control/tool", collector)
    driver.thread.start()
    try:
        launch("services.arm_control", "--time-mode", "realtime", "--scenario", str(DEFAULT_SCENARIO))
        launch("sim", "--time-mode", "realtime", "--scenario", str(DEFAULT_SCENARIO), "--camera-every", "0",
               "--wait-for", "arm_control")

        def moving():
            last = collector.last("cmd/arm")
            return last is not None and np.linalg.norm(last["qd"]) > 0.2

        wait_until(moving, timeout=60.0, what="the arm moving toward its target")
        silent_from = len(collector.messages("cmd/arm"))
        driver.send_weights = False

        def stopped():
            tele = collector.last("telemetry/arm_control/tool")
            last = collector.last("cmd/arm")
            return tele is not None and tele["reason"] == "weights_stale" and np.all(np.asarray(last["qd"]) == 0.0)

        wait_until(stopped, timeout=20.0, what="a ramped stop after the weights went silent")
    finally:
        driver.stopping.set()
        driver.thread.join(2.0)

    commands = np.array([m["qd"] for m in collector.messages("cmd/arm")])
    dt = 1.0 / 20.0  # the service's default realtime rate
    steps = np.abs(np.diff(commands[silent_from - 1:], axis=0))
    assert np.all(steps <= kinematics.ACCEL_LIMITS * dt + 1e-6), "the stop jumped instead of ramping"
    assert np.linalg.norm(commands[silent_from - 1]) > 0.2  # it really was moving when the weights stopped
