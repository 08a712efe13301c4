"""The physical world behind emulated devices: a parked base, a table with the bottle, and the arm's real joints.

What the simulator is to the whole robot, this is to the device emulators of a hardware dry run
(tests/bringup/test_grasp_emulated.py): it is the far side of the devices, not one of our services.

* It follows ``sensor/joints`` (published by the kuka_fri bridge from the KRC emulator's measured
  position, i.e. the arm as it really stands) and puts the tool in the world with the base parked
  at a known pose (``robot`` frames of shared/robot.py, the simulator's arm model).
* It is the camera emulator's source: the simulator's own renderer (sim/camera.py) draws the view
  from the camera on that tool, objects where they are now.
* It tells the PG70 emulator what is between its fingers (``object <mm>`` / ``object none``), by the
  simulator's own grasp rule (sim/gripper.py ``between_fingers``), so the fingers block on the bottle
  only when it is really in the gripper's mouth.
* While the gripper bridge reports the bottle held, the bottle moves rigidly with the tool.
* The base is parked and known: it publishes ``state/pose`` at 20 Hz (no laser, no wheels here).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from shared import robot
from shared.scenario import Scenario
from sim import arm as arm_model
from sim import gripper as gripper_model
from sim.camera import render_camera


class WorldStandIn:
    def __init__(self, bus, scenario: Scenario, pose: tuple[float, float, float], pick: str, gripper_emulator,
                 width: int = 320, height: int = 240) -> None:
        from services.camera.emulator import _model

        self.bus = bus
        self.scenario = scenario
        self.pose = pose
        self.pick = scenario.object(pick)
        self.gripper_emulator = gripper_emulator
        self.model = _model(width, height)
        self.rng = np.random.default_rng(3)
        self.objects = {o.name: np.asarray(o.position, dtype=float) for o in scenario.objects}
        self.lock = threading.Lock()
        self.q: np.ndarray | None = None
        self.held_offset: np.ndarray | None = None
        self.in_mouth: bool | None = None
        self.mouth_changes = 0
        self.mouth_log: list[tuple[float, bool, float]] = []  # (time, in the mouth, tcp-to-axis distance m)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        bus.subscribe("sensor/joints", self._on_joints)
        bus.subscribe("sensor/gripper", self._on_gripper)

    # --- the world's state ---------------------------------------------------------------------
    def tool_pose(self) -> np.ndarray | None:
        with self.lock:
            q = self.q
        return None if q is None else arm_model.tool_in_world(*self.pose, q)

    def object_base(self, name: str) -> np.ndarray:
        with self.lock:
            return self.objects[name].copy()

    def _on_joints(self, _key, msg: dict) -> None:
        q = np.asarray(msg["q"], dtype=float)
        T = arm_model.tool_in_world(*self.pose, q)
        with self.lock:
            self.q = q
            if self.held_offset is not None:
                self.objects[self.pick.name] = gripper_model.held_object_base(T, self.held_offset)

    def _on_gripper(self, _key, msg: dict) -> None:
        T = self.tool_pose()
        if T is None:
            return
        with self.lock:
            if msg.get("holding") == self.pick.name and self.held_offset is None:
                base = self.objects[self.pick.name]
                self.held_offset = (np.linalg.inv(T) @ np.append(base, 1.0))[:3]
            elif msg.get("holding") is None and self.held_offset is not None and msg.get("opening", 0.0) > 2 * self.pick.radius:
                self.held_offset = None  # released (it would fall; this dry run ends at the lift)

    # --- the camera emulator's source ----------------------------------------------------------
    def next_frame(self) -> np.ndarray | None:
        T = self.tool_pose()
        if T is None:
            return None
        with self.lock:
            objects = {k: v.copy() for k, v in self.objects.items()}
        return render_camera(self.scenario, objects, T @ robot.camera_in_tool(), self.rng, model=self.model)

    # --- threads: the gripper's mouth and the parked base's pose ----------------------------------
    def _mouth_loop(self) -> None:
        while not self._stop.wait(0.02):
            T = self.tool_pose()
            if T is None:
                continue
            obj = gripper_model.Graspable(self.object_base(self.pick.name), self.pick.radius, self.pick.height)
            inside = self.held_offset is not None or gripper_model.between_fingers(T, obj)
            if inside != self.in_mouth:
                self.mouth_log.append((time.monotonic(), inside, float(np.linalg.norm(T[:2, 3] - obj.base[:2]))))
                width_mm = 2000.0 * self.pick.radius
                self.gripper_emulator.send(f"object {width_mm:.1f}" if inside else "object none")
                self.in_mouth = inside
                self.mouth_changes += 1

    def _pose_loop(self) -> None:
        x, y, theta = self.pose
        while not self._stop.wait(0.05):
            self.bus.publish("state/pose", {"x": x, "y": y, "theta": theta, "cov": np.eye(3) * 1e-6,
                                            "lines_matched": 4, "tracking": True})

    def start(self) -> WorldStandIn:
        for target in (self._mouth_loop, self._pose_loop):
            t = threading.Thread(target=target, daemon=True, name=target.__name__)
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(5)

    def __enter__(self) -> WorldStandIn:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
