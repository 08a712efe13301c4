"""Small scenario builders shared by the sim tests."""

from __future__ import annotations

from pathlib import Path

from shared.scenario import Scenario, parse_scenario, validate_scenario

ROOM = [
    {"from": [0.0, 0.0], "to": [8.0, 0.0]},
    {"from": [8.0, 0.0], "to": [8.0, 6.0]},
    {"from": [8.0, 6.0], "to": [0.0, 6.0]},
    {"from": [0.0, 6.0], "to": [0.0, 0.0]},
]


def base_dict() -> dict:
    """A minimal valid scenario as TOML-shaped data: room, table, bottle, box, one task."""
    return {
        "name": "test",
        "seed": 1,
        "max_time": 60.0,
        "rate": 20.0,
        # the older example home of docs/arm.md (arm folded back over the base): the world tests were laid out
        # around it, independent of the project's default home (shared/robot.py ARM_HOME)
        "robot": {"start": [1.0, 3.0, 0.0], "arm_home": [0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0]},
        "walls": [dict(w) for w in ROOM],
        "obstacles": [
            {"shape": "box", "center": [4.0, 3.0], "size": [0.8, 0.8], "yaw": 0.0, "height": 0.75},
            {"shape": "box", "center": [7.0, 1.5], "size": [0.4, 0.4], "height": 0.40},
        ],
        "objects": [{"name": "bottle", "position": [3.68, 3.0, 0.75], "radius": 0.03, "height": 0.25}],
        "tasks": [{"pick": "bottle", "place": [7.0, 1.5, 0.40]}],
    }


def build(data: dict, file: str | Path = "<test>") -> Scenario:
    sc = parse_scenario(data, file)
    validate_scenario(sc)
    return sc


def to_toml(data: dict) -> str:
    """Write TOML-shaped test data (numbers, strings, bools, lists, tables, arrays of tables)."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, (dict, list)) or
             (isinstance(v, list) and not (v and isinstance(v[0], dict)))]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"
