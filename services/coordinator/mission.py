"""Task sequencing: which targets the behaviours get, phase by phase. Pure, no I/O.

For each task of the scenario (docs/scenarios.md: approach, acquire, grasp,
retract, approach the place, place, next):

    approach  platform → stand point of the object; tool → pre-grasp pose
    servo     the visual servo aligns the tool with the marker (§V-A)
    reach     the tool moves the stand-off forward, onto the grasp point
    close     the gripper closes; the grasp must hold
    lift      the tool lifts the object a little
    transport platform → stand point of the place; tool → place pose
              (the top level retracts the arm first, Eq. 6-7, then drives)
    release   the gripper opens
    withdraw  the tool backs off the placed object; then the next task
    done      no target: the arm retracts and the platform stays

The top-level weights (Eq. 3-7) come from the distance to the platform target
alone; the phases only choose the targets, as in the paper (§V-B: "a new
target is given"). A marker that is never seen, a servo that does not
converge, or a grasp that does not hold is retried ``max_retries`` times; then
the task is reported failed and the mission goes on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from services.coordinator import grasping
from shared import robot
from shared.scenario import Scenario

# Tolerances and time limits of the phases (simulated seconds); see docs/coordinator.md.
ACQUIRED_WEIGHT = 0.7  # |w_acquisition| above this: the arm is acting on its target
PREGRASP_TOL = (0.03, 0.12)  # m, rad: close enough to the pre-grasp to look for the marker
PLACE_TOL = (0.015, 0.08)  # m, rad
PLACE_SETTLED_TOL = (0.04, 0.12)  # m, rad: this close and no longer moving also counts
SETTLED_S = 1.5  # s without moving more than SETTLED_MOTION
SETTLED_MOTION = 0.003  # m
REACH_TOL = 0.006  # m
LIFT_TOL = 0.012  # m
MARKER_UNSEEN_S = 4.0  # at the pre-grasp without a marker this long: retry
MARKER_LOST_S = 2.0  # marker gone this long during the servo: retry
ALIGNED_HOLD_S = 0.5  # aligned this long before reaching in
SERVO_TIMEOUT_S = 25.0
REACH_TIMEOUT_S = 6.0
CLOSE_TIMEOUT_S = 3.0
LIFT_TIMEOUT_S = 4.0
RELEASE_OPEN_FRACTION = 0.8
RELEASE_TIMEOUT_S = 3.0
WITHDRAW_TIMEOUT_S = 4.0
MAX_RETRIES = 2


class Observation(NamedTuple):
    """What the coordinator knows at one tick.

    t [s] sim time; pose (3,) estimated x, y, theta; tool (4,4) tool pose in the
    world from FK and the estimated pose; opening [m]; holding: object name or None;
    marker_visible, marker_aligned from perception/marker.
    """

    t: float
    pose: np.ndarray
    tool: np.ndarray
    opening: float
    holding: str | None
    marker_visible: bool
    marker_aligned: bool
    w_acquisition: float


class Plan(NamedTuple):
    """What the coordinator asks for at one tick (published on coord/plan and cmd/gripper)."""

    phase: str
    task: int | None
    platform_target: np.ndarray | None
    tool_target: np.ndarray | None
    visual_servo: bool
    gripper_close: bool
    target_present: bool


@dataclass
class TaskRecord:
    pick: str
    picked: bool = False
    placed: bool = False
    failed: str | None = None
    retries: int = 0
    t_picked_s: float | None = None
    t_placed_s: float | None = None


@dataclass
class Mission:
    scenario: Scenario
    max_retries: int = MAX_RETRIES
    task: int = 0
    phase: str = "approach"
    records: list[TaskRecord] = field(default_factory=list)
    _entered: float = 0.0
    _marker_seen_at: float | None = None
    _aligned_since: float | None = None
    _unseen_since: float | None = None
    _stand: np.ndarray | None = None
    _tool_target: np.ndarray | None = None
    _grasp: np.ndarray | None = None
    _pregrasp: np.ndarray | None = None
    _place_stand: np.ndarray | None = None
    _place: np.ndarray | None = None
    _close: bool = False
    _started: bool = False
    _settle_ref: tuple[float, np.ndarray] | None = None

    def __post_init__(self):
        self.records = [TaskRecord(t.pick) for t in self.scenario.tasks]
        if not self.records:
            self.phase = "done"

    # -- helpers -------------------------------------------------------------
    def _enter(self, phase: str, t: float) -> None:
        self.phase = phase
        self._entered = t
        self._aligned_since = None
        self._unseen_since = None

    def _since(self, t: float) -> float:
        return t - self._entered

    def _object(self):
        return self.scenario.object(self.scenario.tasks[self.task].pick)

    def _grasp_height(self) -> float:
        return robot.marker_height(self._object().height)

    def _plan_pick(self, obs: Observation) -> None:
        obj = self._object()
        grasp_point = obj.position + np.array([0.0, 0.0, self._grasp_height()])
        self._stand = grasping.stand_point(self.scenario, obj.position[:2], obs.pose[:2])
        self._grasp = grasping.grasp_pose(grasp_point, self._stand)
        self._pregrasp = grasping.pregrasp_pose(self._grasp)
        self._tool_target = self._pregrasp
        self._close = False

    def _plan_place(self, obs: Observation) -> None:
        place = self.scenario.tasks[self.task].place
        self._place_stand = grasping.stand_point(self.scenario, place[:2], obs.pose[:2])
        self._place = grasping.place_pose(place, self._grasp_height(), self._place_stand)
        self._tool_target = self._place

    def _retry(self, obs: Observation, why: str) -> None:
        rec = self.records[self.task]
        rec.retries += 1
        if rec.retries > self.max_retries:
            rec.failed = why
            self._next_task(obs)
            return
        self._plan_pick(obs)
        self._enter("approach", obs.t)

    def _next_task(self, obs: Observation) -> None:
        self.task += 1
        self._close = False
        if self.task >= len(self.scenario.tasks):
            self._enter("done", obs.t)
            return
        self._plan_pick(obs)
        self._enter("approach", obs.t)

    # -- the step -----------------------------------------------------------
    def update(self, obs: Observation) -> Plan:
        if not self._started and self.phase != "done":
            self._started = True
            self._plan_pick(obs)
            self._enter("approach", obs.t)
        if obs.marker_visible:
            self._marker_seen_at = obs.t
        getattr(self, f"_phase_{self.phase}")(obs)
        return self.plan()

    def plan(self) -> Plan:
        if self.phase == "done":
            return Plan("done", None, None, None, False, False, False)
        transport = self.phase in ("transport", "release", "withdraw")
        platform_target = self._place_stand if transport else self._stand
        return Plan(self.phase, self.task, platform_target, self._tool_target, self.phase == "servo", self._close, True)

    def _acquired(self, obs: Observation, target: np.ndarray, tol: tuple[float, float]) -> bool:
        dp, dr = grasping.pose_distance(obs.tool, target)
        return abs(obs.w_acquisition) >= ACQUIRED_WEIGHT and dp <= tol[0] and dr <= tol[1]

    def _settled_near(self, obs: Observation, target: np.ndarray, tol: tuple[float, float]) -> bool:
        """Within ``tol`` and still for SETTLED_S: the arm has come as close as it will."""
        if not self._acquired(obs, target, tol):
            self._settle_ref = None
            return False
        p = obs.tool[:3, 3]
        if self._settle_ref is None or np.linalg.norm(p - self._settle_ref[1]) > SETTLED_MOTION:
            self._settle_ref = (obs.t, p.copy())
            return False
        return obs.t - self._settle_ref[0] >= SETTLED_S

    def _phase_approach(self, obs: Observation) -> None:
        if not self._acquired(obs, self._pregrasp, PREGRASP_TOL):
            self._unseen_since = None
            return
        if obs.marker_visible:
            self._enter("servo", obs.t)
            return
        if self._unseen_since is None:
            self._unseen_since = obs.t
        elif obs.t - self._unseen_since >= MARKER_UNSEEN_S:
            self._retry(obs, "marker never seen")

    def _phase_servo(self, obs: Observation) -> None:
        if self._marker_seen_at is None or obs.t - self._marker_seen_at >= MARKER_LOST_S:
            self._retry(obs, "marker lost during the visual servo")
            return
        if obs.marker_visible and obs.marker_aligned:
            if self._aligned_since is None:
                self._aligned_since = obs.t
            elif obs.t - self._aligned_since >= ALIGNED_HOLD_S:
                self._tool_target = grasping.offset_along_approach(obs.tool, robot.PREGRASP_STANDOFF)
                self._enter("reach", obs.t)
                return
        else:
            self._aligned_since = None
        if self._since(obs.t) >= SERVO_TIMEOUT_S:
            self._retry(obs, "visual servo did not converge")

    def _phase_reach(self, obs: Observation) -> None:
        dp, _ = grasping.pose_distance(obs.tool, self._tool_target)
        if dp <= REACH_TOL or self._since(obs.t) >= REACH_TIMEOUT_S:
            self._close = True
            self._enter("close", obs.t)

    def _phase_close(self, obs: Observation) -> None:
        rec = self.records[self.task]
        if obs.holding == rec.pick:
            rec.picked, rec.t_picked_s = True, obs.t
            self._tool_target = grasping.lifted(self._tool_target)
            self._enter("lift", obs.t)
        elif self._since(obs.t) >= CLOSE_TIMEOUT_S:
            self._close = False
            self._retry(obs, "grasp did not hold")

    def _phase_lift(self, obs: Observation) -> None:
        dp, _ = grasping.pose_distance(obs.tool, self._tool_target)
        if dp <= LIFT_TOL or self._since(obs.t) >= LIFT_TIMEOUT_S:
            self._plan_place(obs)
            self._enter("transport", obs.t)

    def _phase_transport(self, obs: Observation) -> None:
        rec = self.records[self.task]
        if obs.holding != rec.pick:
            rec.failed = "object dropped during transport"
            self._close = False
            self._next_task(obs)
            return
        if self._acquired(obs, self._place, PLACE_TOL) or self._settled_near(obs, self._place, PLACE_SETTLED_TOL):
            self._close = False
            self._enter("release", obs.t)

    def _phase_release(self, obs: Observation) -> None:
        opened = obs.opening >= RELEASE_OPEN_FRACTION * robot.GRIPPER_MAX_OPENING and obs.holding is None
        if opened or self._since(obs.t) >= RELEASE_TIMEOUT_S:
            rec = self.records[self.task]
            rec.placed = obs.holding is None
            rec.t_placed_s = obs.t
            self._tool_target = grasping.offset_along_approach(self._place, -1.5 * robot.PREGRASP_STANDOFF)
            self._enter("withdraw", obs.t)

    def _phase_withdraw(self, obs: Observation) -> None:
        dp, _ = grasping.pose_distance(obs.tool, self._tool_target)
        if dp <= LIFT_TOL or self._since(obs.t) >= WITHDRAW_TIMEOUT_S:
            self._next_task(obs)

    def _phase_done(self, obs: Observation) -> None:
        pass

    @property
    def finished(self) -> bool:
        return self.phase == "done"
