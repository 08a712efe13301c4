"""The grasp sequence on emulated hardware: servo, reach, close, lift with the arm, camera and gripper
each behind its own bridge, in real time over real Zenoh.

Processes: the kuka_fri bridge and the KRC emulator (FRI over UDP loopback), the camera bridge
reading the camera emulator's live image sequence with OpenCV, the schunk_pg70 bridge and the PG70
emulator (SMP over slcan on a pty), and the real perception, arm_control and coordinator services.
The world behind the devices is tests/bringup/world_standin.py: the base parked at the coordinator's
own stand point for the paper scenario's bottle, the camera image rendered from the arm's measured
joints, the gripper emulator told when the bottle is between its fingers, the bottle carried once
held. No simulator runs: every joint angle, frame and finger position the services see came
through a device protocol.
"""

from __future__ import annotations

import math
import re
import threading
import time

import numpy as np
import pytest

from services.camera.emulator import CameraEmulator
from services.coordinator import grasping
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from tests.bringup.world_standin import WorldStandIn
from tests.conftest import wait_until
from tests.kuka_fri.test_service import free_udp_port
from tests.sick_lms.emulator_process import EmulatorProcess

# Real time on a shared 2-core machine: the servo takes tens of seconds, start-up as long again.
pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(900)]

CAMERA_FPS = 15.0
GRASP_PHASES = ["approach", "servo", "reach", "close", "lift", "transport"]


def parked_scenario(tmp_path):
    """The paper scenario with the platform started (and parked) at the coordinator's stand point, facing the bottle."""
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.object(sc.tasks[0].pick)
    stand = np.asarray(sc.robot.start[:2], dtype=float)
    for _ in range(10):  # the stand point the coordinator picks from there is the same point
        nxt = grasping.stand_point(sc, bottle.position[:2], stand)
        if np.allclose(nxt, stand, atol=1e-9):
            break
        stand = nxt
    theta = math.atan2(bottle.position[1] - stand[1], bottle.position[0] - stand[0])
    text = re.sub(r"(?m)^start = .*$", f"start = [{stand[0]:.6f}, {stand[1]:.6f}, {theta:.6f}]", DEFAULT_SCENARIO.read_text(),
                  count=1)
    path = tmp_path / "parked-at-the-table.toml"
    path.write_text(text)
    return path, (float(stand[0]), float(stand[1]), theta), bottle.name


def test_servo_close_lift_with_arm_camera_and_gripper_emulated(bus, launch, tmp_path):
    path, pose, pick = parked_scenario(tmp_path)
    sc = load_scenario(path)
    alive, health, phases, gripper = {}, {}, [], {}
    lock = threading.Lock()
    bus.watch_liveliness("alive/*", lambda s, up: alive.__setitem__(s.split("/", 1)[1], up))
    for name in ("kuka_fri", "camera", "schunk_pg70", "coordinator"):
        bus.subscribe(f"health/{name}", lambda _k, m, name=name: health.__setitem__(name, m))

    stops: dict[str, int] = {}

    def on_plan(_k, plan) -> None:
        with lock:
            if plan.get("stop"):
                stops[plan.get("stop_reason", "")] = stops.get(plan.get("stop_reason", ""), 0) + 1
            if not phases or phases[-1][1] != plan["phase"]:
                phases.append((time.monotonic(), plan["phase"], plan.get("stop_reason") or ""))

    bus.subscribe("coord/plan", on_plan)
    markers: list[tuple[float, dict]] = []
    tools: list = []

    def on_marker(_k, m) -> None:
        markers.append((time.monotonic(), m))
        tools.append(None if world_ref[0] is None else world_ref[0].tool_pose())

    world_ref: list = [None]
    fri_log: list = []
    bus.subscribe("perception/marker", on_marker)
    bus.subscribe("health/kuka_fri", lambda _k, m: fri_log.append((time.monotonic(), m.get("hold_reason"), m.get("commands"))))
    gripper_log: list[tuple[float, float, object]] = []

    def on_gripper(_k, m) -> None:
        gripper.update(m)
        if not gripper_log or gripper_log[-1][2] != m.get("holding") or abs(gripper_log[-1][1] - m["opening"]) > 0.002:
            gripper_log.append((time.monotonic(), m["opening"], m.get("holding")))

    bus.subscribe("sensor/gripper", on_gripper)
    realtime = ("--time-mode", "realtime")
    fri_port = free_udp_port()
    launch("services.kuka_fri", *realtime, env={"MOBMAN_BIND": f"127.0.0.1:{fri_port}"})
    with EmulatorProcess("services.kuka_fri.emulator", "--remote", f"127.0.0.1:{fri_port}", "--mon-cycles", "200") as krc, \
            EmulatorProcess("services.schunk_pg70.emulator") as pg70:
        launch("services.schunk_pg70", *realtime, "--slcan-open-wait", "0.1", "--scenario", str(path),
               env={"MOBMAN_INTERFACE": "slcan", "MOBMAN_CHANNEL": pg70.address})
        with WorldStandIn(bus, sc, pose, pick, pg70) as world:
            world_ref[0] = world
            wait_until(lambda: world.tool_pose() is not None, 60, what="the arm's joints through the FRI bridge")
            t_bottle0 = world.object_base(pick)
            # 15 fps (the Fire-i's other rate): the emulator renders in this process, beside the world.
            with CameraEmulator(tmp_path / "frames", world, fps=CAMERA_FPS) as camera:
                launch("services.camera", *realtime, "--source", camera.pattern, "--fps", str(CAMERA_FPS),
                       "--frame-timeout", "1.0")
                for module in ("services.perception", "services.arm_control"):
                    launch(module, *realtime, "--scenario", str(path))
                launch("services.coordinator", *realtime, "--scenario", str(path),
                       "--watch", "perception,arm_control,kuka_fri,camera,schunk_pg70")
                wait_until(lambda: all(alive.get(n) for n in ("kuka_fri", "camera", "schunk_pg70", "perception",
                                                             "arm_control", "coordinator")), 180, what="every process alive")
                t0 = time.monotonic()

                def lifted_or_failed() -> bool:
                    with lock:
                        names = [p for _, p, _ in phases]
                    return "transport" in names or "done" in names

                wait_until(lifted_or_failed, 600, 0.2, what=f"the grasp sequence (phases so far: {phases})")
                time.sleep(1.0)  # the arm carries the bottle up and back
                bottle = world.object_base(pick)
                held = dict(gripper)
                fri, cam = health.get("kuka_fri", {}), health.get("camera", {})
                mouth_changes = world.mouth_changes
                mouth_log = list(world.mouth_log)
    with lock:
        seen = [(t - t0, p, why) for t, p, why in phases]
    print("phases (s after every process was alive):", [(round(t, 1), p) for t, p, _ in seen])
    names = [p for _, p, _ in seen]
    print("stops:", stops)
    print("fri:", [(round(t - t0, 1), h) for t, h, _ in fri_log[::5]])
    for (t, m), T in list(zip(markers, tools))[::15]:
        if T is not None:
            print(f"  tool {np.round(T[:3, 3], 3)}")
        if m.get("visible"):
            print(f"  marker {t - t0:6.1f} s  u {m['u']:6.1f}/{m.get('desired_u', 0):6.1f}  v {m['v']:6.1f}/{m.get('desired_v', 0):6.1f}  "
                  f"area {m['area']:6.0f}/{m.get('desired_area', 0):6.0f}  twist {np.round(m['twist'], 3)} aligned {m.get('aligned')}")
    print("gripper:", [(round(t - t0, 1), round(o, 4), h) for t, o, h in gripper_log])
    print("mouth:", [(round(t - t0, 1), i, round(d, 4)) for t, i, d in mouth_log])
    assert "done" not in names[:names.index("transport")] if "transport" in names else False, seen
    order = [p for p in names if p in GRASP_PHASES]
    first = [order.index(p) for p in GRASP_PHASES]  # each phase came, in the sequence's order
    assert first == sorted(first), order
    assert held.get("holding") == pick, held  # the PG70 emulator's fingers blocked on the bottle, reported by its bridge
    rise = float(bottle[2] - t_bottle0[2])
    print(f"bottle lifted {rise * 100:.1f} cm; gripper {held}; mouth changes {mouth_changes}; "
          f"FRI health {({k: fri.get(k) for k in ('device_lost', 'missing_frames', 'bad_datagrams')})}; "
          f"camera health {({k: cam.get(k) for k in ('frames_published', 'stalled', 'bad_frames')})}; "
          f"krc {krc.proc.returncode}")
    assert rise > 0.03, f"the bottle rose only {rise * 100:.1f} cm"
    assert fri.get("device_lost") == 0 and cam.get("stalled") == 0 and cam.get("frames_published", 0) > 100
