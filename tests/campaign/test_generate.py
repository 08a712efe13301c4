"""The scenario generator: deterministic bytes, loadable and feasible files, the documented distributions."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from shared import robot
from shared.campaign.feasibility import check_reachable, footprint_distances
from shared.campaign.generate import GenerationError, generate_scenario, write_campaign
from shared.campaign.profiles import MIN_PASSAGE_FLOOR, PROFILES, Profile, profile_table
from shared.scenario import Scenario, load_scenario, parse_scenario

# 500 scenarios over the four profiles: 200 of the default, 100 of each other.
COUNTS = {"household": 200, "clutter": 100, "crowd": 100, "paper-like": 100}
ROUNDING = 1.5e-3  # values are written to the millimetre (angles to 1e-4 rad)


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_same_seed_writes_the_same_bytes(tmp_path):
    for run in ("a", "b"):
        write_campaign(tmp_path / run, PROFILES["household"], 6, seed=42)
    a, b = files_of(tmp_path / "a"), files_of(tmp_path / "b")
    assert len(a) == 7  # six scenarios and the manifest
    assert a == b
    write_campaign(tmp_path / "c", PROFILES["household"], 6, seed=43)
    c = files_of(tmp_path / "c")
    assert not set(a.values()) & set(c.values())


def test_a_scenario_does_not_depend_on_the_campaign_size():
    assert generate_scenario(PROFILES["crowd"], 5, 3).text == generate_scenario(PROFILES["crowd"], 5, 3).text
    small = [generate_scenario(PROFILES["clutter"], 5, i).text for i in range(3)]
    assert small == [generate_scenario(PROFILES["clutter"], 5, i).text for i in range(3)]
    assert len(set(small)) == 3


def test_sensor_profile_is_written_only_when_asked():
    plain = generate_scenario(PROFILES["household"], 1, 0).text
    ideal = generate_scenario(PROFILES["household"], 1, 0, sensors="ideal").text
    assert "[sensors]" not in plain
    assert tomllib.loads(ideal)["sensors"] == {"profile": "ideal"}
    assert ideal.startswith(plain)
    with pytest.raises(GenerationError, match="sensor profile"):
        generate_scenario(PROFILES["household"], 1, 0, sensors="perfect")


def test_max_time_override():
    assert tomllib.loads(generate_scenario(PROFILES["paper-like"], 1, 0, max_time=7.5).text)["max_time"] == 7.5


def test_profiles_refuse_passages_below_the_floor_and_too_wide_objects():
    base = PROFILES["household"]
    fields = {k: getattr(base, k) for k in base.__dataclass_fields__}
    with pytest.raises(ValueError, match="min_passage"):
        Profile(**(fields | {"min_passage": MIN_PASSAGE_FLOOR - 0.01}))
    with pytest.raises(ValueError, match="gripper"):
        Profile(**(fields | {"object_radius": (0.02, 0.035)}))


def test_an_impossible_profile_is_a_clear_error():
    base = PROFILES["household"]
    fields = {k: getattr(base, k) for k in base.__dataclass_fields__}
    tiny = Profile(**(fields | {"name": "tiny", "room_x": (3.0, 3.0), "room_y": (3.0, 3.0), "tasks": (2, 2)}))
    with pytest.raises(GenerationError, match="no feasible scenario"):
        generate_scenario(tiny, 1, 0, max_attempts=20)


def test_the_profile_table_of_the_docs_is_the_code():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "campaign.md").read_text()
    assert profile_table() in doc


# -- 500 scenarios --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> dict[str, list[tuple[Scenario, dict]]]:
    """Per profile: (loaded scenario, its manifest entry) of every generated file."""
    folder = tmp_path_factory.mktemp("campaign")
    for name, n in COUNTS.items():
        write_campaign(folder, PROFILES[name], n, seed=2026)
    manifest = json.loads((folder / "manifest.json").read_text())["scenarios"]
    out: dict[str, list] = {name: [] for name in COUNTS}
    for path in sorted((folder / "scenarios").glob("*.toml")):
        entry = manifest[path.stem]
        out[entry["profile"]].append((load_scenario(path), entry))
    return out


def test_500_scenarios_load_and_are_feasible(campaign):
    assert {k: len(v) for k, v in campaign.items()} == COUNTS
    for cases in campaign.values():
        for sc, entry in cases:
            stands = {k: np.array(v) for k, v in entry["stand_points"].items()}
            assert len(stands) == 2 * len(sc.tasks)
            assert check_reachable(sc, stands).ok, sc.name
            for task in sc.tasks:  # each stand point is in front of its object or place, at the arm's working distance
                obj = sc.object(task.pick)
                d_pick = np.linalg.norm(stands[f"pick {task.pick}"] - obj.position[:2])
                d_place = np.linalg.norm(stands[f"place {task.pick}"] - task.place[:2])
                assert robot.FOOTPRINT_RADIUS < d_pick < 0.75 and robot.FOOTPRINT_RADIUS < d_place < 0.75


def outline(ob, step: float = 0.01) -> np.ndarray:
    """Points on an obstacle's outline, drawn independently of the generator's geometry."""
    if ob.shape == "circle":
        a = np.linspace(0.0, 2 * math.pi, 200, endpoint=False)
        return ob.center + ob.radius * np.column_stack([np.cos(a), np.sin(a)])
    c = ob.corners()
    return np.concatenate([c[i] + np.linspace(0, 1, 100)[:, None] * (c[(i + 1) % 4] - c[i]) for i in range(4)])


def test_passages_are_never_below_the_profile_minimum(campaign):
    for name, cases in campaign.items():
        minimum = PROFILES[name].min_passage
        for sc, _ in cases:
            W, H = sc.walls[0].end[0], sc.walls[1].end[1]
            for i, a in enumerate(sc.obstacles):
                pts = outline(a)
                assert min(pts[:, 0].min(), W - pts[:, 0].max(), pts[:, 1].min(), H - pts[:, 1].max()) >= minimum - 0.01
                for b in sc.obstacles[i + 1:]:
                    assert footprint_distances(b, pts).min() >= minimum - 0.01, sc.name


def drawn(sc: Scenario) -> dict[str, list[float]]:
    """The parameters a profile draws, measured back from a loaded scenario."""
    n_tasks = len(sc.tasks)
    surfaces = sc.obstacles[: 2 * n_tasks]
    others = sc.obstacles[2 * n_tasks:]
    edge = []
    for task, pick_surface, place_surface in zip(sc.tasks, surfaces[:n_tasks], surfaces[n_tasks:]):
        edge.append(-pick_surface.footprint_distance(sc.object(task.pick).position))
        edge.append(-place_surface.footprint_distance(task.place))
    return {
        "room_x": [sc.walls[0].end[0]], "room_y": [sc.walls[1].end[1]],
        "tasks": [n_tasks], "obstacles": [len(others)], "movers": [len(sc.movers)],
        "surface_side": [float(s) for ob in surfaces for s in ob.size],
        "pick_height": [ob.height for ob in surfaces[:n_tasks]],
        "place_height": [ob.height for ob in surfaces[n_tasks:]],
        "object_radius": [o.radius for o in sc.objects], "object_height": [o.height for o in sc.objects],
        "edge_distance": edge,
        "pillar_radius": [ob.radius for ob in others if ob.shape == "circle"],
        "box_side": [float(s) for ob in others if ob.shape == "box" for s in ob.size],
        "mover_speed": [m.speed for m in sc.movers], "mover_radius": [m.radius for m in sc.movers],
        "start_heading": [float(sc.robot.start[2])],
        "start_x_fraction": [sc.robot.start[0] / sc.walls[0].end[0]],
    }


# Drawn independently of the room layout, so a uniform law must fit them; the others are kept by
# rejection (a crowded draw is thrown away more often), so they are checked for range and coverage.
UNIFORM = ("object_radius", "object_height", "edge_distance", "pick_height", "place_height", "mover_speed", "start_heading")
COUNTED = ("tasks", "obstacles", "movers")


def never_drawn(p: Profile, key: str) -> bool:
    """Parameters a profile may never draw: those of movers it has none of, of obstacle shapes it never makes."""
    if key in ("mover_speed", "mover_radius"):
        return p.movers[1] == 0
    return {"pillar_radius": p.circle_fraction == 0.0, "box_side": p.circle_fraction == 1.0}.get(key, False)


def test_drawn_parameters_follow_the_documented_ranges(campaign):
    for name, cases in campaign.items():
        p = PROFILES[name]
        values: dict[str, list[float]] = {}
        for sc, _ in cases:
            for key, v in drawn(sc).items():
                values.setdefault(key, []).extend(v)
        for key, v in values.items():
            lo, hi = getattr(p, key)
            if not v:
                assert never_drawn(p, key), f"{name}.{key}: never drawn"
                continue
            arr = np.array(v)
            assert arr.min() >= lo - ROUNDING and arr.max() <= hi + ROUNDING, f"{name}.{key} outside [{lo}, {hi}]"
            if key in COUNTED:
                assert set(arr.astype(int)) == set(range(lo, hi + 1)), f"{name}.{key}: not every count drawn"
            elif hi > lo and key != "start_x_fraction":  # the start keeps clear of the walls: the ends are cut
                span = hi - lo
                assert arr.min() < lo + 0.2 * span and arr.max() > hi - 0.2 * span, f"{name}.{key}: range not covered"
                if key in UNIFORM and len(arr) >= 50:
                    p_value = stats.kstest((arr - lo) / span, "uniform").pvalue
                    assert p_value > 1e-3, f"{name}.{key}: not uniform on [{lo}, {hi}] (KS p = {p_value:.2g})"
        assert all(sc.max_time == p.max_time_base + p.max_time_per_task * len(sc.tasks) for sc, _ in cases)


def test_generated_files_are_ordinary_scenarios(campaign, tmp_path):
    """Each file is plain scenario TOML: parsed again from its own text it gives the same scenario."""
    sc, _ = campaign["household"][0]
    data = tomllib.loads(sc.path.read_text())
    again = parse_scenario(data, sc.path)
    assert again.name == sc.name and len(again.obstacles) == len(sc.obstacles)
    assert np.allclose(again.robot.start, sc.robot.start)
