"""Draw scenarios from a profile, check them, write ordinary scenario TOMLs (docs/campaign.md).

Scenario ``index`` of a campaign with seed ``seed`` comes from its own random stream
(``numpy.random.default_rng([seed, index, crc32(profile)])``), so it does not depend on how many
scenarios the campaign has, and the same seed always writes the same bytes. A draw that breaks a
rule (a gap below the profile's ``min_passage``, a stand point no one can reach, a walkway through
a stand point) is thrown away whole and drawn again from the same stream.
"""

from __future__ import annotations

import json
import math
import zlib
from pathlib import Path
from typing import NamedTuple

import numpy as np

from shared import robot
from shared.campaign.feasibility import STAND_DISTANCE, check_reachable, footprint_distances, segment_distances
from shared.campaign.profiles import Profile
from shared.scenario import Obstacle, ScenarioError, parse_scenario, validate_scenario

RATE = 20.0  # Hz, the paper's control rate
MAX_ATTEMPTS = 500  # draws per scenario before the profile is declared too tight
PLACE_TRIES = 200  # positions tried for one obstacle, start or walkway within a draw
START_CLEARANCE = robot.FOOTPRINT_RADIUS + 0.15  # m, start pose from every wall and obstacle
# A walkway keeps this far (beyond both radii) from the start and every stand point: a person who has
# to walk through the spot where the robot stands blocks it (docs/scenarios.md, mover-crossing).
WALKWAY_STAND_CLEARANCE = 0.25  # m
WALKWAY_MIN_LENGTH = 1.5  # m
CORNER_KEEP_OUT = 0.15  # m, an object stays this far from the side edges of its surface
SENSOR_PROFILES = ("realistic", "ideal")


class GenerationError(ValueError):
    """A profile whose rules cannot be met (no feasible draw in MAX_ATTEMPTS)."""


class Generated(NamedTuple):
    """One scenario: its name, its TOML text, the table data, the stand points the check used, attempts taken."""

    name: str
    text: str
    data: dict
    stand_points: dict[str, list[float]]
    attempts: int


class _Draw:
    """One attempt at a scenario: the shapes placed so far in a W x H room."""

    def __init__(self, rng: np.random.Generator, profile: Profile):
        self.rng, self.p = rng, profile
        self.W = self.uniform(profile.room_x)
        self.H = self.uniform(profile.room_y)
        self.shapes: list[Obstacle] = []

    def uniform(self, r: tuple[float, float], digits: int = 3) -> float:
        lo, hi = r
        return lo if lo == hi else round(float(self.rng.uniform(lo, hi)), digits)

    def count(self, c: tuple[int, int]) -> int:
        return int(self.rng.integers(c[0], c[1] + 1))

    def wall_gap(self, ob: Obstacle) -> float:
        pts = ob.corners() if ob.shape == "box" else ob.center[None, :]
        r = 0.0 if ob.shape == "box" else ob.radius
        return float(min(pts[:, 0].min(), self.W - pts[:, 0].max(), pts[:, 1].min(), self.H - pts[:, 1].max())) - r

    def fits(self, ob: Obstacle) -> bool:
        """At least min_passage from the walls and from every shape placed so far."""
        gap = self.p.min_passage
        if self.wall_gap(ob) < gap:
            return False
        outer, inner = _bounding_radius(ob), _inner_radius(ob)
        for other in self.shapes:
            between = float(np.linalg.norm(ob.center - other.center))
            if between - inner - _inner_radius(other) < gap:
                return False  # even the circles inscribed in the two are too close
            if between - outer - _bounding_radius(other) < gap and shape_gap(ob, other) < gap:
                return False
        return True

    def place(self, make) -> Obstacle | None:
        """Try PLACE_TRIES centres for the shape ``make(center)``; keep the first that fits."""
        lo = self.p.min_passage  # nearer a wall it could never fit
        centers = np.round(self.rng.uniform([lo, lo], [self.W - lo, self.H - lo], size=(PLACE_TRIES, 2)), 3)
        inner = _inner_radius(make(centers[0]))
        hopeless = np.zeros(PLACE_TRIES, dtype=bool)
        for other in self.shapes:  # even the circles inscribed in the two are too close: no need to look closer
            hopeless |= np.linalg.norm(centers - other.center, axis=1) - inner - _inner_radius(other) < lo
        for center in centers[~hopeless]:
            ob = make(center)
            if self.fits(ob):
                self.shapes.append(ob)
                return ob
        return None

    def clearance(self, pts: np.ndarray) -> np.ndarray:
        out = np.minimum.reduce([pts[:, 0], self.W - pts[:, 0], pts[:, 1], self.H - pts[:, 1]])
        for ob in self.shapes:
            out = np.minimum(out, footprint_distances(ob, pts))
        return out


def shape_gap(a: Obstacle, b: Obstacle) -> float:
    """Free distance (m) between two footprints, exact; negative (-1) when they overlap."""
    if a.shape == "circle":
        return float(footprint_distances(b, a.center[None, :])[0]) - a.radius
    if b.shape == "circle":
        return shape_gap(b, a)
    ca, cb = a.corners(), b.corners()
    if not _separated(ca, cb):
        return -1.0
    # two disjoint convex polygons are nearest at a corner of one of them
    return float(min(footprint_distances(b, ca).min(), footprint_distances(a, cb).min()))


def _separated(ca: np.ndarray, cb: np.ndarray) -> bool:
    """Separating-axis test of two boxes' corners (4, 2): true when they do not overlap."""
    for corners in (ca, cb):
        for i in range(2):
            edge = corners[i + 1] - corners[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = ca @ axis, cb @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return True
    return False


def _bounding_radius(ob: Obstacle) -> float:
    return ob.radius if ob.shape == "circle" else float(np.linalg.norm(ob.size)) / 2.0


def _inner_radius(ob: Obstacle) -> float:
    return ob.radius if ob.shape == "circle" else float(np.min(ob.size)) / 2.0


_SIDES = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))  # outward normals of a box's sides, box frame


def _on_surface(d: _Draw, surface: Obstacle, edge_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """A point on the surface ``edge_distance`` in from one side (drawn), and the stand point in front of it."""
    k = int(d.rng.integers(0, 4))
    normal = np.array(_SIDES[k])
    along = np.array([-normal[1], normal[0]])
    half_depth = surface.size[k % 2] / 2.0  # along the normal
    half_width = surface.size[(k + 1) % 2] / 2.0
    offset = d.uniform((-(half_width - CORNER_KEEP_OUT), half_width - CORNER_KEEP_OUT))
    c, s = math.cos(surface.yaw), math.sin(surface.yaw)
    R = np.array([[c, -s], [s, c]])
    point = surface.center + R @ (normal * (half_depth - edge_distance) + along * offset)
    stand = surface.center + R @ (normal * (half_depth + STAND_DISTANCE) + along * offset)
    return np.round(point, 3), np.round(stand, 3)


def _surface(d: _Draw, height_range: tuple[float, float]) -> Obstacle | None:
    p = d.p
    size = np.array([d.uniform(p.surface_side), d.uniform(p.surface_side)])
    height = d.uniform(height_range)
    yaw = d.uniform((0.0, math.pi), 4) if p.surface_yaw_any else [0.0, round(math.pi / 2, 4)][int(d.rng.integers(0, 2))]
    return d.place(lambda center: Obstacle("box", center, height, size=size, yaw=yaw))


def _obstacle(d: _Draw) -> Obstacle | None:
    p = d.p
    if d.rng.uniform() < p.circle_fraction:
        radius = d.uniform(p.pillar_radius)
        return d.place(lambda center: Obstacle("circle", center, 2.0, radius=radius))
    size = np.array([d.uniform(p.box_side), d.uniform(p.box_side)])
    height = d.uniform(p.box_height)
    yaw = d.uniform((0.0, math.pi), 4)
    return d.place(lambda center: Obstacle("box", center, height, size=size, yaw=yaw))


def _start(d: _Draw) -> list[float] | None:
    p = d.p
    for _ in range(PLACE_TRIES):
        x = round(d.W * float(d.rng.uniform(*p.start_x_fraction)), 3)
        y = round(float(d.rng.uniform(0.0, d.H)), 3)
        if d.clearance(np.array([[x, y]]))[0] >= START_CLEARANCE:
            return [x, y, d.uniform(p.start_heading, 4)]
    return None


def _walkway(d: _Draw, radius: float, keep_clear: list[np.ndarray]) -> list[list[float]] | None:
    """Two waypoints whose straight walk stays clear of obstacles, the start and every stand point."""
    for _ in range(PLACE_TRIES):
        a, b = np.round(d.rng.uniform([0.0, 0.0], [d.W, d.H], size=(2, 2)), 3)
        length = float(np.linalg.norm(b - a))
        if length < WALKWAY_MIN_LENGTH:
            continue
        path = a + np.linspace(0.0, 1.0, int(length / 0.05) + 2)[:, None] * (b - a)
        if d.clearance(path).min() < radius + 0.10:
            continue
        far = robot.FOOTPRINT_RADIUS + radius + WALKWAY_STAND_CLEARANCE
        if keep_clear and segment_distances(a, b, np.array(keep_clear)).min() < far:
            continue
        return [a.tolist(), b.tolist()]
    return None


def _draw(rng: np.random.Generator, profile: Profile, name: str, max_time: float | None) -> tuple[dict, dict] | None:
    """One attempt: the scenario as TOML-shaped data and its stand points, or None when a rule failed."""
    d = _Draw(rng, profile)
    n_tasks = d.count(profile.tasks)
    tasks, objects, stands = [], [], {}
    pick_surfaces, place_surfaces = [], []
    for i in range(n_tasks):
        pick, place = _surface(d, profile.pick_height), _surface(d, profile.place_height)
        if pick is None or place is None:
            return None
        pick_surfaces.append(pick)
        place_surfaces.append(place)
        radius, height = d.uniform(profile.object_radius), d.uniform(profile.object_height)
        obj_xy, obj_stand = _on_surface(d, pick, d.uniform(profile.edge_distance))
        place_xy, place_stand = _on_surface(d, place, d.uniform(profile.edge_distance))
        obj_name = f"object{i + 1}"
        objects.append({"name": obj_name, "position": [*obj_xy.tolist(), pick.height], "radius": radius, "height": height})
        tasks.append({"pick": obj_name, "place": [*place_xy.tolist(), place.height]})
        stands[f"pick {obj_name}"], stands[f"place {obj_name}"] = obj_stand, place_stand
    others = []
    for _ in range(d.count(profile.obstacles)):
        ob = _obstacle(d)
        if ob is None:
            return None
        others.append(ob)
    start = _start(d)
    if start is None:
        return None
    movers = []
    keep_clear = [np.array(start[:2])] + list(stands.values())
    for _ in range(d.count(profile.movers)):
        radius, speed = d.uniform(profile.mover_radius), d.uniform(profile.mover_speed)
        way = _walkway(d, radius, keep_clear)
        if way is None:
            return None
        movers.append({"radius": radius, "speed": speed, "waypoints": way})

    W, H = d.W, d.H
    data = {
        "name": name,
        "seed": int(rng.integers(0, 2**31 - 1)),
        "max_time": max_time if max_time is not None else profile.max_time_base + profile.max_time_per_task * n_tasks,
        "rate": RATE,
        "robot": {"start": start},
        "walls": [{"from": a, "to": b} for a, b in (([0.0, 0.0], [W, 0.0]), ([W, 0.0], [W, H]),
                                                    ([W, H], [0.0, H]), ([0.0, H], [0.0, 0.0]))],
        "obstacles": ([_obstacle_table(o, f"pick surface of object{i + 1}") for i, o in enumerate(pick_surfaces)]
                      + [_obstacle_table(o, f"place surface of object{i + 1}") for i, o in enumerate(place_surfaces)]
                      + [_obstacle_table(o, "pillar" if o.shape == "circle" else "furniture") for o in others]),
        "movers": movers,
        "objects": objects,
        "tasks": tasks,
    }
    return data, stands


def _obstacle_table(ob: Obstacle, what: str) -> dict:
    table: dict = {"#": what, "shape": ob.shape, "center": ob.center.tolist()}
    if ob.shape == "circle":
        table["radius"] = ob.radius
    else:
        table |= {"size": ob.size.tolist(), "yaw": ob.yaw}
    table["height"] = ob.height
    return table


def generate_scenario(profile: Profile, seed: int, index: int, max_time: float | None = None,
                      sensors: str | None = None, max_attempts: int = MAX_ATTEMPTS) -> Generated:
    """Scenario ``index`` of the campaign (profile, seed): drawn, loaded, checked feasible.

    Raises:
        GenerationError: no draw met the profile's rules in max_attempts (the profile is too tight).
    """
    if sensors is not None and sensors not in SENSOR_PROFILES:
        raise GenerationError(f"sensor profile must be one of {', '.join(SENSOR_PROFILES)}, got {sensors!r}")
    rng = np.random.default_rng([seed, index, zlib.crc32(profile.name.encode())])
    name = f"{profile.name}-s{seed}-{index:04d}"
    for attempt in range(1, max_attempts + 1):
        drawn = _draw(rng, profile, name, max_time)
        if drawn is None:
            continue
        data, stands = drawn
        try:
            sc = parse_scenario(_strip_comments(data), name)
            validate_scenario(sc)
        except ScenarioError:
            continue  # e.g. a place under another surface's overhang: draw again
        if not check_reachable(sc, stands).ok:
            continue
        header = (f"# Generated by `mobman campaign generate --profile {profile.name} --seed {seed}`: scenario {index}\n"
                  f"# ({attempt} draw{'s' if attempt > 1 else ''}; feasibility checked). The distribution: docs/campaign.md.\n")
        text = header + to_toml(data) + (f"\n[sensors]\nprofile = {json.dumps(sensors)}\n" if sensors else "")
        return Generated(name, text, data, {k: v.tolist() for k, v in stands.items()}, attempt)
    raise GenerationError(f"profile {profile.name}: no feasible scenario in {max_attempts} draws (seed {seed}, index {index})")


def _strip_comments(data: dict) -> dict:
    out = dict(data)
    out["obstacles"] = [{k: v for k, v in t.items() if k != "#"} for t in data["obstacles"]]
    return out


def write_campaign(out: Path, profile: Profile, n: int, seed: int, max_time: float | None = None,
                   sensors: str | None = None, first: int = 0) -> list[Path]:
    """Write scenarios first .. first+n-1 into out/scenarios/ and list them in out/manifest.json."""
    folder = out / "scenarios"
    folder.mkdir(parents=True, exist_ok=True)
    manifest_path = out / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"scenarios": {}}
    paths = []
    for index in range(first, first + n):
        g = generate_scenario(profile, seed, index, max_time=max_time, sensors=sensors)
        path = folder / f"{g.name}.toml"
        path.write_text(g.text)
        paths.append(path)
        manifest["scenarios"][g.name] = {"profile": profile.name, "seed": seed, "index": index, "draws": g.attempts,
                                         "sensors": sensors, "stand_points": g.stand_points}
    manifest["scenarios"] = dict(sorted(manifest["scenarios"].items()))
    manifest_path.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return paths


# -- TOML ------------------------------------------------------------------------------------------

def to_toml(data: dict) -> str:
    """The scenario tables as TOML, in the bundled files' layout. A "#" key becomes a comment."""
    lines = []
    for key in ("name", "seed", "max_time", "rate"):
        lines.append(f"{key} = {_value(data[key])}")
    lines += ["", "[robot]", f"start = {_value(data['robot']['start'])}"]
    for array in ("walls", "obstacles", "movers", "objects", "tasks"):
        for table in data.get(array, []):
            comment = f"                    # {table['#']}" if "#" in table else ""
            lines += ["", f"[[{array}]]{comment}"]
            lines += [f"{k} = {_value(v)}" for k, v in table.items() if k != "#"]
    return "\n".join(lines) + "\n"


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(round(v, 4) + 0.0)  # + 0.0: never "-0.0"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"no TOML for {type(v).__name__}")
