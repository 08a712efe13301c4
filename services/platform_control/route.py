"""The route layer: which way the paper's heading attractor points, and what to do when stuck.

The paper's platform control (Eq. 8–21) is reactive and has local minima (a U-shaped trap, a
gap too narrow to pass). This layer sits above it and changes one input of the dynamics: the
target direction psi_tar (and the distance d_tar) of Eq. 13–14 and 18. It plans a route over
the map (``shared.planning``: walls and static obstacles inflated by the footprint and a
margin) and points psi_tar at the farthest waypoint of the route in sight; on the last leg the
target is the stand point itself, exactly as in the paper. Eq. 8–21 are unchanged and still
avoid what the laser sees.

Per tick (``RouteFollower.update``):

* **Plan** when the target changes (shortest grid path + line-of-sight smoothing; unreachable when the map has none).
* **Occupancy layer**: laser points farther than UNMAPPED from every wall and obstacle of the
  map (a box missing from the map, a person), except spikes and returns between their neighbours
  (mixed pixels on depth edges, ``between_neighbours``), are remembered for ``obstacle_life_s``, or until
  a beam of a later scan passes through the place (a person who walked on). When one
  of them lies on the remaining route (within the inflation), the route is *blocked*: a
  replanned route that avoids them and is at most ``detour_extra`` longer is taken at once;
  a longer detour only after the blockage has lasted ``wait_s`` (a person in a doorway walks
  on; waiting is cheaper than a long detour). With no way round, the route is kept: the
  reactive layer and the braking guard stop the platform in front of the blockage, and after
  ``giveup_s`` the target is unreachable.
* **Stuck detection**: no progress of ``progress_step`` along the route (remaining route
  length) for ``stuck_s`` while the top level lets the platform move (|w_mobile| > 0.5), or the
  heading oscillating (``oscillation_flips`` sign changes of the commanded yaw rate within
  ``stuck_s``/2 without progress), triggers a **recovery**: the place ahead is marked blocked
  for ``mark_life_s``, the platform backs off (see below), rotates towards the new route and
  follows it. After ``max_recoveries`` recoveries towards the same target, or when no route
  exists, the status is ``unreachable`` and the platform stops.
* **Reversing**: the laser sees only the front half, so the platform reverses only during a
  recovery, at most ``backoff_m`` along the way it came (it was free moments ago), at
  ``backoff_speed``, and only where the map leaves the footprint ``stop margin`` of clearance
  behind it. Everything else is forward driving, as in the paper.

Pure (no network, no clock): the caller passes the simulated time.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.ndimage import distance_transform_edt

from services.platform_control.obstacles import between_neighbours, scan_points, without_spikes
from shared import kinematics, robot
from shared.planning import COMFORT_EXTRA, NoRoute, Route, grid_from_scenario, plan_route, segment_clearance
from shared.planning.grid import MARGIN, map_clearance
from shared.scenario import Scenario

log = logging.getLogger("mobman.platform_control.route")

UNMAPPED = 0.15  # m: a laser point this far from the map is something the map does not hold


ARM_SWEEP_MARGIN = 0.05  # m kept beyond the arm's sweep when the recovery turns on the spot
ARRIVED = 0.3  # m from the goal: no stuck detection in the final approach (the top level stops there)
WAYPOINT_REACHED = 0.35  # m: an intermediate waypoint this close counts as passed
STATUSES = ("idle", "following", "blocked", "waiting", "recovering", "unreachable")


@dataclass(frozen=True)
class RouteSettings:
    """The route layer's parameters (docs/platform_control.md, "Route layer")."""

    margin: float = MARGIN  # m beyond the footprint the route keeps from the map
    obstacle_life_s: float = 20.0  # s an unmapped laser point stays (unless a later beam sees through it)
    wait_s: float = 6.0  # s to wait for a blockage to clear before a long detour
    giveup_s: float = 30.0  # s blocked with no way round: unreachable
    detour_extra: float = 2.0  # m: a detour at most this much longer is taken without waiting
    stuck_s: float = 10.0  # s without progress_step along the route: stuck
    progress_step: float = 0.25  # m
    oscillation_flips: int = 8  # sign changes of the yaw command within stuck_s / 2
    mark_radius: float = 0.35  # m, the place marked blocked by a recovery
    mark_life_s: float = 60.0  # s
    max_recoveries: int = 3  # per target; then unreachable
    backoff_m: float = 0.3  # m, at least, along the way the platform came
    backoff_max_m: float = 1.0  # m: farther back, if that is where the arm can turn clear (below)
    backoff_speed: float = 0.15  # m/s
    rotate_tol: float = 0.35  # rad: the recovery's rotation ends this close to the route direction
    rotate_max_s: float = 4.0  # s
    replan_period_s: float = 1.0  # s between replans when the route is out of sight


class Guide(NamedTuple):
    """What the route layer gives the control step.

    psi_tar [rad], d_tar [m]: the target direction and distance for Eq. 13–14 and 18.
    motion: (v [m/s], yaw rate [rad/s]) commanded instead of the dynamics' (a recovery), or None.
    stop: True when the platform must stand (unreachable). status: one of STATUSES.
    """

    psi_tar: float
    d_tar: float
    motion: tuple[float, float] | None
    stop: bool
    status: str


class RouteFollower:
    """Route, occupancy layer, progress and recoveries towards the current platform target."""

    def __init__(self, scenario: Scenario, settings: RouteSettings | None = None):
        self.s = settings or RouteSettings()
        self.scenario = scenario
        self.grid = grid_from_scenario(scenario, margin=self.s.margin)
        self._leg_clear = np.zeros(0)  # least clearance of each leg of the route
        self.target: np.ndarray | None = None
        self.route: Route | None = None
        self.index = 0  # the route's waypoint last aimed at
        self.status = "idle"
        self.seen_at = np.full(self.grid.shape, -np.inf)  # the occupancy layer: when each cell was last hit
        self._occupied = np.zeros(self.grid.shape, bool)  # the cells in the layer now
        self.seen = np.zeros((0, 2))  # their centres
        self.marks: list[tuple[float, float, float]] = []  # x, y, time marked by a recovery
        self.recoveries = 0  # per target
        self.recoveries_total = 0
        self.replans = 0
        self.initial_length = 0.0  # m, of the first route to the current target
        self.blocked_since: float | None = None
        self._best = math.inf
        self._progress_t = 0.0
        self._flips: list[float] = []
        self._last_yaw_sign = 0
        self._recovery: dict | None = None
        self._trail: list[tuple[float, float]] = []  # recent positions, for backing off
        self._last_replan = -math.inf
        self.unreachable_reason = ""
        # the circle the arm at home sweeps when the base turns on the spot (its wrist and gripper
        # stand 0.5 m out, beyond the footprint): a recovery turns where the map leaves it clear
        self.arm_sweep = arm_sweep_radius(scenario.robot.arm_home)

    # --- layers ------------------------------------------------------------------
    def _observe(self, t: float, pose, scan: dict) -> None:
        """Put this scan's unmapped points into the occupancy layer; forget the old ones, and the
        ones this scan sees through (a beam that ends beyond a remembered point: it is gone)."""
        range_max = float(scan["range_max"])
        ranges = without_spikes(np.asarray(scan["ranges"], dtype=float), range_max)
        a0, da = float(scan["angle_min"]), float(scan["angle_increment"])
        # Mixed pixels on depth edges float in free space between two surfaces: at half the edges of
        # every scan they would pile up phantom obstacles behind each table corner (a room's place
        # stand point walled in by them: "no free way to the goal"). They are not remembered; for
        # seeing through remembered cells their beam counts only as far as the nearer neighbour.
        mixed = between_neighbours(ranges, range_max)
        reach = ranges.copy()
        reach[1:-1][mixed[1:-1]] = np.minimum(ranges[:-2], ranges[2:])[mixed[1:-1]]
        hit = (ranges < range_max - 1e-6) & ~mixed
        px, py = scan_points(ranges, a0, da)
        x, y, th = pose
        c, si = math.cos(th), math.sin(th)
        wx, wy = x + c * px[hit] - si * py[hit], y + si * px[hit] + c * py[hit]
        unmapped = map_clearance(self.scenario, wx, wy) > UNMAPPED
        grid = self.grid
        occupied = np.argwhere(self.seen_at >= t - self.s.obstacle_life_s)
        if len(occupied):
            # each remembered cell seen from the laser: gone when its beam now reaches farther
            lx = x + c * robot.LASER_MOUNT[0] - si * robot.LASER_MOUNT[1]
            ly = y + si * robot.LASER_MOUNT[0] + c * robot.LASER_MOUNT[1]
            centres = grid.origin + grid.resolution * occupied
            dx, dy = centres[:, 0] - lx, centres[:, 1] - ly
            r = np.hypot(dx, dy)
            beam = np.rint(((np.arctan2(dy, dx) - th + math.pi) % (2 * math.pi) - math.pi - a0) / da).astype(int)
            inside = (beam >= 0) & (beam < len(ranges))
            through = np.zeros(len(occupied), bool)
            through[inside] = reach[beam[inside]] > r[inside] + 0.2
            gone = occupied[through]
            self.seen_at[gone[:, 0], gone[:, 1]] = -np.inf
        ij = np.rint((np.column_stack([wx[unmapped], wy[unmapped]]) - grid.origin) / grid.resolution).astype(int)
        nx, ny = grid.shape
        ij = ij[(ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)]
        self.seen_at[ij[:, 0], ij[:, 1]] = t
        self._occupied = self.seen_at >= t - self.s.obstacle_life_s
        self.seen = grid.origin + grid.resolution * np.argwhere(self._occupied)
        self.marks = [m for m in self.marks if m[2] >= t - self.s.mark_life_s]

    def _apply_layers(self, with_seen: bool) -> None:
        """The grid's blocked layer: the recovery marks, and (with_seen) the occupancy layer's
        cells, each grown by the inflation (one distance transform for all of them)."""
        grid = self.grid
        blocked = np.zeros(grid.shape, bool)
        for x, y, _ in self.marks:
            blocked |= grid.block_disc((x, y), self.s.mark_radius + grid.inflation)
        if with_seen and len(self.seen):
            blocked |= distance_transform_edt(~self._occupied) * grid.resolution <= grid.inflation
        grid.blocked = blocked

    def _plan(self, t: float, start, with_seen: bool = True) -> Route | None:
        self._apply_layers(with_seen)
        self._last_replan = t
        try:
            route = plan_route(self.grid, start, self.target)
        except NoRoute as exc:
            log.info("no route to %s: %s", np.round(self.target, 2).tolist(), exc)
            return None
        finally:
            self.replans += 1
        return route

    def _adopt(self, route: Route, t: float) -> None:
        self.route, self.index = route, 0
        wp = route.waypoints
        self._leg_clear = np.array([segment_clearance(self.grid, a, b) for a, b in zip(wp[:-1], wp[1:])])
        self.blocked_since = None
        self._best = route.length  # progress is counted on the new route; the time without it runs on

    # --- geometry along the route ----------------------------------------------------
    def _in_sight(self, xy, k: int) -> bool:
        """Waypoint k can be driven to straight from xy: the leg keeps the clearance the route's
        legs up to it have (capped as in smoothing), or what the platform has where it is."""
        grid = self.grid
        here = float(grid.clearance[grid.cell(xy)])
        legs = self._leg_clear[self.index:k]
        need = min(grid.inflation + COMFORT_EXTRA, here, float(legs.min()) if legs.size else math.inf)
        return segment_clearance(grid, xy, self.route.waypoints[k]) >= need - 0.5 * grid.resolution

    def _aim(self, xy) -> int:
        """Index of the farthest waypoint after ``index`` in sight from xy (the next one if none)."""
        wp = self.route.waypoints
        while self.index + 2 < len(wp) and np.linalg.norm(wp[self.index + 1] - xy) < WAYPOINT_REACHED:
            self.index += 1  # at a waypoint: its direction means nothing any more
        k = self.index + 1
        while k + 1 < len(wp) and self._in_sight(xy, k + 1):
            k += 1
        return min(k, len(wp) - 1)

    def _remaining(self, xy, aim: int) -> float:
        wp = self.route.waypoints
        return float(np.linalg.norm(wp[aim] - xy) + np.linalg.norm(np.diff(wp[aim:], axis=0), axis=1).sum())

    def _route_blocked(self, xy, aim: int) -> bool:
        """An occupancy-layer point within the inflation of the remaining route."""
        if not len(self.seen):
            return False
        legs = np.vstack([xy, self.route.waypoints[aim:]])
        p = self.seen
        best = np.full(len(p), np.inf)
        for a, b in zip(legs[:-1], legs[1:]):
            ab = b - a
            u = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(a + u[:, None] * ab - p, axis=1))
        # points right at the platform are what the reactive layer is already avoiding
        far_enough = np.linalg.norm(p - xy, axis=1) > robot.FOOTPRINT_RADIUS + 0.1
        return bool(((best < self.grid.inflation) & far_enough).any())

    # --- the tick -----------------------------------------------------------------------------
    def update(self, t: float, pose, target, scan: dict, w_mobile: float, yaw_cmd: float) -> Guide | None:
        """The guide for this tick, or None without a target (the caller stops as before)."""
        x, y, th = (float(v) for v in pose)
        xy = np.array([x, y])
        if target is None:
            self.target, self.route, self.status = None, None, "idle"
            return None
        self._trail = (self._trail + [(x, y)])[-400:]
        target = np.asarray(target, dtype=float)[:2]
        self._observe(t, (x, y, th), scan)
        if self.target is None or float(np.linalg.norm(target - self.target)) > 0.05:
            self._new_target(t, xy, target)
        direct = Guide(math.atan2(target[1] - y, target[0] - x), float(np.linalg.norm(target - xy)), None, False,
                       self.status)
        if self.status == "unreachable":
            return direct._replace(stop=True)
        if self.route is None:
            return direct._replace(stop=True, status=self.status)
        if self._recovery is not None:
            return self._recover(t, xy, th, direct)

        aim = self._aim(xy)
        if aim > self.index + 1 or (aim == self.index + 1 and self._in_sight(xy, aim)):
            self.index = aim - 1  # waypoints before the one aimed at are behind us
        elif t - self._last_replan >= self.s.replan_period_s:
            # the next waypoint is out of sight (the reactive layer took us off the route): replan
            route = self._plan(t, xy)
            if route is not None:
                self._adopt(route, t)
                aim = self._aim(xy)
        remaining = self._remaining(xy, aim)
        self._handle_blockage(t, xy, aim, remaining)
        aim = self._aim(xy)
        remaining = self._remaining(xy, aim)
        if self._stuck(t, remaining, w_mobile, yaw_cmd, float(np.linalg.norm(target - xy))):
            self._start_recovery(t, xy, th)
            return self._recover(t, xy, th, direct)
        if self.status == "unreachable":
            return direct._replace(stop=True, status="unreachable")
        wp = self.route.waypoints[aim]
        if aim == len(self.route.waypoints) - 1:
            return direct._replace(status=self.status)  # the final approach: the paper's target
        # d_tar: the distance to the waypoint aimed at, so Eq. 18's "on the way" is this leg (the
        # route turns after it) and the target leads while the leg is free
        return Guide(math.atan2(wp[1] - y, wp[0] - x), float(np.linalg.norm(wp - xy)), None, False, self.status)

    def _new_target(self, t: float, xy, target) -> None:
        self.target = target
        self.recoveries = 0
        self._recovery = None
        self._flips = []
        self.unreachable_reason = ""
        self.status = "following"
        route = self._plan_any(t, xy)
        if route is None:
            self.route = None
            self._give_up("no route over the map")
        else:
            self._adopt(route, t)
            self.initial_length = route.length
        self._progress_t = t

    def _plan_any(self, t: float, xy) -> Route | None:
        """A route avoiding the occupancy layer; else one over the map and the recovery marks
        (the blockage is waited for); else over the map alone (the marks are forgotten: they
        were the only way). None when the map itself has no way."""
        route = self._plan(t, xy)
        if route is None:
            route = self._plan(t, xy, with_seen=False)
        if route is None and self.marks:
            self.marks = []
            route = self._plan(t, xy, with_seen=False)
        return route

    def _give_up(self, why: str) -> Guide:
        self.status = "unreachable"
        self.unreachable_reason = why
        self._recovery = None
        log.warning("target %s unreachable: %s", np.round(self.target, 2).tolist(), why)
        return Guide(0.0, 0.0, None, True, "unreachable")

    def _handle_blockage(self, t: float, xy, aim: int, remaining: float) -> None:
        """Something not in the map on the route: take a short detour now, a long one after
        wait_s; with no way round keep the route (the reactive layer stops in front of the
        blockage) and give up after giveup_s."""
        if not self._route_blocked(xy, aim):
            self.blocked_since = None
            if self.status in ("blocked", "waiting"):
                self.status = "following"
            return
        if self.blocked_since is None:
            self.blocked_since = t
            log.info("route blocked at t=%.2f by something not in the map", t)
        waited = t - self.blocked_since
        if t - self._last_replan >= 0.5:
            detour = self._plan(t, xy)
            if detour is not None and (detour.length <= remaining + self.s.detour_extra or waited >= self.s.wait_s):
                log.info("detour taken after %.1f s: %.2f m instead of %.2f m", waited, detour.length, remaining)
                self._adopt(detour, t)
                self.status = "following"
                return
            self.status = "waiting" if detour is not None else "blocked"
            self._apply_layers(with_seen=False)  # sight over the map and the marks only
        if self.status == "blocked" and waited >= self.s.giveup_s:
            self._give_up(f"blocked for {waited:.0f} s by something not in the map, no way round")

    # --- stuck and recovery ------------------------------------------------------------------
    def _stuck(self, t: float, remaining: float, w_mobile: float, yaw_cmd: float, d_goal: float) -> bool:
        if abs(w_mobile) < 0.5 or d_goal < ARRIVED or self.status in ("waiting", "blocked"):
            self._progress_t = t  # the top level holds the platform, or it is arriving: not stuck
            self._flips = []
            return False
        if remaining < self._best - self.s.progress_step:
            self._best, self._progress_t = remaining, t
            self._flips = []
        sign = 1 if yaw_cmd > 0.2 else -1 if yaw_cmd < -0.2 else 0
        if sign and sign != self._last_yaw_sign:
            self._flips.append(t)
            self._last_yaw_sign = sign
        window = 0.5 * self.s.stuck_s
        self._flips = [f for f in self._flips if f >= t - window]
        oscillating = len(self._flips) >= self.s.oscillation_flips and t - self._progress_t >= window
        return oscillating or t - self._progress_t >= self.s.stuck_s

    def _start_recovery(self, t: float, xy, th: float) -> None:
        self.recoveries += 1
        self.recoveries_total += 1
        ahead = xy + (robot.FOOTPRINT_RADIUS + 0.2) * np.array([math.cos(th), math.sin(th)])
        self.marks.append((float(ahead[0]), float(ahead[1]), t))
        log.warning("stuck at (%.2f, %.2f) at t=%.2f: recovery %d (place ahead marked blocked)",
                    xy[0], xy[1], t, self.recoveries)
        if self.recoveries > self.s.max_recoveries:
            self._give_up(f"{self.recoveries - 1} recoveries without progress")
            return
        self.status = "recovering"
        self._recovery = {"phase": "back", "t0": t, "from": xy.copy(), "back_to": self._backoff_point(xy)}

    def _backoff_point(self, xy) -> np.ndarray | None:
        """Where to back off to: along the trail, the first point backoff_m or more behind where the
        arm's sweep is clear of the map and the occupancy layer (up to backoff_max_m), else the one
        backoff_m behind if the map leaves the footprint room there. The recovery turns on the spot
        there: a turn with tall furniture within the arm's reach swung the forearm into it
        (household-s2-0004)."""
        fallback = None
        for px, py in reversed(self._trail[:-1]):
            p = np.array([px, py])
            d = float(np.linalg.norm(p - xy))
            if d < self.s.backoff_m:
                continue
            if d > self.s.backoff_max_m:
                break
            clear = self._clearance(p)
            if fallback is None:
                fallback = p if clear >= robot.FOOTPRINT_RADIUS + 0.05 else None
                if fallback is None:
                    return None
            if clear >= self.arm_sweep + ARM_SWEEP_MARGIN:
                return p
        return fallback

    def _clearance(self, p) -> float:
        """Distance from floor point p to the map and to the occupancy layer's points."""
        clear = float(map_clearance(self.scenario, np.array([p[0]]), np.array([p[1]]))[0])
        if len(self.seen):
            clear = min(clear, float(np.linalg.norm(self.seen - p, axis=1).min()))
        return clear

    def _recover(self, t: float, xy, th: float, direct: Guide) -> Guide:
        rec = self._recovery
        if rec is None:  # gave up
            return direct._replace(stop=True, status=self.status)
        if rec["phase"] == "back":
            back_to = rec["back_to"]
            if back_to is not None and np.linalg.norm(xy - rec["from"]) < np.linalg.norm(back_to - rec["from"]) - 0.02 \
                    and t - rec["t0"] < 2.0 * float(np.linalg.norm(back_to - rec["from"])) / self.s.backoff_speed:
                return direct._replace(motion=(-self.s.backoff_speed, 0.0), status="recovering")
            route = self._plan_any(t, xy)
            if route is None:
                self.route = None
                return self._give_up("no route over the map")
            self._adopt(route, t)
            rec.update(phase="rotate", t0=t)
        aim = self._aim(xy)
        wp = self.route.waypoints[aim]
        err = (math.atan2(wp[1] - xy[1], wp[0] - xy[0]) - th + math.pi) % (2.0 * math.pi) - math.pi
        if abs(err) > self.s.rotate_tol and t - rec["t0"] < self.s.rotate_max_s:
            return direct._replace(motion=(0.0, math.copysign(min(1.0, 2.0 * abs(err)), err)), status="recovering")
        self._recovery = None
        self.status = "following"
        self._progress_t = t
        self._best = self._remaining(xy, aim)
        return Guide(math.atan2(wp[1] - xy[1], wp[0] - xy[0]), self._best, None, False, self.status)

    # --- output ---------------------------------------------------------------------------------
    def message(self) -> dict:
        """The ``plan/route`` payload."""
        wp = self.route.waypoints if self.route is not None else np.zeros((0, 2))
        target = self.target if self.target is not None else None
        return {
            "status": self.status,
            "waypoints": wp.reshape(-1).tolist(),
            "next": int(min(self.index + 1, len(wp) - 1)) if len(wp) else -1,
            "length": float(self.route.length) if self.route is not None else 0.0,
            "target": None if target is None else [float(target[0]), float(target[1])],
            "recoveries": int(self.recoveries_total),
            "replans": int(self.replans),
            "n_unmapped": int(len(self.seen)),
            "reason": self.unreachable_reason,
        }


def guided_step(follower: RouteFollower | None, state, inputs, dt: float, settings, rng, t: float):
    """``control_step`` with the route layer's guide (the paper's straight target when follower is None)."""
    from services.platform_control.step import _gate, control_step  # step.py does not know this layer

    guide = None
    gate = _gate(inputs) if follower is not None else "off"
    if gate == "no_target":
        follower.update(t, (0.0, 0.0, 0.0), None, inputs.scan, 0.0, 0.0)  # idle: the route is dropped
    elif gate is None:
        pose, plan = inputs.pose, inputs.plan
        guide = follower.update(t, (pose["x"], pose["y"], pose["theta"]), plan.get("platform_target"), inputs.scan,
                                float(inputs.weights["w_mobile"]), state.yaw_out)
    return control_step(state, inputs, dt, settings, rng, guide=guide)


def arm_sweep_radius(q_home) -> float:
    """Radius [m] of the floor circle round the platform origin that the arm at ``q_home`` sweeps
    when the base turns on the spot: the joint frames' farthest horizontal reach plus the largest
    link radius (0.075 m) and a held object's (0.05 m at most). 0.59 m for the default home pose."""
    mount = np.asarray(robot.ARM_MOUNT, dtype=float)
    frames = kinematics.joint_frames(np.asarray(q_home, dtype=float))
    reach = max(float(np.hypot(*(mount + T[:3, 3])[:2])) for T in frames)
    return reach + LINK_RADIUS_MAX + HELD_RADIUS_MAX


LINK_RADIUS_MAX = 0.075  # m, the elbow housing (docs/arm.md §4)
HELD_RADIUS_MAX = 0.05  # m, the widest object the gripper takes
