"""Scenario loading and validation: every bundled file loads, every bad file names its field."""

from __future__ import annotations

import copy
import math
import subprocess
import sys

import numpy as np
import pytest

from shared.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario, reachable_tool_height_band
from tests.sim.scenario_helpers import base_dict, build, to_toml

BUNDLED = sorted(DEFAULT_SCENARIO.parent.glob("*.toml"))


def test_bundled_scenarios_are_the_three_documented_ones():
    assert {p.name for p in BUNDLED} >= {"paper.toml", "two-tasks.toml", "mover-crossing.toml"}


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.name)
def test_bundled_scenario_loads(path):
    sc = load_scenario(path)
    assert sc.rate > 0 and sc.max_time > 0
    assert sc.robot.start.shape == (3,) and sc.robot.arm_home.shape == (7,)
    assert sc.tasks, "every bundled scenario has work to do"


def test_default_scenario_matches_the_paper_layout():
    sc = load_scenario(DEFAULT_SCENARIO)
    table, box = sc.obstacles[0], sc.obstacles[1]
    assert table.height == 0.75 and box.height == 0.40
    assert 3.0 <= table.center[0] <= 5.0  # the middle of the 8 m room
    bottle = sc.object("bottle")
    # On the table top, near the edge facing the start.
    assert bottle.position[2] == table.height
    assert -0.15 < table.footprint_distance(bottle.position[:2]) < -bottle.radius
    assert sc.tasks[0].place[0] > 6.5  # far right


def test_default_scenario_bottle_is_within_reach_from_outside_the_table():
    """Stand the platform as close as the footprint allows and check the shoulder distance."""
    from shared import robot
    sc = load_scenario(DEFAULT_SCENARIO)
    table = sc.obstacles[0]
    bottle = sc.object("bottle")
    edge_x = table.center[0] - table.size[0] / 2
    platform_x = edge_x - robot.FOOTPRINT_RADIUS - 0.05
    shoulder = np.array([platform_x + robot.ARM_MOUNT[0], bottle.position[1], robot.ARM_MOUNT[2] + 0.3105])
    grasp = bottle.position + [0.0, 0.0, bottle.height / 2]
    assert np.linalg.norm(grasp - shoulder) < 0.85 * 1.028


def test_segments_and_circles():
    sc = load_scenario(DEFAULT_SCENARIO)
    segs = sc.segments()
    n_boxes = sum(o.shape == "box" for o in sc.obstacles)
    assert segs.shape == (len(sc.walls) + 4 * n_boxes, 2, 2)
    # Table edges: a 0.8 m square around (4, 3).
    table_edges = segs[len(sc.walls):len(sc.walls) + 4]
    lengths = np.linalg.norm(table_edges[:, 1] - table_edges[:, 0], axis=1)
    np.testing.assert_allclose(lengths, 0.8)
    np.testing.assert_allclose(table_edges.reshape(-1, 2).min(axis=0), [3.6, 2.6])
    circles = sc.circles()
    assert circles.shape == (sum(o.shape == "circle" for o in sc.obstacles), 3)


def test_rotated_box_footprint_distance():
    data = base_dict()
    data["obstacles"][0]["yaw"] = math.pi / 4
    sc = build(data)
    table = sc.obstacles[0]
    # Along the diagonal of the un-rotated frame, the corner is at 0.4*sqrt(2) from the centre.
    corner = table.corners()
    np.testing.assert_allclose(np.linalg.norm(corner - [4.0, 3.0], axis=1), 0.4 * math.sqrt(2))
    assert table.footprint_distance(corner[0]) == pytest.approx(0.0, abs=1e-12)
    assert table.footprint_distance([4.0, 3.0]) == pytest.approx(-0.4)


def test_reachable_band_comes_from_the_mount_and_the_lwr():
    low, high = reachable_tool_height_band()
    assert 0.1 < low < 0.3 and 1.5 < high < 1.8


def _broken(mutate) -> dict:
    data = copy.deepcopy(base_dict())
    mutate(data)
    return data


# (case id, mutation, field named in the error, a word of the message)
INVALID = [
    ("missing-name", lambda d: d.pop("name"), "name", "missing"),
    ("missing-start", lambda d: d["robot"].pop("start"), "robot.start", "missing"),
    ("seed-not-int", lambda d: d.update(seed="seven"), "seed", "integer"),
    ("rate-negative", lambda d: d.update(rate=-20.0), "rate", "> 0"),
    ("start-wrong-length", lambda d: d["robot"].update(start=[1.0, 2.0]), "robot.start", "3 numbers"),
    ("center-wrong-type", lambda d: d["obstacles"][0].update(center="middle"), "obstacles[0].center", "2 numbers"),
    ("unknown-shape", lambda d: d["obstacles"][0].update(shape="sphere"), "obstacles[0].shape", "circle"),
    ("unknown-field", lambda d: d["obstacles"][1].update(heigth=0.4), "obstacles[1].heigth", "unknown"),
    ("object-in-obstacle", lambda d: d["objects"][0].update(position=[4.0, 3.0, 0.3]), "objects[0].position", "inside"),
    ("object-in-wall", lambda d: d["objects"][0].update(position=[0.01, 3.0, 0.0]), "objects[0].position", "wall"),
    ("unknown-object", lambda d: d["tasks"][0].update(pick="cup"), "tasks[0].pick", "unknown object"),
    ("place-too-high", lambda d: d["tasks"][0].update(place=[7.0, 4.0, 1.8]), "tasks[0].place", "reachable"),
    ("place-in-obstacle", lambda d: d["tasks"][0].update(place=[7.0, 1.5, 0.1]), "tasks[0].place", "inside"),
    ("start-in-obstacle", lambda d: d["robot"].update(start=[3.3, 3.0, 0.0]), "robot.start", "overlaps"),
    ("start-in-wall", lambda d: d["robot"].update(start=[0.2, 3.0, 0.0]), "robot.start", "wall"),
    ("duplicate-object", lambda d: d["objects"].append(dict(d["objects"][0])), "objects[1].name", "duplicate"),
    ("object-too-wide", lambda d: d["objects"][0].update(radius=0.05), "objects[0].radius", "too wide"),
    ("arm-home-out-of-limits", lambda d: d["robot"].update(arm_home=[0.0, 2.5, 0, 0, 0, 0, 0]), "robot.arm_home", "limit"),
]


@pytest.mark.parametrize("case,mutate,field_name,word", INVALID, ids=[c[0] for c in INVALID])
def test_invalid_scenario_names_the_field(case, mutate, field_name, word):
    with pytest.raises(ScenarioError) as err:
        build(_broken(mutate), f"{case}.toml")
    assert err.value.field == field_name
    assert word in err.value.message
    assert str(err.value).startswith(f"{case}.toml: {field_name}: ")


def test_bad_toml_is_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("name = \"x\"\n[robot\nstart = [1, 2, 3]\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.field == "(toml)" and str(path) in str(err.value)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ScenarioError) as err:
        load_scenario(tmp_path / "nope.toml")
    assert err.value.field == "(file)"


def test_round_trip_through_a_file(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(to_toml(base_dict()))
    sc = load_scenario(path)
    assert sc.object("bottle").radius == 0.03 and sc.path == path


# The command line refuses the same files with exit code 2 and the field in the message.
CLI_CASES = [c for c in INVALID if c[0] in {
    "missing-start", "seed-not-int", "object-in-obstacle", "unknown-object", "place-too-high", "start-in-obstacle"}]


@pytest.mark.parametrize("case,mutate,field_name,word", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_python_m_sim_exits_2_naming_the_field(tmp_path, case, mutate, field_name, word):
    path = tmp_path / f"{case}.toml"
    path.write_text(to_toml(_broken(mutate)))
    proc = subprocess.run([sys.executable, "-m", "sim", "--scenario", str(path)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert f"{path}: {field_name}: " in proc.stderr


def test_python_m_sim_exits_2_on_bad_toml(tmp_path):
    path = tmp_path / "garbage.toml"
    path.write_text("this is = = not toml")
    proc = subprocess.run([sys.executable, "-m", "sim", "--scenario", str(path)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "(toml)" in proc.stderr


@pytest.mark.parametrize("case,mutate,field_name,word", INVALID, ids=[c[0] for c in INVALID])
def test_sim_main_returns_2_naming_the_field_for_every_case(tmp_path, capsys, case, mutate, field_name, word):
    """Every invalid case through the same entry point as ``python -m sim`` (in process: fast)."""
    from sim.service import main
    path = tmp_path / f"{case}.toml"
    path.write_text(to_toml(_broken(mutate)))
    assert main(["--scenario", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: {field_name}: " in err and word in err
