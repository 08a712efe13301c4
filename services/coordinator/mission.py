"""Task sequencing: which targets the behaviours get, phase by phase. Pure, no I/O.

For each task of the scenario (docs/scenarios.md: approach, acquire, grasp,
retract, approach the place, place, next):

    approach  platform → stand point of the object; tool → pre-grasp pose
    servo     the visual servo aligns the tool with the marker (§V-A)
    reach     the tool moves the stand-off forward, onto the grasp point
    close     the gripper closes; the grasp must hold
    lift      the tool lifts the object a little and draws it back off its surface
    transport platform → stand point of the place; tool → the object held
              PLACE_HOVER over the place (the top level retracts the arm
              first, Eq. 6-7, then drives)
    lower     the tool lowers the object onto the surface until its base is
              PLACE_SET_DOWN over the place or it stops descending (contact)
    release   the gripper opens
    withdraw  the tool backs off the placed object, rising; then the next task
    done      no target: the arm retracts and the platform stays

The top-level weights (Eq. 3-7) come from the distance to the platform target
alone; the phases only choose the targets, as in the paper (§V-B: "a new
target is given"). No phase waits forever: every phase has a time-out, and
approach and transport (the long ones) also a progress check (the platform's
distance to its stand point plus the tool's to its target must shrink by
PROGRESS_STEP every STALL_S). A marker that is never seen, a servo that does
not converge, a grasp that does not hold or an approach that stalls is
retried ``max_retries`` times from a different stand point; a place that
stalls is retried from a different place stand point. Then the task is
reported failed with a code (``TaskRecord.failure``, docs/coordinator.md) and
the mission goes on. Every phase change is recorded with its reason
(``Mission.transitions``; the service logs them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from services.coordinator import grasping
from shared import robot
from shared.geometry import invert, wrap_angle
from shared.planning import GridMap, grid_from_scenario, travel_distances
from shared.scenario import Scenario

# Tolerances and time limits of the phases (simulated seconds); see docs/coordinator.md.
ACQUIRED_WEIGHT = 0.7  # |w_acquisition| above this: the arm is acting on its target
PREGRASP_TOL = (0.03, 0.12)  # m, rad: close enough to the pre-grasp to look for the marker
PLACE_TOL = (0.015, 0.08)  # m, rad
PLACE_SETTLED_TOL = (0.04, 0.12)  # m, rad: this close and no longer moving also counts
SETTLED_S = 1.5  # s without moving more than SETTLED_MOTION
SETTLED_MOTION = 0.003  # m
# The set-down waits for the base to stand: still within BASE_STILL_MOTION (m, rad) for BASE_STILL_S.
# The hover pose can be reached while Mobile is still on and the base creeps round the place
# surface's repellor (household-s2-0005: lowered from a moving base, twice stuck 5 cm over the place).
BASE_STILL_S = 0.5  # s
BASE_STILL_MOTION = (0.005, 0.01)  # m, rad: under 1 cm/s and 1.1 deg/s
REACH_TOL = 0.006  # m
LIFT_TOL = 0.012  # m
MARKER_UNSEEN_S = 4.0  # at the pre-grasp without a marker this long: retry
MARKER_LOST_S = 2.0  # marker gone this long during the servo: retry
ALIGNED_HOLD_S = 0.5  # aligned this long before reaching in
SERVO_TIMEOUT_S = 25.0
REACH_TIMEOUT_S = 6.0
CLOSE_TIMEOUT_S = 3.0
LIFT_TIMEOUT_S = 6.0
RELEASE_OPEN_FRACTION = 0.8
RELEASE_TIMEOUT_S = 3.0
WITHDRAW_TIMEOUT_S = 4.0
LOWER_TIMEOUT_S = 8.0
# m: the gripper opens only this close to the set-down height (reached, or stopped there by contact);
# stopped or timed out higher, the arm cannot get the object down from here: the place is tried from
# another stand point instead of dropping the object from height
RELEASE_HEIGHT_MAX = 0.025
LOWER_TOL = 0.006  # m, the set-down pose is reached
NEIGHBOUR_BACKOFF = 0.30  # m, with another object this close on the surface the lifted object is drawn back beyond the edge
NEIGHBOUR_CLEARANCE = 0.02  # m, and lifted until its base is this far over the tallest of them
BASE_SHIFT_MAX = 0.05  # m, the largest correction of the set-down pose toward the held base's place (one tick)
APPROACH_TIMEOUT_S = 120.0  # drive to the stand point and bring the tool to the pre-grasp
TRANSPORT_TIMEOUT_S = 150.0  # retract, drive to the place stand point, bring the object over the place
ARRIVED_W_MOBILE = 0.5  # the platform has arrived once the Mobile weight is below this
ROUTE_TARGET_TOL = 0.02  # m: plan/route's target is the platform target of the plan (it comes one tick late)
STALL_S = 20.0  # approach / transport: no progress this long is a stall (a person may block the way a while)
PROGRESS_STEP = 0.02  # m, what counts as progress in STALL_S
MAX_RETRIES = 2

# TaskRecord.failure codes (docs/coordinator.md, docs/outputs.md tasks[].failure)
MARKER_NOT_SEEN = "marker_not_seen"
MARKER_LOST = "marker_lost"
SERVO_TIMEOUT = "timeout"
GRASP_MISSED = "grasp_missed"
GRASP_SLIPPED = "grasp_slipped"
UNREACHABLE = "unreachable_stand_point"
APPROACH_STALLED = "timeout"
PLACE_BLOCKED = "place_blocked"
NO_GRASP = "no_grasp"  # too short for a side grasp, and there is no top grasp (docs/arm.md §7)
# m: the lowest side grasp over the surface; lower, the wrist capsule (0.055 m) meets the surface
SIDE_GRASP_LOWEST = 0.06
ROUTE_UNREACHABLE = "unreachable"  # the route layer (plan/route) finds no way to the platform target


class Observation(NamedTuple):
    """What the coordinator knows at one tick.

    t [s] sim time; pose (3,) estimated x, y, theta; tool (4,4) tool pose in the
    world from FK and the estimated pose; opening [m]; holding: object name or None;
    marker_visible, marker_aligned from perception/marker; q (7,) joint angles, or None.
    """

    t: float
    pose: np.ndarray
    tool: np.ndarray
    opening: float
    holding: str | None
    marker_visible: bool
    marker_aligned: bool
    w_acquisition: float
    # plan/route (platform control's route layer): the platform target it cannot reach, or None
    unreachable_target: np.ndarray | None = None
    q: np.ndarray | None = None
    # plan/route while it follows a route: (its target, the route's length left from the pose), or None
    route_left: tuple[np.ndarray, float] | None = None
    w_mobile: float = 0.0  # the Mobile weight: the platform has arrived when it is off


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
    """How a task went. failed: why it failed (text) or None; failure: the code (see above);
    attempts: pick attempts started (1 + retries); place_attempts: place stand points tried."""

    pick: str
    picked: bool = False
    placed: bool = False
    failed: str | None = None
    failure: str | None = None
    retries: int = 0
    attempts: int = 0
    place_attempts: int = 0
    t_picked_s: float | None = None
    t_placed_s: float | None = None
    t_arrived_s: float | None = None  # first time the tool reached the pre-grasp (the platform has arrived)


class Transition(NamedTuple):
    """A phase change: time [s], task index, from and to phase, why."""

    t: float
    task: int
    old: str
    new: str
    reason: str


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
    _place: np.ndarray | None = None  # the hover pose over the place (transport's target)
    _set_down: np.ndarray | None = None  # the pose that sets the object on the surface (lower's target)
    _close: bool = False
    _backed_off: bool = False
    _held_offset: np.ndarray | None = None  # (4,) the held base in the tool frame, measured at the grasp
    _started: bool = False
    _settle_ref: tuple[float, np.ndarray] | None = None
    _base_ref: tuple[float, np.ndarray] | None = None  # (time, pose) the base last moved from
    # stand points by the length of the way there over the route planner's map (False: by the
    # straight line, as before the route layer)
    stand_by_travel: bool = True
    _grid: GridMap | None = None
    _progress: tuple[float, float] | None = None  # (time of the last progress, best measure so far)
    _tried_stands: list[np.ndarray] = field(default_factory=list)
    _tried_place_stands: list[np.ndarray] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)

    def __post_init__(self):
        self.records = [TaskRecord(t.pick) for t in self.scenario.tasks]
        if not self.records:
            self.phase = "done"
        if self.stand_by_travel:
            # built here, not in a control tick: the first search also builds the map's graph
            self._grid = grid_from_scenario(self.scenario)
            travel_distances(self._grid, self.scenario.robot.start[:2])

    def _stand_point(self, target_xy, obs: Observation, avoid=(), directions=None) -> np.ndarray:
        """grasping.stand_point, by the way there over the planner's map when stand_by_travel;
        ``avoid``: the stand points already tried for this task; ``directions``: the approach
        headings allowed (a box's faces). Raises grasping.NoStandPoint."""
        if self._grid is None:
            return grasping.stand_point(self.scenario, target_xy, obs.pose[:2], avoid=avoid, directions=directions)
        grid = self._grid
        dist = travel_distances(grid, obs.pose[:2])
        return grasping.stand_point(self.scenario, target_xy, obs.pose[:2], avoid=avoid, travel=lambda p: dist[grid.cell(p)],
                                    directions=directions)

    # -- helpers -------------------------------------------------------------
    def _enter(self, phase: str, t: float, reason: str) -> None:
        task = min(self.task, len(self.records) - 1)  # "done" is logged under the last task
        self.transitions.append(Transition(t, task, self.phase, phase, reason))
        self.phase = phase
        self._entered = t
        self._aligned_since = None
        self._unseen_since = None
        self._progress = None
        self._settle_ref = None
        self._base_ref = None

    def _base_still(self, obs: Observation) -> bool:
        """The base has not moved more than BASE_STILL_MOTION for BASE_STILL_S."""
        ref = self._base_ref
        moved = ref is None or (float(np.linalg.norm(obs.pose[:2] - ref[1][:2])) > BASE_STILL_MOTION[0]
                                or abs(wrap_angle(float(obs.pose[2] - ref[1][2]))) > BASE_STILL_MOTION[1])
        if moved:
            self._base_ref = (obs.t, np.array(obs.pose, dtype=float))
            return False
        return obs.t - ref[0] >= BASE_STILL_S

    def _stalled(self, obs: Observation, platform_target: np.ndarray | None, tool_target: np.ndarray | None) -> bool:
        """No progress for STALL_S: the platform's distance to its target plus the tool's to its own
        has not shrunk by PROGRESS_STEP (the progress check of the long phases). The platform's
        distance is the route's length left when the route layer follows one to this target: a
        route that first leads away (round the table the robot stands at) is progress too."""
        measure = 0.0
        if platform_target is not None:
            route = obs.route_left
            if route is not None and float(np.linalg.norm(route[0] - platform_target)) < ROUTE_TARGET_TOL:
                measure += route[1]
            else:
                measure += float(np.linalg.norm(obs.pose[:2] - platform_target))
        if tool_target is not None:
            measure += grasping.pose_distance(obs.tool, tool_target)[0]
        if self._progress is None or measure <= self._progress[1] - PROGRESS_STEP:
            self._progress = (obs.t, measure)
            return False
        return obs.t - self._progress[0] >= STALL_S

    def _since(self, t: float) -> float:
        return t - self._entered

    def _object(self):
        return self.scenario.object(self.scenario.tasks[self.task].pick)

    def _grasp_height(self) -> float:
        return self._object().grasp_height

    def _plan_pick(self, obs: Observation) -> bool:
        """Stand point, grasp and pre-grasp for the task's object, from a stand point not tried yet
        for this task; False (the task failed: unreachable) when there is none at all."""
        obj = self._object()
        if self._grasp_height() < SIDE_GRASP_LOWEST - 1e-9:
            self._fail(obs, NO_GRASP, f"{obj.name}: a side grasp {100 * self._grasp_height():.1f} cm over its surface "
                                      f"(under {100 * SIDE_GRASP_LOWEST:.0f} cm) would put the wrist into it; "
                                      "top grasps are not implemented")
            return False
        grasp_point = obj.position + np.array([0.0, 0.0, self._grasp_height()])
        try:
            self._stand = self._stand_point(obj.position[:2], obs, self._tried_stands, grasping.approach_directions(obj))
        except grasping.NoStandPoint as e:
            self._fail(obs, UNREACHABLE, str(e))
            return False
        self._tried_stands.append(self._stand)
        self.records[self.task].attempts += 1
        self._grasp = grasping.grasp_pose(grasp_point, self._stand)
        self._pregrasp = grasping.pregrasp_pose(self._grasp)
        self._tool_target = self._pregrasp
        self._close = False
        return True

    def _plan_place(self, obs: Observation) -> bool:
        """Place stand point (not tried yet for this task) and place pose; False (failed) when there is none."""
        place = self.scenario.tasks[self.task].place
        try:
            self._place_stand = self._stand_point(place[:2], obs, self._tried_place_stands)
        except grasping.NoStandPoint as e:
            self._fail(obs, UNREACHABLE, f"place: {e}")
            return False
        self._tried_place_stands.append(self._place_stand)
        self.records[self.task].place_attempts += 1
        self._place = grasping.place_pose(place, self._grasp_height(), self._place_stand, grasping.PLACE_HOVER)
        self._set_down = grasping.place_pose(place, self._grasp_height(), self._place_stand, grasping.PLACE_SET_DOWN)
        self._tool_target = self._place
        return True

    def _start_pick(self, obs: Observation, reason: str) -> None:
        if self._plan_pick(obs):
            self._enter("approach", obs.t, reason)

    def _retry(self, obs: Observation, why: str, code: str) -> None:
        rec = self.records[self.task]
        rec.retries += 1
        if rec.retries > self.max_retries:
            self._fail(obs, code, why)
            return
        self._start_pick(obs, f"retry {rec.retries}/{self.max_retries} from another stand point: {why}")

    def _fail(self, obs: Observation, code: str, why: str) -> None:
        rec = self.records[self.task]
        rec.failed, rec.failure = why, code
        self._next_task(obs, f"task failed ({code}): {why}")

    def _next_task(self, obs: Observation, reason: str) -> None:
        self.task += 1
        self._close = False
        self._tried_stands, self._tried_place_stands = [], []
        self._held_offset = None
        if self.task >= len(self.scenario.tasks):
            self._enter("done", obs.t, reason + "; no task left")
            return
        self._start_pick(obs, reason + "; next task")

    # -- the step -----------------------------------------------------------
    def update(self, obs: Observation) -> Plan:
        if not self._started and self.phase != "done":
            self._started = True
            self._start_pick(obs, "mission start")
        if obs.marker_visible:
            self._marker_seen_at = obs.t
        if self._target_unreachable(obs):
            self._fail(obs, ROUTE_UNREACHABLE, ROUTE_UNREACHABLE)
            return self.plan()
        getattr(self, f"_phase_{self.phase}")(obs)
        return self.plan()

    def _target_unreachable(self, obs: Observation) -> bool:
        """The route layer says the current platform target cannot be reached: the task ends."""
        target = self.plan().platform_target
        return (obs.unreachable_target is not None and target is not None and self.phase != "done"
                and float(np.linalg.norm(np.asarray(obs.unreachable_target)[:2] - target[:2])) < 0.05)

    def plan(self) -> Plan:
        if self.phase == "done":
            return Plan("done", None, None, None, False, False, False)
        transport = self.phase in ("transport", "lower", "release", "withdraw")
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
            if self._since(obs.t) >= APPROACH_TIMEOUT_S:
                self._retry(obs, f"approach: pre-grasp not reached in {APPROACH_TIMEOUT_S:.0f} s", APPROACH_STALLED)
            elif self._stalled(obs, self._stand, self._pregrasp):
                self._retry(obs, f"approach: no progress toward the stand point and pre-grasp in {STALL_S:.0f} s", APPROACH_STALLED)
            return
        if obs.w_mobile >= ARRIVED_W_MOBILE and self._since(obs.t) < APPROACH_TIMEOUT_S:
            return  # the tool is there, the base still turns to face the object: the servo waits for it
        rec = self.records[self.task]
        if rec.t_arrived_s is None:
            rec.t_arrived_s = obs.t
        if obs.marker_visible:
            self._enter("servo", obs.t, "at the pre-grasp, marker in view")
            return
        if self._unseen_since is None:
            self._unseen_since = obs.t
        elif obs.t - self._unseen_since >= MARKER_UNSEEN_S:
            self._retry(obs, "marker never seen", MARKER_NOT_SEEN)

    def _phase_servo(self, obs: Observation) -> None:
        if self._marker_seen_at is None or obs.t - self._marker_seen_at >= MARKER_LOST_S:
            self._retry(obs, "marker lost during the visual servo", MARKER_LOST)
            return
        if obs.marker_visible and obs.marker_aligned:
            if self._aligned_since is None:
                self._aligned_since = obs.t
            elif obs.t - self._aligned_since >= ALIGNED_HOLD_S:
                self._tool_target = grasping.offset_along_approach(obs.tool, robot.PREGRASP_STANDOFF)
                self._enter("reach", obs.t, f"marker aligned for {ALIGNED_HOLD_S} s")
                return
        else:
            self._aligned_since = None
        if self._since(obs.t) >= SERVO_TIMEOUT_S:
            self._retry(obs, "visual servo did not converge", SERVO_TIMEOUT)

    def _phase_reach(self, obs: Observation) -> None:
        dp, _ = grasping.pose_distance(obs.tool, self._tool_target)
        if dp <= REACH_TOL or self._since(obs.t) >= REACH_TIMEOUT_S:
            self._close = True
            why = "grasp point reached" if dp <= REACH_TOL else f"reach time-out ({REACH_TIMEOUT_S} s, {100 * dp:.1f} cm short)"
            self._enter("close", obs.t, why)

    def _phase_close(self, obs: Observation) -> None:
        rec = self.records[self.task]
        if obs.holding == rec.pick:
            rec.picked, rec.t_picked_s = True, obs.t
            # Over the tops of the objects beside it (+ NEIGHBOUR_CLEARANCE): the transport's first
            # second, the arm retracting and the platform turning, may swing it toward them.
            tops = [float(b[0][2]) + b[2] for b in self._beside(self._neighbours())]
            lift = max([grasping.LIFT_HEIGHT] + [top + NEIGHBOUR_CLEARANCE - float(self._object().position[2]) for top in tops])
            self._tool_target = grasping.lifted(self._tool_target, lift)
            self._backed_off = False
            # Where the object's base sits in the tool frame, as the tool held it when it closed: a
            # tool pitched 6 deg at a 1.0 m shelf puts the base of a 30 cm bottle 2 cm ahead along
            # the approach, and the tool levels at the place (``_base_corrected``): placed 2.3 cm off.
            # The object stands upright with its marker centre where the servo put the tool centre.
            self._held_offset = invert(obs.tool) @ np.append(obs.tool[:3, 3] - [0.0, 0.0, self._grasp_height()], 1.0)
            off = 100.0 * (self._held_offset[:3] - [self._grasp_height(), 0.0, 0.0])
            self._enter("lift", obs.t, f"object held; its base {off[0]:+.1f}, {off[1]:+.1f}, {off[2]:+.1f} cm from the "
                                       "nominal grasp in the tool frame (x down, z the approach)")
        elif self._since(obs.t) >= CLOSE_TIMEOUT_S:
            self._close = False
            self._retry(obs, "grasp did not hold", GRASP_MISSED)

    def _phase_lift(self, obs: Observation) -> None:
        dp, _ = grasping.pose_distance(obs.tool, self._tool_target)
        if obs.holding != self.records[self.task].pick:
            self._close = False
            self._fail(obs, GRASP_SLIPPED, "object slipped out during the lift")
            return
        if dp <= LIFT_TOL or self._since(obs.t) >= LIFT_TIMEOUT_S:
            obj = self._object()
            neighbours = self._neighbours()
            beside = self._beside(neighbours)
            sweeps = not self._backed_off and obs.q is not None and grasping.retract_sweeps_surface(
                self.scenario, obs.pose, obs.q, self.scenario.robot.arm_home, obj, self._grasp_height(), neighbours=neighbours)
            if not self._backed_off:
                # Always drawn back beyond the surface's edge before the transport: Mobile may come on
                # while the arm retracts (the top level's transient), and a base turning toward the
                # place swings an object still over the surface across it (household-s2-0001: the
                # held object grazed its table 3 s into the transport); the joint-space retract
                # (Eq. 33) may carry it down through the edge; the gripper may swing into a
                # neighbour (a can 15 cm beside the carton was shoved 16 cm).
                self._backed_off = True
                self._tool_target = grasping.lift_pose(self._tool_target, self.scenario, obj.position, obj.footprint_radius, lift=0.0)
                why = ("the retract would sweep the object through its surface" if sweeps else
                       f"{len(beside)} other object(s) within {100 * NEIGHBOUR_BACKOFF:.0f} cm on the surface" if beside else
                       "the base may turn while the arm retracts")
                self._enter("lift", obs.t, f"{why}: drawing it back beyond the edge first")
                return
            if self._plan_place(obs):
                self._enter("transport", obs.t, "lifted" if dp <= LIFT_TOL else f"lift time-out ({LIFT_TIMEOUT_S} s)")

    def _neighbours(self) -> list[tuple[np.ndarray, float, float]]:
        """The other objects as (base (3,), footprint radius, height): where the tasks done put them,
        else where the scenario does."""
        where = {o.name: o.position for o in self.scenario.objects}
        for i, rec in enumerate(self.records[:self.task]):
            if rec.placed:
                where[self.scenario.tasks[i].pick] = self.scenario.tasks[i].place
        me = self._object().name
        return [(np.asarray(where[o.name], dtype=float), o.footprint_radius, o.height) for o in self.scenario.objects if o.name != me]

    def _beside(self, neighbours) -> list[tuple[np.ndarray, float, float]]:
        """The neighbours standing within NEIGHBOUR_BACKOFF of the task's object, on its surface."""
        pos = self._object().position
        return [n for n in neighbours if float(np.linalg.norm(n[0][:2] - pos[:2])) <= NEIGHBOUR_BACKOFF
                and abs(float(n[0][2]) - float(pos[2])) <= 0.01]

    def _phase_transport(self, obs: Observation) -> None:
        rec = self.records[self.task]
        if obs.holding != rec.pick:
            self._close = False
            self._fail(obs, GRASP_SLIPPED, "object dropped during transport")
            return
        at_place = self._acquired(obs, self._place, PLACE_TOL) or self._settled_near(obs, self._place, PLACE_SETTLED_TOL)
        if self._base_still(obs) and at_place:
            self._tool_target = self._set_down
            self._enter("lower", obs.t, f"object {100 * grasping.PLACE_HOVER:.0f} cm over the place")
            return
        timed_out = self._since(obs.t) >= TRANSPORT_TIMEOUT_S
        if timed_out or self._stalled(obs, self._place_stand, self._place):
            why = f"time-out ({TRANSPORT_TIMEOUT_S:.0f} s)" if timed_out else f"no progress in {STALL_S:.0f} s"
            dp, _ = grasping.pose_distance(obs.tool, self._place)
            self._place_failed(obs, f"place not reached: {why}, object {100 * dp:.1f} cm from its place pose")

    def _place_failed(self, obs: Observation, why: str) -> None:
        """This place stand point did not work: try another, or, out of tries, the place fails."""
        rec = self.records[self.task]
        if rec.place_attempts > self.max_retries:
            self._close = False  # the object is let go where it is: a stated failure, not a wait
            self._fail(obs, PLACE_BLOCKED, why)
        elif self._plan_place(obs):
            self._enter("transport", obs.t, f"place retry {rec.place_attempts - 1}/{self.max_retries} from another stand point: {why}")

    def _phase_lower(self, obs: Observation) -> None:
        """Down onto the surface: release at the set-down height, or where the object stops descending."""
        if obs.holding != self.records[self.task].pick:
            self._close = False
            self._fail(obs, GRASP_SLIPPED, "object dropped while lowering it")
            return
        self._tool_target = self._base_corrected(obs)
        dp, _ = grasping.pose_distance(obs.tool, self._tool_target)
        contact = False
        if dp <= LOWER_TOL:
            why = "place height reached"
        elif self._settled_near(obs, self._set_down, PLACE_SETTLED_TOL):
            why, contact = f"the object stopped descending {100 * dp:.1f} cm from the place height", True
        elif self._since(obs.t) >= LOWER_TIMEOUT_S:
            why = f"lower time-out ({LOWER_TIMEOUT_S} s, {100 * dp:.1f} cm from the place height)"
        else:
            return
        if dp > RELEASE_HEIGHT_MAX:  # held too high over the surface to let go
            self._place_failed(obs, f"set-down height not reached: {why}")
            return
        self._close = False
        base = (obs.tool @ self._held_base())[:3]
        off = 100.0 * (base[:2] - np.asarray(self.scenario.tasks[self.task].place[:2], dtype=float))
        self._enter("release", obs.t, f"set down: {why}" + (" (contact)" if contact else "")
                    + f"; base by the tool {off[0]:+.1f}, {off[1]:+.1f} cm from the place")

    def _held_base(self) -> np.ndarray:
        """The held object's base (4,) in the tool frame: as measured at the grasp, else nominal."""
        if self._held_offset is not None:
            return self._held_offset
        return np.array([self._grasp_height(), 0.0, 0.0, 1.0])

    def _base_corrected(self, obs: Observation) -> np.ndarray:
        """The set-down pose moved so that the held object's base (``_held_base``), not the tool
        centre, comes down PLACE_SET_DOWN over the place: the tool's position now plus the base's
        error now (at most BASE_SHIFT_MAX); the orientation stays the set-down's."""
        base = (obs.tool @ self._held_base())[:3]
        want = np.asarray(self.scenario.tasks[self.task].place, dtype=float) + [0.0, 0.0, grasping.PLACE_SET_DOWN]
        shift = want - base
        n = float(np.linalg.norm(shift))
        if n > BASE_SHIFT_MAX:
            shift = shift * (BASE_SHIFT_MAX / n)
        out = self._set_down.copy()
        out[:3, 3] = obs.tool[:3, 3] + shift
        return out

    def _phase_release(self, obs: Observation) -> None:
        opened = obs.opening >= RELEASE_OPEN_FRACTION * robot.GRIPPER_MAX_OPENING and obs.holding is None
        if opened or self._since(obs.t) >= RELEASE_TIMEOUT_S:
            rec = self.records[self.task]
            rec.placed = obs.holding is None
            rec.t_placed_s = obs.t
            # back off along the approach and up: the open fingers never push the object across the surface
            self._tool_target = grasping.lifted(grasping.offset_along_approach(self._set_down, -1.5 * robot.PREGRASP_STANDOFF),
                                                grasping.WITHDRAW_RISE)
            self._enter("withdraw", obs.t, "gripper open" if opened else f"release time-out ({RELEASE_TIMEOUT_S} s)")

    def _phase_withdraw(self, obs: Observation) -> None:
        dp, _ = grasping.pose_distance(obs.tool, self._tool_target)
        if dp <= LIFT_TOL or self._since(obs.t) >= WITHDRAW_TIMEOUT_S:
            rec = self.records[self.task]
            if not rec.placed and rec.failure is None:
                rec.failed, rec.failure = "the object was still held after the release", PLACE_BLOCKED
            self._next_task(obs, "withdrawn" if dp <= LIFT_TOL else f"withdraw time-out ({WITHDRAW_TIMEOUT_S} s)")

    def _phase_done(self, obs: Observation) -> None:
        pass

    @property
    def finished(self) -> bool:
        return self.phase == "done"
