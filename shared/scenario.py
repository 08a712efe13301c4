"""Scenario files (docs/scenarios.md): loading, validation and the static geometry they describe.

A scenario is a TOML file; ``load_scenario(path)`` returns a frozen ``Scenario`` or raises
``ScenarioError(file, field, message)`` naming the offending field (``obstacles[2].center``).
Units: metres, radians, seconds; world frame x right, y up, z up from the floor.

Optional fields and their defaults: ``robot.arm_home`` (``robot.ARM_HOME``), ``walls``,
``obstacles``, ``movers``, ``objects``, ``tasks`` (empty), ``obstacles[].yaw`` (0),
``obstacles[].height`` (``DEFAULT_OBSTACLE_HEIGHT``), ``movers[].loop`` (true).
Unknown keys are refused, so a typo in an optional field cannot silently fall back to its default.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shared import kinematics, robot
from shared.exceptions import MobmanError
from shared.geometry import point_segment_distance
from shared.sensor_config import SensorConfig, SensorConfigError, sensor_config

DEFAULT_SCENARIO = Path(__file__).resolve().parent / "scenarios" / "paper.toml"

# An obstacle without a height is a full-height thing (a pillar, a cupboard) the arm cannot reach over.
DEFAULT_OBSTACLE_HEIGHT = 2.0  # m

# A mover is a walking person this tall (the simulator's contacts, the viewer's cylinders).
MOVER_HEIGHT = 1.8  # m

# Walls are this high: the camera draws them so, the arm's obstacles reach this far up.
WALL_HEIGHT = 2.5  # m

# An object counts as placed within this distance of its place point (the run's evaluation and the sim).
PLACE_TOLERANCE = 0.05  # m

# A resting object may touch a surface; tops within this distance count as "on" it, not "in" it.
SURFACE_TOLERANCE = 0.01  # m

# LWR 4 reach from the shoulder (joint 2 axis) to the tool centre point, fully stretched:
# d3 + d5 + d7 of the DH table (shared/kinematics.py) + the gripper's tool offset.
LWR_SHOULDER_HEIGHT = float(kinematics.DH_D[0])  # m, d1: arm base to the shoulder
LWR_STRETCHED_REACH = float(kinematics.DH_D[2] + kinematics.DH_D[4] + kinematics.DH_D[6]) + robot.TOOL_OFFSET  # m, = 1.028
# Only this fraction of the stretched reach is usable: a straight arm is singular.
REACH_USE_FRACTION = 0.85
# The tool must work this far beyond the platform footprint (the grasped object's radius and a margin).
REACH_MARGIN = 0.10  # m


def reachable_tool_height_band() -> tuple[float, float]:
    """Heights (m, world z) the tool centre point can work at beside the platform.

    The tool must be at least ``FOOTPRINT_RADIUS + REACH_MARGIN`` in front of the platform
    origin (the platform cannot come closer to a surface); within the usable reach sphere
    around the shoulder that leaves a vertical band of ± sqrt(R² − r_h²) around the shoulder.
    With the constants of shared/robot.py: shoulder at 0.93 m, band about [0.18, 1.68] m.
    """
    shoulder_z = robot.ARM_MOUNT[2] + LWR_SHOULDER_HEIGHT
    reach = REACH_USE_FRACTION * LWR_STRETCHED_REACH
    r_h = robot.FOOTPRINT_RADIUS + REACH_MARGIN - robot.ARM_MOUNT[0]
    half = math.sqrt(max(reach * reach - r_h * r_h, 0.0))
    return shoulder_z - half, shoulder_z + half


class ScenarioError(MobmanError, ValueError):
    """A scenario file that cannot be used: which file, which field, what is wrong.

    A MobmanError, so every service refuses to start on it with exit code 2 (runtime.main_for).
    """

    def __init__(self, file: str | Path, field: str, message: str):
        self.file = str(file)
        self.field = field
        self.message = message
        super().__init__(f"{self.file}: {field}: {message}")


@dataclass(frozen=True)
class RobotStart:
    """start (3,) [x, y, theta] of the platform in the world; arm_home (7,) rad."""

    start: np.ndarray
    arm_home: np.ndarray


@dataclass(frozen=True)
class Wall:
    """A dominating line of the map: start (2,), end (2,) in m."""

    start: np.ndarray
    end: np.ndarray


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle. shape "circle" uses radius; "box" uses size (2,) [sx, sy] and yaw (rad).

    center (2,) m; height (m) of its top: tables and boxes are surfaces objects rest on.
    """

    shape: str
    center: np.ndarray
    height: float
    radius: float = 0.0
    size: np.ndarray = field(default_factory=lambda: np.zeros(2))
    yaw: float = 0.0

    def corners(self) -> np.ndarray:
        """Box corners (4, 2), counter-clockwise, in the world. Only for boxes."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.size[0] / 2.0, self.size[1] / 2.0
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        R = np.array([[c, -s], [s, c]])
        return local @ R.T + self.center

    def footprint_distance(self, p) -> float:
        """Signed distance (m) from a floor point p (2,) to the footprint: negative inside."""
        p = np.asarray(p, dtype=float)[:2]
        if self.shape == "circle":
            return float(np.linalg.norm(p - self.center) - self.radius)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = p - self.center
        local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        q = np.abs(local) - self.size / 2.0
        outside = float(np.linalg.norm(np.maximum(q, 0.0)))
        inside = float(min(max(q[0], q[1]), 0.0))
        return outside + inside


@dataclass(frozen=True)
class Mover:
    """A dynamic circular obstacle (a person) walking at speed (m/s) along waypoints (K, 2)."""

    radius: float
    speed: float
    waypoints: np.ndarray
    loop: bool = True


@dataclass(frozen=True)
class GraspObject:
    """A graspable object with a green marker band: position (3,) of its base centre, height (m).

    shape "cylinder" (the default): an upright cylinder of ``radius``. shape "box": an upright
    cuboid with sides ``size`` (2,) [sx, sy] along its own axes, turned ``yaw`` (rad) about z;
    its ``radius`` is then half its narrower side (the half-width the fingers close across when
    they approach a face, and the inscribed cylinder every cylinder-only user sees).
    """

    name: str
    position: np.ndarray
    radius: float
    height: float
    shape: str = "cylinder"
    size: np.ndarray = field(default_factory=lambda: np.zeros(2))
    yaw: float = 0.0
    marker: float | None = None  # m above the base: the marker band's centre, the side-grasp point (None: the rule)

    @property
    def grasp_height(self) -> float:
        """Height (m) of the marker band's centre over the base: where the object is side-grasped.
        The scenario's ``marker_height``, else ``shared.robot.marker_height(height)``."""
        return robot.marker_height(self.height) if self.marker is None else float(self.marker)

    @property
    def footprint_radius(self) -> float:
        """Radius (m) of the circle round the object's footprint: its radius, or a box's half diagonal."""
        if self.shape == "box":
            return float(np.linalg.norm(self.size) / 2.0)
        return self.radius

    def footprint_distance(self, p, position=None, yaw=None) -> float:
        """Signed distance (m) from a floor point p (2,) to the object's footprint (< 0 inside),
        standing at ``position`` (default: where the scenario puts it), turned ``yaw`` (a box)."""
        base = self.position if position is None else np.asarray(position, dtype=float)
        ob = Obstacle(self.shape if self.shape == "box" else "circle", base[:2], self.height, radius=self.radius,
                      size=self.size, yaw=self.yaw if yaw is None else yaw)
        return ob.footprint_distance(p)


@dataclass(frozen=True)
class Task:
    """Pick the object named ``pick`` and put its base at ``place`` (3,)."""

    pick: str
    place: np.ndarray


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    max_time: float
    rate: float
    robot: RobotStart
    walls: list[Wall]
    obstacles: list[Obstacle]
    movers: list[Mover]
    objects: list[GraspObject]
    tasks: list[Task]
    path: Path | None = None
    sensors: SensorConfig = field(default_factory=SensorConfig)  # [sensors]: error models (shared/sensor_config.py)

    def segments(self) -> np.ndarray:
        """Walls and box edges as 2-D line segments (M, 2, 2): [[x0, y0], [x1, y1]]."""
        segs = [np.stack([w.start, w.end]) for w in self.walls]
        for ob in self.obstacles:
            if ob.shape == "box":
                c = ob.corners()
                segs.extend(np.stack([c[i], c[(i + 1) % 4]]) for i in range(4))
        if not segs:
            return np.zeros((0, 2, 2))
        return np.array(segs, dtype=float)

    def circles(self) -> np.ndarray:
        """Static circle obstacles (K, 3): [cx, cy, r]."""
        rows = [[ob.center[0], ob.center[1], ob.radius] for ob in self.obstacles if ob.shape == "circle"]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def object(self, name: str) -> GraspObject:
        """The object called name (KeyError if none)."""
        for ob in self.objects:
            if ob.name == name:
                return ob
        raise KeyError(name)


# --- parsing -----------------------------------------------------------------------------------


class _Reader:
    """Typed field access that raises ScenarioError with the field's full name."""

    def __init__(self, file: str | Path):
        self.file = file

    def fail(self, field_name: str, message: str) -> ScenarioError:
        return ScenarioError(self.file, field_name, message)

    def table(self, data: dict, name: str, prefix: str, allowed: set[str], required: bool = True) -> dict:
        if name not in data:
            if required:
                raise self.fail(prefix + name, "missing field (a table)")
            return {}
        value = data[name]
        if not isinstance(value, dict):
            raise self.fail(prefix + name, f"expected a table, got {type(value).__name__}")
        self.no_unknown(value, prefix + name + ".", allowed)
        return value

    def no_unknown(self, table: dict, prefix: str, allowed: set[str]) -> None:
        for key in table:
            if key not in allowed:
                raise self.fail(prefix + key, f"unknown field (allowed: {', '.join(sorted(allowed))})")

    def array_of_tables(self, data: dict, name: str) -> list[dict]:
        value = data.get(name, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(name, "expected an array of tables ([[" + name + "]])")
        return value

    def get(self, table: dict, key: str, prefix: str, default: Any = ...) -> Any:
        if key not in table:
            if default is ...:
                raise self.fail(prefix + key, "missing field")
            return default
        return table[key]

    def number(self, table: dict, key: str, prefix: str, default: Any = ..., positive: bool = False,
               nonnegative: bool = False) -> float:
        value = self.get(table, key, prefix, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(prefix + key, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(prefix + key, f"expected a finite number, got {value}")
        if positive and value <= 0.0:
            raise self.fail(prefix + key, f"must be > 0, got {value}")
        if nonnegative and value < 0.0:
            raise self.fail(prefix + key, f"must be >= 0, got {value}")
        return value

    def integer(self, table: dict, key: str, prefix: str) -> int:
        value = self.get(table, key, prefix)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(prefix + key, f"expected an integer, got {type(value).__name__} {value!r}")
        return value

    def string(self, table: dict, key: str, prefix: str, default: Any = ...) -> str:
        value = self.get(table, key, prefix, default)
        if not isinstance(value, str) or not value:
            raise self.fail(prefix + key, f"expected a non-empty string, got {value!r}")
        return value

    def boolean(self, table: dict, key: str, prefix: str, default: bool) -> bool:
        value = self.get(table, key, prefix, default)
        if not isinstance(value, bool):
            raise self.fail(prefix + key, f"expected true or false, got {value!r}")
        return value

    def vector(self, table: dict, key: str, prefix: str, n: int, default: Any = ...) -> np.ndarray:
        value = self.get(table, key, prefix, default)
        if (not isinstance(value, (list, tuple)) or len(value) != n
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise self.fail(prefix + key, f"expected a list of {n} numbers, got {value!r}")
        arr = np.array(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.fail(prefix + key, f"expected finite numbers, got {value!r}")
        return arr

    def points(self, table: dict, key: str, prefix: str) -> np.ndarray:
        value = self.get(table, key, prefix)
        if not isinstance(value, list) or not value:
            raise self.fail(prefix + key, "expected a non-empty list of [x, y] points")
        out = np.zeros((len(value), 2))
        for i, pt in enumerate(value):
            out[i] = self.vector({f"{key}[{i}]": pt}, f"{key}[{i}]", prefix, 2)
        return out


_TOP_KEYS = {"name", "seed", "max_time", "rate", "robot", "walls", "obstacles", "movers", "objects", "tasks", "sensors"}


# Bounds of a scenario: far beyond any real one (the bundled and generated ones have at most a few
# dozen of each), small enough that every process parses and simulates it quickly (10,000
# obstacles ran 6 ticks in 40 s). Each refusal names its limit.
MAX_FILE_BYTES = 1_000_000
MAX_ITEMS = {"walls": 500, "obstacles": 200, "movers": 20, "objects": 50, "tasks": 50}


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises:
        ScenarioError: the file is missing, is not TOML, or a field is missing, of the wrong
            type or describes an impossible world (see ``validate_scenario``).
    """
    if not str(path).strip():
        raise ScenarioError("''", "(file)", "empty path: name a scenario file, or leave --scenario out for the default")
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(path, "(file)", f"{size} bytes: larger than the limit of {MAX_FILE_BYTES} bytes")
        text = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(path, "(file)", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(path, "(toml)", f"not valid TOML: {exc}") from exc
    scenario = parse_scenario(data, path)
    validate_scenario(scenario)
    return scenario


def parse_scenario(data: dict, file: str | Path = "<scenario>") -> Scenario:
    """Turn the TOML tables into typed records; checks types and shapes, not the geometry."""
    r = _Reader(file)
    r.no_unknown(data, "", _TOP_KEYS)
    for name, limit in MAX_ITEMS.items():
        items = data.get(name)
        if isinstance(items, list) and len(items) > limit:
            raise r.fail(name, f"{len(items)} entries: more than the limit of {limit}")
    robot_table = r.table(data, "robot", "", {"start", "arm_home"})
    start = r.vector(robot_table, "start", "robot.", 3)
    arm_home = r.vector(robot_table, "arm_home", "robot.", 7, default=list(robot.ARM_HOME))

    walls = []
    for i, t in enumerate(r.array_of_tables(data, "walls")):
        p = f"walls[{i}]."
        r.no_unknown(t, p, {"from", "to"})
        a, b = r.vector(t, "from", p, 2), r.vector(t, "to", p, 2)
        if np.linalg.norm(b - a) < 1e-6:
            raise r.fail(p + "to", "a wall must have a length (from == to)")
        walls.append(Wall(a, b))

    obstacles = []
    for i, t in enumerate(r.array_of_tables(data, "obstacles")):
        p = f"obstacles[{i}]."
        shape = r.string(t, "shape", p)
        center = r.vector(t, "center", p, 2)
        height = r.number(t, "height", p, default=DEFAULT_OBSTACLE_HEIGHT, positive=True)
        if shape == "circle":
            r.no_unknown(t, p, {"shape", "center", "radius", "height"})
            obstacles.append(Obstacle("circle", center, height, radius=r.number(t, "radius", p, positive=True)))
        elif shape == "box":
            r.no_unknown(t, p, {"shape", "center", "size", "yaw", "height"})
            size = r.vector(t, "size", p, 2)
            if np.any(size <= 0.0):
                raise r.fail(p + "size", f"both sides must be > 0, got {size.tolist()}")
            obstacles.append(Obstacle("box", center, height, size=size, yaw=r.number(t, "yaw", p, default=0.0)))
        else:
            raise r.fail(p + "shape", f"expected \"circle\" or \"box\", got {shape!r}")

    movers = []
    for i, t in enumerate(r.array_of_tables(data, "movers")):
        p = f"movers[{i}]."
        r.no_unknown(t, p, {"radius", "speed", "waypoints", "loop"})
        movers.append(Mover(
            radius=r.number(t, "radius", p, positive=True),
            speed=r.number(t, "speed", p, nonnegative=True),
            waypoints=r.points(t, "waypoints", p),
            loop=r.boolean(t, "loop", p, default=True),
        ))

    objects: list[GraspObject] = []
    for i, t in enumerate(r.array_of_tables(data, "objects")):
        p = f"objects[{i}]."
        shape = r.string(t, "shape", p, default="cylinder")
        name = r.string(t, "name", p)
        if any(o.name == name for o in objects):
            raise r.fail(p + "name", f"duplicate object name {name!r}")
        position, height = r.vector(t, "position", p, 3), r.number(t, "height", p, positive=True)
        marker = r.number(t, "marker_height", p, default=None) if "marker_height" in t else None
        if marker is not None and not (robot.MARKER_BAND_HEIGHT / 2.0 <= marker <= height - robot.MARKER_BAND_HEIGHT / 2.0):
            raise r.fail(p + "marker_height", f"the {robot.MARKER_BAND_HEIGHT} m band must lie on the object: "
                         f"{robot.MARKER_BAND_HEIGHT / 2.0:.3f} <= marker_height <= height - {robot.MARKER_BAND_HEIGHT / 2.0:.3f}, got {marker}")
        if shape == "cylinder":
            r.no_unknown(t, p, {"name", "shape", "position", "radius", "height", "marker_height"})
            objects.append(GraspObject(name, position, r.number(t, "radius", p, positive=True), height, marker=marker))
        elif shape == "box":
            r.no_unknown(t, p, {"name", "shape", "position", "size", "yaw", "height", "marker_height"})
            size = r.vector(t, "size", p, 2)
            if np.any(size <= 0.0):
                raise r.fail(p + "size", f"both sides must be > 0, got {size.tolist()}")
            objects.append(GraspObject(name, position, float(size.min()) / 2.0, height, shape="box", size=size,
                                       yaw=r.number(t, "yaw", p, default=0.0), marker=marker))
        else:
            raise r.fail(p + "shape", f"expected \"cylinder\" or \"box\", got {shape!r}")

    tasks = []
    for i, t in enumerate(r.array_of_tables(data, "tasks")):
        p = f"tasks[{i}]."
        r.no_unknown(t, p, {"pick", "place"})
        tasks.append(Task(pick=r.string(t, "pick", p), place=r.vector(t, "place", p, 3)))

    sensors_table = data.get("sensors", {})
    if not isinstance(sensors_table, dict):
        raise r.fail("sensors", f"expected a table, got {type(sensors_table).__name__}")
    try:
        sensors = sensor_config(sensors_table)
    except SensorConfigError as exc:
        raise r.fail("sensors." + exc.field, exc.message) from exc
    for k in sensors.unmapped_obstacles:
        if k >= len(obstacles):
            raise r.fail("sensors.unmapped_obstacles", f"index {k}: the scenario has {len(obstacles)} obstacles")

    return Scenario(
        name=r.string(data, "name", ""),
        seed=r.integer(data, "seed", ""),
        max_time=r.number(data, "max_time", "", positive=True),
        rate=r.number(data, "rate", "", positive=True),
        robot=RobotStart(start, arm_home),
        walls=walls,
        obstacles=obstacles,
        movers=movers,
        objects=objects,
        tasks=tasks,
        path=Path(file) if not isinstance(file, Path) else file,
        sensors=sensors,
    )


def robot_map(sc: Scenario) -> Scenario:
    """The scenario as the robot's map: without the obstacles ``[sensors] unmapped_obstacles`` names
    (the world has them, the map the robot is given does not). The scenario itself when there are none."""
    missing = set(sc.sensors.unmapped_obstacles)
    if not missing:
        return sc
    kept = [ob for i, ob in enumerate(sc.obstacles) if i not in missing]
    return replace(sc, obstacles=kept, sensors=replace(sc.sensors, unmapped_obstacles=()))


def _wall_distance(sc: Scenario, p: np.ndarray) -> float:
    if not sc.walls:
        return math.inf
    return min(point_segment_distance(p, w.start, w.end)[0] for w in sc.walls)


def validate_scenario(sc: Scenario) -> None:
    """Check that the world is possible and the tasks can be done.

    Raises:
        ScenarioError: seed negative; the platform starts overlapping a wall or obstacle; an
            object (or a place) lies inside an obstacle or a wall; an object is wider than the
            gripper's stroke; a task names an unknown
            object; a place puts the tool outside ``reachable_tool_height_band()``.
    """
    file = sc.path if sc.path is not None else "<scenario>"
    if sc.seed < 0:
        raise ScenarioError(file, "seed", f"must be >= 0, got {sc.seed}")
    outside = np.abs(sc.robot.arm_home) > kinematics.JOINT_LIMITS
    if np.any(outside):
        j = int(np.argmax(outside))
        raise ScenarioError(file, "robot.arm_home",
                            f"joint {j + 1} outside the LWR limits (±{math.degrees(kinematics.JOINT_LIMITS[j]):.0f}°)")

    xy = sc.robot.start[:2]
    for i, ob in enumerate(sc.obstacles):
        d = ob.footprint_distance(xy)
        if d < robot.FOOTPRINT_RADIUS:
            raise ScenarioError(file, "robot.start",
                                f"platform footprint (radius {robot.FOOTPRINT_RADIUS} m) overlaps obstacles[{i}] "
                                f"(distance {d:.3f} m from its edge)")
    if _wall_distance(sc, xy) < robot.FOOTPRINT_RADIUS:
        raise ScenarioError(file, "robot.start",
                            f"platform footprint (radius {robot.FOOTPRINT_RADIUS} m) overlaps a wall")

    for i, obj in enumerate(sc.objects):
        if 2.0 * obj.radius > robot.GRIPPER_MAX_OPENING:
            raise ScenarioError(file, f"objects[{i}].{'size' if obj.shape == 'box' else 'radius'}",
                                f"{'narrower side' if obj.shape == 'box' else 'diameter'} {2 * obj.radius:.3f} m is too wide for the gripper "
                                f"(stroke {robot.GRIPPER_MAX_OPENING} m)")
        _check_resting_volume(sc, file, f"objects[{i}].position", obj.position, obj.footprint_radius, "object")

    names = {o.name for o in sc.objects}
    low, high = reachable_tool_height_band()
    for i, task in enumerate(sc.tasks):
        if task.pick not in names:
            known = ", ".join(sorted(names)) or "none"
            raise ScenarioError(file, f"tasks[{i}].pick", f"unknown object {task.pick!r} (objects: {known})")
        obj = sc.object(task.pick)
        grasp_z = task.place[2] + obj.height / 2.0
        if task.place[2] < 0.0 or not (low <= grasp_z <= high):
            raise ScenarioError(file, f"tasks[{i}].place",
                                f"place height {task.place[2]:.3f} m puts the tool at {grasp_z:.3f} m, outside "
                                f"the arm's reachable band [{low:.2f}, {high:.2f}] m")
        _check_resting_volume(sc, file, f"tasks[{i}].place", task.place, obj.footprint_radius, "place")


def _check_resting_volume(sc: Scenario, file, field_name: str, base: np.ndarray, radius: float, what: str) -> None:
    """An upright cylinder standing at base must not cut into an obstacle or a wall."""
    for j, ob in enumerate(sc.obstacles):
        overlaps = ob.footprint_distance(base[:2]) < radius
        below_top = base[2] < ob.height - SURFACE_TOLERANCE
        if overlaps and below_top:
            raise ScenarioError(file, field_name,
                                f"{what} at {base.tolist()} is inside obstacles[{j}] (top at {ob.height} m)")
    if base[2] < -SURFACE_TOLERANCE:
        raise ScenarioError(file, field_name, f"{what} is below the floor (z = {base[2]})")
    if _wall_distance(sc, base[:2]) < radius:
        raise ScenarioError(file, field_name, f"{what} at {base.tolist()} is inside a wall")
