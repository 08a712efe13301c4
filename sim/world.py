"""The simulated world: scenario geometry, movers, the robot, held objects, collisions, events.

``World`` holds the mutable state and advances it with ``step(commands, dt)``; everything it
does is delegated to the pure models in sim/platform.py, sim/arm.py, sim/gripper.py and
sim/collisions.py. No I/O, no clock: the service owns time and the network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared import kinematics, robot
from shared.scenario import PLACE_TOLERANCE, Obstacle, Scenario
from sim import arm as arm_model
from sim import collisions, safety
from sim import gripper as gripper_model
from sim import platform as platform_model
from sim.laser import cast_scan

# The gripper capsule may touch an object whose axis is this close to the tool centre point
# (horizontally): the object is in the gripper's mouth, being grasped.
GRASP_ZONE = robot.GRIPPER_MAX_OPENING / 2.0 + robot.GRIPPER_TOLERANCE  # m
# A task is placed when its object comes to rest this close to the place (docs/outputs.md: success).
# People do not walk into a robot: a mover whose next step would bring it closer than this to the
# platform or the arm (seen from above), and closer than it is now, waits for the robot instead.
# A contact with a mover is therefore always the robot's doing.
MOVER_YIELD_GAP = 0.10  # m
PLATFORM_BODY = "platform_body"  # the thing an arm link touches inside the platform's own body
HELD_PART = "held_object"  # the part name of the held object in contacts and collision events
PUSH_SUPPORT_TOLERANCE = 0.01  # m, a free object this close over a surface (or the floor) stands on it and can be pushed


def _finger_yaw(T_world_tool: np.ndarray) -> float:
    """Heading (rad) of the finger axis (tool y) on the floor: a held box turns with it."""
    return math.atan2(float(T_world_tool[1, 1]), float(T_world_tool[0, 1]))


def mover_positions(sc: Scenario, t: float) -> np.ndarray:
    """Positions (n_movers, 2) of the movers at time t (s) if none ever waited (see World)."""
    return mover_positions_along(sc, np.array([m.speed * max(t, 0.0) for m in sc.movers]))


def mover_positions_along(sc: Scenario, s: np.ndarray) -> np.ndarray:
    """Positions (n_movers, 2) of the movers after walking s (n_movers,) metres of their path.

    A mover starts at its first waypoint and walks along the polyline; with ``loop`` it walks
    back to the first waypoint and repeats (two waypoints: back and forth), without it stops at
    the last one. One waypoint or zero speed: it stands still.
    """
    out = np.zeros((len(sc.movers), 2))
    for i, m in enumerate(sc.movers):
        pts = m.waypoints
        if m.loop and len(pts) > 1:
            pts = np.vstack([pts, pts[:1]])
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        total = float(lengths.sum())
        if total < 1e-9 or m.speed <= 0.0:
            out[i] = pts[0]
            continue
        walked = max(float(s[i]), 0.0)
        walked = walked % total if m.loop else min(walked, total)
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        k = int(np.clip(np.searchsorted(cum, walked, side="right") - 1, 0, len(lengths) - 1))
        frac = 0.0 if lengths[k] < 1e-12 else (walked - cum[k]) / lengths[k]
        out[i] = pts[k] + min(frac, 1.0) * (pts[k + 1] - pts[k])
    return out


@dataclass
class Commands:
    """What came in for this step; None means "nothing new" (the last one stays, subject to
    its timeout). wheels (u_left, u_right) rev/s; qd (7,) rad/s; close bool."""

    wheels: tuple[float, float] | None = None
    qd: np.ndarray | None = None
    close: bool | None = None
    wheels_lost: bool = False  # lockstep: the wheel command of this tick did not come (``wheels`` is zero)


@dataclass
class Counters:
    """Clips and collisions since the start, for truth/state and health."""

    platform_speed_clips: int = 0
    platform_accel_clips: int = 0
    arm_velocity_clips: int = 0
    arm_accel_clips: int = 0
    arm_position_clips: int = 0
    arm_invalid_commands: int = 0
    collisions: int = 0
    grasps: int = 0
    releases: int = 0
    mover_waits: int = 0  # mover-steps spent waiting for the robot (MOVER_YIELD_GAP)
    safety_platform_slowdowns: int = 0  # ticks the protective field capped the base's speed (sim/safety.py)
    safety_arm_holds: int = 0  # ticks the arm's command was replaced by a hold to keep it off the map

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class World:
    """The whole simulated state. Build with ``World.from_scenario``."""

    scenario: Scenario
    platform: platform_model.SimPlatformState
    arm: arm_model.SimArmState
    gripper: gripper_model.GripperState
    objects: dict[str, np.ndarray]
    rng: np.random.Generator
    # yaw (rad) of every object about z: a box's sides turn with the tool while it is held
    object_yaw: dict[str, float] = field(default_factory=dict)
    # how far (m, summed) the robot has pushed each free object across its surface (see _push_objects)
    pushed: dict[str, float] = field(default_factory=dict)
    held_yaw_offset: float = 0.0  # the held object's yaw less the finger axis's, fixed at the grasp
    t: float = 0.0
    tick: int = 0
    arm_com_home: float = 0.0
    wheel_cmd: platform_model.WheelCommand | None = None
    arm_cmd: tuple[np.ndarray, float] | None = None
    close_cmd: bool = False
    counters: Counters = field(default_factory=Counters)
    events: list[dict] = field(default_factory=list)
    in_contact: set[str] = field(default_factory=set)
    platform_contact: collisions.Contact = collisions.Contact(math.inf, "platform", "")
    arm_contact: collisions.Contact = collisions.Contact(math.inf, "arm", "")
    held_contact: collisions.Contact = collisions.Contact(math.inf, HELD_PART, "")
    # least clearance so far of the arm links, the gripper and the held object (m)
    min_part_clearance: dict[str, float] = field(
        default_factory=lambda: {"arm": math.inf, "gripper": math.inf, "held_object": math.inf})
    placed_tasks: set[int] = field(default_factory=set)
    min_platform_clearance: float = math.inf
    min_arm_clearance: float = math.inf
    timed_out: bool = False
    mover_walked: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n_movers,) m along each path
    prev_pose: np.ndarray | None = None  # (3,) platform pose one step ago (a scan's latency looks back to it)
    wheel_errors: platform_model.WheelErrors | None = None  # systematic odometry errors (sim/errors.py)
    gyro_drift: float = 0.0  # rad/s/√s random walk of the gyro bias, drawn from drift_rng
    drift_rng: np.random.Generator | None = None
    _static: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)  # see static_geometry
    # the independent safety layer (sim/safety.py); off only in tests of the collision model itself
    safety_layer: bool = True

    @classmethod
    def from_scenario(cls, sc: Scenario, rng: np.random.Generator | None = None) -> "World":
        """The world at t = 0. ``rng`` drives slip and odometry noise (default: from sc.seed)."""
        x, y, theta = (float(v) for v in sc.robot.start)
        q0 = np.clip(sc.robot.arm_home, -kinematics.JOINT_LIMITS, kinematics.JOINT_LIMITS)
        world = cls(
            scenario=sc,
            platform=platform_model.SimPlatformState(x, y, theta),
            arm=arm_model.SimArmState(q0.copy(), np.zeros(kinematics.N_JOINTS)),
            gripper=gripper_model.initial_gripper(),
            objects={o.name: o.position.copy() for o in sc.objects},
            rng=rng if rng is not None else np.random.default_rng(sc.seed),
            object_yaw={o.name: float(o.yaw) for o in sc.objects},
            pushed={o.name: 0.0 for o in sc.objects},
            arm_com_home=arm_model.arm_com_forward(q0),
            mover_walked=np.zeros(len(sc.movers)),
        )
        world._update_contacts()
        return world

    # --- derived quantities ---------------------------------------------------------------------
    def tool_pose(self) -> np.ndarray:
        """Tool centre point (4, 4) in the world."""
        p = self.platform
        return arm_model.tool_in_world(p.x, p.y, p.theta, self.arm.q)

    def arm_frames_world(self) -> np.ndarray:
        """Joint frames (9, 4, 4) of the arm in the world."""
        p = self.platform
        return arm_model.arm_base_in_world(p.x, p.y, p.theta) @ kinematics.joint_frames(self.arm.q)

    def _arm_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The arm as collision samples: joint frames (9, 4, 4) in the world, capsule axis
        points (P, 3), their radii (P,) and capsule index (P,). Once per step, shared by the
        movers and the contacts."""
        frames = self.arm_frames_world()
        points, radii, index = collisions.sample_capsules(arm_model.link_points(frames), arm_model.capsule_radii())
        return frames, points, radii, index

    def static_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """The scenario's segments (M, 2, 2) and circles (K, 3), built once: the walls and
        obstacles never move, and every scan needs them."""
        if self._static is None:
            self._static = (self.scenario.segments(), self.scenario.circles())
        return self._static

    def movers(self) -> np.ndarray:
        return mover_positions_along(self.scenario, self.mover_walked)

    def mover_radii(self) -> np.ndarray:
        return np.array([m.radius for m in self.scenario.movers])

    @property
    def collision(self) -> bool:
        return bool(self.in_contact)

    # --- stepping -------------------------------------------------------------------------------
    def step(self, commands: Commands, dt: float) -> None:
        """Advance everything by dt (s) under the commands; events of this step go to ``events``."""
        self._take_commands(commands)
        arm_cmd = np.zeros(kinematics.N_JOINTS)
        # The arm stops on a command older than the kuka_fri bridge's time-out (it then holds
        # the position), as the platform does with the segway_rmp bridge's.
        if self.arm_cmd is not None and self.t - self.arm_cmd[1] <= robot.BRIDGE_COMMAND_TIMEOUT:
            arm_cmd = self.arm_cmd[0]
        arm_next, arm_counts = arm_model.step_arm(self.arm, arm_cmd, dt)
        if self.safety_layer and np.any(arm_cmd):  # the safety layer: never closer to the map than ARM_MARGIN (sim/safety.py)
            # where the arm would come to rest braking from the next state (its joint deceleration
            # limits): holding must still stop it clear, so the check looks that far ahead
            now = self._arm_map_clearance(self.arm.q)
            then = self._arm_map_clearance(safety.braking_stop(arm_next.q, arm_next.qd))
            if then < safety.ARM_MARGIN and then < now:
                self.counters.safety_arm_holds += 1
                arm_next, arm_counts = arm_model.step_arm(self.arm, np.zeros(kinematics.N_JOINTS), dt)
        self.arm = arm_next
        c = self.counters
        c.arm_velocity_clips += arm_counts.velocity
        c.arm_accel_clips += arm_counts.acceleration
        c.arm_position_clips += arm_counts.position
        c.arm_invalid_commands += arm_counts.invalid

        p = self.platform
        self.prev_pose = np.array([p.x, p.y, p.theta])
        if self.wheel_errors is not None and self.drift_rng is not None and self.gyro_drift > 0.0:
            bias = self.wheel_errors.gyro_bias + float(self.drift_rng.normal(0.0, self.gyro_drift * math.sqrt(dt)))
            self.wheel_errors = self.wheel_errors._replace(gyro_bias=bias)
        self.platform, limits = platform_model.step_platform(
            self.platform, self.wheel_cmd, self.t, dt,
            arm_model.arm_com_forward(self.arm.q), self.arm_com_home,
            platform_model.PlatformNoise.draw(self.rng), self.wheel_errors, v_cap=self._protective_speed_cap(dt) if self.safety_layer else math.inf)
        c.safety_platform_slowdowns += limits.protective
        c.platform_speed_clips += limits.speed + limits.yaw_rate
        c.platform_accel_clips += limits.accel + limits.yaw_acc

        arm = self._arm_samples()  # the arm does not move again this step
        self._step_movers(dt, arm)
        self.tick += 1
        self.t = self.tick * dt
        self._step_gripper(dt)
        self._update_contacts(arm)
        if not self.timed_out and self.t >= self.scenario.max_time - 1e-9:
            self.timed_out = True
            self.events.append({"kind": "timeout", "t": self.t})

    def _protective_speed_cap(self, dt: float) -> float:
        """The safety laser's protective field: the forward speed (m/s) from which the base still
        stops before what the laser sees (sim/safety.py), from an exact scan of its own."""
        p = self.platform
        c, s = math.cos(p.theta), math.sin(p.theta)
        mx, my, _ = robot.LASER_MOUNT
        circles = self.scenario.circles()
        if len(self.scenario.movers):
            circles = np.vstack([circles, np.column_stack([self.movers(), self.mover_radii()])])
        angles = safety.protective_angles()
        ranges = cast_scan(np.array([p.x + c * mx - s * my, p.y + s * mx + c * my]), p.theta, angles,
                           self.scenario.segments(), circles, robot.LASER_RANGE_MAX)
        return safety.speed_cap(safety.free_distance_ahead(ranges, angles), dt)

    def _arm_map_clearance(self, q: np.ndarray) -> float:
        """Least clearance (m) of the arm at joints q to the map: walls, obstacles, floor and the
        platform body (not the objects, which the gripper is meant to touch)."""
        p = self.platform
        frames = arm_model.arm_base_in_world(p.x, p.y, p.theta) @ kinematics.joint_frames(q)
        points, radii, index = collisions.sample_capsules(arm_model.link_points(frames), arm_model.capsule_radii())
        walls = np.array([np.stack([w.start, w.end]) for w in self.scenario.walls]).reshape(-1, 2, 2)
        body = Obstacle("circle", np.array([p.x, p.y]), robot.PLATFORM_BODY_HEIGHT, radius=robot.FOOTPRINT_RADIUS)
        contact = collisions.arm_contact(points, radii, index, list(arm_model.LINK_NAMES), walls, self.scenario.obstacles,
                                         np.zeros((0, 2)), np.zeros(0), [], {PLATFORM_BODY: {0}}, ((PLATFORM_BODY, body),))
        return contact.clearance

    def _step_movers(self, dt: float, arm) -> None:
        """Each mover walks on along its path unless that would bring it into the robot."""
        sc = self.scenario
        if not sc.movers:
            return
        walked_next = self.mover_walked + np.array([m.speed for m in sc.movers]) * dt
        _, points, radii, _ = arm
        gap_now = self._gap_to_robot(self.movers(), points, radii)
        gap_next = self._gap_to_robot(mover_positions_along(sc, walked_next), points, radii)
        walks = (gap_next >= MOVER_YIELD_GAP) | (gap_next >= gap_now)
        self.counters.mover_waits += int(np.count_nonzero(~walks))
        self.mover_walked = np.where(walks, walked_next, self.mover_walked)

    def _gap_to_robot(self, movers: np.ndarray, points: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Horizontal clearance (n_movers,) from each mover circle to the platform and the arm
        (its capsule samples ``points``, ``radii``)."""
        p = self.platform
        gap = np.linalg.norm(movers - np.array([p.x, p.y]), axis=1) - robot.FOOTPRINT_RADIUS
        to_arm = np.linalg.norm(movers[:, None, :] - points[None, :, :2], axis=2) - radii[None, :]
        return np.minimum(gap, to_arm.min(axis=1)) - self.mover_radii()

    def _take_commands(self, commands: Commands) -> None:
        if commands.wheels is not None:
            self.wheel_cmd = platform_model.WheelCommand(float(commands.wheels[0]), float(commands.wheels[1]), self.t,
                                                         lost=commands.wheels_lost)
        if commands.qd is not None:
            self.arm_cmd = (np.asarray(commands.qd, dtype=float).reshape(kinematics.N_JOINTS).copy(), self.t)
        if commands.close is not None:
            self.close_cmd = bool(commands.close)

    def _graspables(self) -> dict[str, gripper_model.Graspable]:
        sc = self.scenario
        return {o.name: gripper_model.Graspable(self.objects[o.name], o.radius, o.height,
                                                o.size if o.shape == "box" else None, self.object_yaw[o.name])
                for o in sc.objects}

    def _step_gripper(self, dt: float) -> None:
        T_tool = self.tool_pose()
        graspables = self._graspables()
        free = {n: g for n, g in graspables.items() if n != self.gripper.holding}
        held_before = self.gripper.holding
        self.gripper, event = gripper_model.step_gripper(self.gripper, self.close_cmd, dt, T_tool,
                                                         free if held_before is None else graspables)
        if event == "grasp":
            self.held_yaw_offset = self.object_yaw[self.gripper.holding] - _finger_yaw(T_tool)
        if self.gripper.holding is not None:
            self.objects[self.gripper.holding] = gripper_model.held_object_base(T_tool, self.gripper.held_offset)
            self.object_yaw[self.gripper.holding] = _finger_yaw(T_tool) + self.held_yaw_offset
        if event == "grasp":
            self.counters.grasps += 1
            name = self.gripper.holding
            self.events.append({"kind": "grasp", "object": name, "position": self.objects[name].tolist(),
                                "task": self.open_task(name), "t": self.t})
        elif event == "release":
            self.counters.releases += 1
            pos = self.objects[held_before].copy()
            surfaces: list = [(lambda p, ob=ob: ob.footprint_distance(p), ob.height) for ob in self.scenario.obstacles]
            pos[2] = gripper_model.resting_height(pos[:2], float(pos[2]), surfaces)
            self.objects[held_before] = pos
            task = self.open_task(held_before)
            released: dict = {"kind": "release", "object": held_before, "position": pos.tolist(), "task": task, "t": self.t}
            if task is not None:
                error = float(np.linalg.norm(pos - self.scenario.tasks[task].place))
                released["place_error_m"] = error
                if error <= PLACE_TOLERANCE:
                    self.placed_tasks.add(task)
                    self.events.append(released)
                    self.events.append({"kind": "placed", "task": task, "object": held_before,
                                        "place_error_m": error, "t": self.t})
                    return
            self.events.append(released)

    def open_task(self, name: str) -> int | None:
        """Index of the first task picking ``name`` that is not placed yet (None if there is none)."""
        for i, task in enumerate(self.scenario.tasks):
            if task.pick == name and i not in self.placed_tasks:
                return i
        return None

    def _update_contacts(self, arm=None) -> None:
        """Clearances, contacts and collision events now; ``arm``: this step's ``_arm_samples``."""
        sc = self.scenario
        movers, radii = self.movers(), self.mover_radii()
        walls = np.array([np.stack([w.start, w.end]) for w in sc.walls]).reshape(-1, 2, 2)
        p = self.platform
        self.platform_contact = collisions.platform_contact(
            np.array([p.x, p.y]), robot.FOOTPRINT_RADIUS, walls, sc.obstacles, movers, radii)

        frames, points, prad, pidx = self._arm_samples() if arm is None else arm
        tcp = frames[-1, :3, 3]
        cylinders, skip = [], {}
        for o in sc.objects:
            if o.name == self.gripper.holding:
                continue  # a held object moves with the tool: it is checked as a part of the robot below
            base = self.objects[o.name]
            cylinders.append(collisions.Cylinder(o.name, base, o.radius, o.height, o.size if o.shape == "box" else None,
                                                 self.object_yaw[o.name]))
            if np.linalg.norm(tcp[:2] - base[:2]) <= GRASP_ZONE + o.footprint_radius:
                skip[f"object:{o.name}"] = {arm_model.GRIPPER_CAPSULE}
        # The arm must not pass through the body it stands on (its base column sits on top of it).
        body = Obstacle("circle", np.array([p.x, p.y]), robot.PLATFORM_BODY_HEIGHT, radius=robot.FOOTPRINT_RADIUS)
        bodies = ((PLATFORM_BODY, body),)
        skip[PLATFORM_BODY] = {0}
        names = list(arm_model.LINK_NAMES)
        grip = pidx == arm_model.GRIPPER_CAPSULE
        # Arm links and gripper apart: their least clearances are reported separately.
        links_contact = collisions.arm_contact(points[~grip], prad[~grip], pidx[~grip], names, walls, sc.obstacles,
                                               movers, radii, cylinders, skip, bodies)
        gripper_contact = collisions.arm_contact(points[grip], prad[grip], pidx[grip], names, walls, sc.obstacles,
                                                 movers, radii, cylinders, skip, bodies)
        self.arm_contact = min(links_contact, gripper_contact)
        self.held_contact = collisions.Contact(math.inf, HELD_PART, "")
        held_samples = None
        if self.gripper.holding is not None:
            held = sc.object(self.gripper.holding)
            hp, hr = held_samples = collisions.held_object_axis(self.objects[held.name], held.footprint_radius, held.height)
            self.held_contact = collisions.arm_contact(hp, hr, np.zeros(len(hp), dtype=int), [HELD_PART], walls,
                                                       sc.obstacles, movers, radii, cylinders, {}, bodies)
        self.min_platform_clearance = min(self.min_platform_clearance, self.platform_contact.clearance)
        self.min_arm_clearance = min(self.min_arm_clearance, self.arm_contact.clearance)
        for part, contact in (("arm", links_contact), ("gripper", gripper_contact), ("held_object", self.held_contact)):
            self.min_part_clearance[part] = min(self.min_part_clearance[part], contact.clearance)

        touching: dict[str, collisions.Contact] = {}
        for contact in (self.platform_contact, self.arm_contact, self.held_contact):
            if contact.clearance < 0.0:
                touching[f"{contact.part}|{contact.thing}"] = contact
        for pair in sorted(set(touching) - self.in_contact):
            part, thing = pair.split("|")
            self.counters.collisions += 1
            event = {"kind": "collision", "part": part, "with": thing, "t": self.t, "depth": -touching[pair].clearance}
            if part == HELD_PART:
                event["object"] = self.gripper.holding
            self.events.append(event)
        self.in_contact = set(touching)
        self._push_objects(cylinders, skip, points, prad, pidx, held_samples)

    def _push_objects(self, free, skip, points, radii, capsule, held_samples) -> None:
        """The robot shoves the free objects it cuts into: each one (``free``: collisions.Cylinder)
        standing on a surface or the floor (within PUSH_SUPPORT_TOLERANCE)
        penetrated by an arm link, the gripper (but the object in its mouth, ``skip``) or the held
        object is moved sideways out of the deepest penetration, and falls to the surface under it
        if it leaves its own. The contact has already counted as a collision (``_update_contacts``);
        the move is summed in ``pushed`` and shows in the object's final position (metrics.json)."""
        for cyl in free:
            excluded = skip.get(f"object:{cyl.name}", set())
            keep = ~np.isin(capsule, list(excluded)) if excluded else np.ones(len(points), dtype=bool)
            pts, rad = points[keep], radii[keep]
            if held_samples is not None:
                pts, rad = np.vstack([pts, held_samples[0]]), np.concatenate([rad, held_samples[1]])
            push = collisions.object_push(pts, rad, cyl)
            amount = float(np.linalg.norm(push))
            if amount <= 0.0:
                continue
            pos = self.objects[cyl.name].copy()
            surfaces: list = [(lambda p, ob=ob: ob.footprint_distance(p), ob.height) for ob in self.scenario.obstacles]
            if abs(gripper_model.resting_height(pos[:2], float(pos[2]), surfaces) - pos[2]) > PUSH_SUPPORT_TOLERANCE:
                continue  # not standing on anything (a scenario may start an object in the air): nothing to slide on
            pos[:2] += push
            pos[2] = gripper_model.resting_height(pos[:2], float(pos[2]), surfaces)
            self.objects[cyl.name] = pos
            self.pushed[cyl.name] += amount

    def drain_events(self) -> list[dict]:
        """Events since the last call, oldest first."""
        out, self.events = self.events, []
        return out
