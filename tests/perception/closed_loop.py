"""The visual-servo closed loop over real Zenoh: sim + arm_control + perception, lockstep.

Used by tests/perception/test_closed_loop.py and tests/bench/bench_perception.py.

The test process stands in for the coordinator and localization: every tick it publishes
``coord/plan`` (``visual_servo`` true, ``tool_target`` = the *start* pose, so without the
camera the arm would just hold still there), ``coord/weights`` (acquisition on), ``state/pose``
(the true pose from ``truth/state``), zero ``cmd/wheels`` and an open ``cmd/gripper``. The arm
starts (scenario ``arm_home``, solved by IK) with the tool 5 cm lateral and 10 cm back from the
pre-grasp pose of the paper scenario's bottle. Alignment is measured from ``truth/state``: the
marker centre expressed in the true tool frame must lie on the tool z axis (lateral) at
``PREGRASP_STANDOFF`` (depth).
"""

from __future__ import annotations

import queue
import re
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared.marker_geometry import marker_centre, pregrasp_tool_pose
from shared import kinematics, robot
from shared.bus import Bus, BusSettings
from shared.geometry import invert, pose_error
from shared.scenario import DEFAULT_SCENARIO, load_scenario

# Platform this far before the grasp point (approach along +x). The start, pre-grasp and grasp poses
# (tool horizontal at 0.875 m) need the wrist >= 0.395 m from the shoulder (LWR joint 4 <= 120 deg):
# 0.95 m reaches all three; 0.62 m (services/coordinator STAND_DISTANCE) reaches none of them.
STAND_DISTANCE = 0.95  # m
START_OFFSET_TOOL = np.array([0.0, 0.05, -0.10])  # tool frame: 5 cm lateral (y), 10 cm back (z)
LATERAL_TOL = 0.005  # m
DEPTH_TOL = 0.01  # m


@dataclass
class ClosedLoopResult:
    converged: bool
    sim_time_s: float  # first time from which the alignment stayed within tolerance
    wall_time_s: float
    final_lateral_m: float
    final_depth_m: float
    aligned_reported: bool  # perception said aligned at the end
    ticks: int
    history: list[tuple[float, float, float]] = field(default_factory=list)  # (t, lateral, depth)


def solve_arm_home(T_base_tool: np.ndarray, seeds) -> np.ndarray:
    """Joint angles (7,) putting the tool at T_base_tool (damped least squares; test set-up only)."""
    best = np.inf
    for q0 in seeds:
        q = np.array(q0, dtype=float)
        for _ in range(400):
            T, J = kinematics.tool_pose_and_jacobian(q)
            err = pose_error(T, T_base_tool)
            best = min(best, float(np.linalg.norm(err)))
            if np.linalg.norm(err) < 1e-7:
                return q
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-3 * np.eye(6), err)
            step = float(np.max(np.abs(dq)))
            q = np.clip(q + dq * min(1.0, 0.2 / max(step, 1e-12)), -0.95 * kinematics.JOINT_LIMITS,
                        0.95 * kinematics.JOINT_LIMITS)
    raise RuntimeError(f"IK for the start pose did not converge (best error {best:.2e})")


def make_scenario(directory: Path) -> tuple[Path, np.ndarray]:
    """A copy of the paper scenario with the platform at the stand point and the arm at the start pose.

    Returns the file and the start tool pose (4, 4, world).
    """
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.object(sc.tasks[0].pick)
    goal = pregrasp_tool_pose(marker_centre(bottle.position, bottle.height), 0.0)
    start = goal.copy()
    start[:3, 3] += goal[:3, :3] @ START_OFFSET_TOOL
    grasp = marker_centre(bottle.position, bottle.height)
    stand = np.array([grasp[0] - STAND_DISTANCE, grasp[1], 0.0])
    T_world_base = robot.platform_to_world(*stand) @ robot.arm_base_in_platform()
    seeds = [sc.robot.arm_home, [0.0, 0.8, 0.0, -1.2, 0.0, 1.0, 0.0], [0.0, -0.8, 0.0, 1.2, 0.0, -1.0, 0.0],
             [0.3, 1.0, -0.3, -1.5, 1.0, 1.0, 0.5]]
    q = solve_arm_home(invert(T_world_base) @ start, seeds)
    text = DEFAULT_SCENARIO.read_text()
    text = re.sub(r"(?m)^start = .*$", f"start = [{stand[0]:.4f}, {stand[1]:.4f}, 0.0]", text, count=1)
    text = re.sub(r"(?m)^arm_home = .*$", "arm_home = [" + ", ".join(f"{v:.9f}" for v in q) + "]", text, count=1)
    path = directory / "servo-start.toml"
    path.write_text(text)
    load_scenario(path)  # refuse early if the edit broke it
    return path, start


def alignment_error(truth: dict, bottle) -> tuple[float, float]:
    """(lateral, depth) error [m] of the true tool against the marker: centre on the tool axis at the standoff."""
    T_tool = np.asarray(truth["tool_pose"], dtype=float).reshape(4, 4)
    base = np.asarray(truth["objects"][bottle.name], dtype=float)
    c_tool = invert(T_tool) @ np.append(marker_centre(base, bottle.height), 1.0)
    return float(np.hypot(c_tool[0], c_tool[1])), float(c_tool[2] - robot.PREGRASP_STANDOFF)


class Driver:
    """Plays coordinator and localization for the chain. Subscribe (construct) before the sim starts."""

    def __init__(self, bus: Bus, start_tool: np.ndarray):
        sc = load_scenario(DEFAULT_SCENARIO)
        self.bus = bus
        self.start_tool = start_tool
        self.bottle = sc.object(sc.tasks[0].pick)
        self.clocks: queue.Queue = queue.Queue()
        self.truths: dict[int, dict] = {}
        self.markers: dict[int, dict] = {}
        self.lock = threading.Lock()
        bus.subscribe("clock", lambda _k, m: self.clocks.put(m))
        bus.subscribe("truth/state", self._store(self.truths))
        bus.subscribe("perception/marker", self._store(self.markers))

    def _store(self, into: dict):
        def callback(_key, msg):
            with self.lock:
                into[msg["tick"]] = msg

        return callback

    def _truth(self, tick: int, timeout: float = 5.0) -> dict | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                truth = self.truths.get(tick)
            if truth is not None:
                return truth
            time.sleep(0.001)
        return None

    def run(self, max_sim_s: float = 12.0, hold_s: float = 1.0, wall_timeout_s: float = 240.0) -> ClosedLoopResult:
        """Answer every tick until the alignment has held for hold_s, or max_sim_s."""
        history: list[tuple[float, float, float]] = []
        t_wall0 = time.monotonic()
        inside_since = None
        last_tick = 0
        while time.monotonic() - t_wall0 < wall_timeout_s:
            try:
                clock = self.clocks.get(timeout=5.0)
            except queue.Empty:
                continue
            tick, stamp = clock["tick"], clock["stamp"]
            truth = self._truth(tick)
            if truth is None:
                continue
            pose = {"x": truth["x"], "y": truth["y"], "theta": truth["theta"], "cov": np.eye(3) * 1e-6,
                    "lines_matched": 4}
            plan = {"phase": "servo", "task": 0, "platform_target": None, "tool_target": self.start_tool,
                    "visual_servo": True}
            weights = {"w_mobile": 0.0, "w_acquisition": 1.0, "w_retract": 0.0}
            for key, msg in (("state/pose", pose), ("coord/plan", plan), ("coord/weights", weights),
                             ("cmd/wheels", {"u_left": 0.0, "u_right": 0.0}), ("cmd/gripper", {"close": False})):
                self.bus.publish(key, msg, stamp=stamp, tick=tick)
            lateral, depth = alignment_error(truth, self.bottle)
            history.append((stamp, lateral, depth))
            last_tick = tick
            if lateral < LATERAL_TOL and abs(depth) < DEPTH_TOL:
                inside_since = stamp if inside_since is None else inside_since
            else:
                inside_since = None
            if (inside_since is not None and stamp - inside_since >= hold_s) or stamp >= max_sim_s:
                break
        wall = time.monotonic() - t_wall0
        time.sleep(0.2)  # let the marker of the last tick arrive
        with self.lock:
            marker = self.markers.get(last_tick) or (self.markers[max(self.markers)] if self.markers else None)
        final_lateral, final_depth = (history[-1][1], history[-1][2]) if history else (np.inf, np.inf)
        converged = inside_since is not None
        return ClosedLoopResult(converged, float(inside_since) if converged else float("inf"), wall, final_lateral,
                                final_depth, bool(marker and marker.get("aligned")), len(history), history)


def chain_args(scenario: Path) -> dict[str, list[str]]:
    """Command lines of the three services of the chain (lockstep)."""
    lockstep = ["--time-mode", "lockstep", "--lockstep-timeout", "3.0"]
    return {
        "services.perception": [*lockstep, "--scenario", str(scenario)],
        "services.arm_control": [*lockstep, "--scenario", str(scenario)],
        "sim": ["--time-mode", "lockstep", "--scenario", str(scenario), "--command-timeout", "5.0",
                "--wait-for", "perception,arm_control"],
    }


def run_closed_loop(seed: int = 0) -> ClosedLoopResult:
    """Stand-alone run (for the benchmark): own router, the three services, then ``drive``."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from tests.conftest import Process, Router, client_env

    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        router = Router(tmp_path)
        robot_name = f"bench{seed}{int(time.time() * 1000) % 100000}"
        procs = []
        try:
            scenario, start = make_scenario(tmp_path)
            with Bus(BusSettings(robot=robot_name, mode="client", connect=[router.endpoint]), name="bench") as bus:
                driver = Driver(bus, start)
                for i, (module, args) in enumerate(chain_args(scenario).items()):
                    if module == "sim":
                        args = [*args, "--seed", str(seed)]
                    procs.append(Process([sys.executable, "-m", module, *args], client_env(router, robot_name),
                                         tmp_path / f"{module}-{i}.log"))
                return driver.run()
        finally:
            for p in reversed(procs):
                p.stop()
            router.stop()
