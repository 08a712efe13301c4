"""shared.figures: PNG validity and pixel size, phase spans, and named errors for bad rows."""

from __future__ import annotations

import csv
import math
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from shared.figures import (
    TRAJECTORY_SIZE_PX,
    WEIGHTS_SIZE_PX,
    FigureError,
    PhaseSpan,
    box_corners,
    phase_spans,
    plot_trajectory,
    plot_weights,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """Width and height from the PNG IHDR chunk (checks the signature first)."""
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, "not a PNG signature"
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert data[-8:-4] == b"IEND", "PNG not terminated by IEND"
    return width, height


def timeline(n: int = 200, dt: float = 0.05) -> list[dict]:
    """A plausible timeline: drive, then acquire, then retract; pose along a curve."""
    rows = []
    for k in range(n):
        t = k * dt
        phase = "drive" if k < n // 3 else ("acquire" if k < 2 * n // 3 else "retract")
        rows.append(
            {
                "t": t,
                "w_mobile": 1.0 if phase != "acquire" else 0.1,
                "w_acquisition": 1.0 if phase == "acquire" else 0.0,
                "w_retract": 0.0 if phase == "acquire" else 1.0,
                "platform_w_tar": 0.9,
                "platform_w_obs": 0.1,
                "arm_w_tar": 0.5,
                "arm_w_obs": 0.0,
                "true_x": 1.0 + 0.03 * k,
                "true_y": 3.0 + 0.5 * math.sin(0.02 * k),
                "true_theta": 0.0,
                "est_x": 1.0 + 0.03 * k + 0.01,
                "est_y": 3.0 + 0.5 * math.sin(0.02 * k) - 0.01,
                "est_theta": 0.0,
                "phase": phase,
            }
        )
    return rows


def room() -> SimpleNamespace:
    """A scenario-shaped object: 8x6 m room, one table (box), one pillar (circle), one mover."""
    walls = [
        SimpleNamespace(start=np.array(a, float), end=np.array(b, float))
        for a, b in [((0, 0), (8, 0)), ((8, 0), (8, 6)), ((8, 6), (0, 6)), ((0, 6), (0, 0))]
    ]
    obstacles = [
        SimpleNamespace(shape="box", center=np.array([4.0, 3.0]), size=np.array([0.8, 0.8]), yaw=0.3, height=0.75),
        SimpleNamespace(shape="circle", center=np.array([6.0, 4.5]), radius=0.3, height=1.0),
    ]
    movers = [SimpleNamespace(radius=0.25, speed=0.6, waypoints=np.array([[6.0, 0.5], [6.0, 5.5]]), loop=True)]
    return SimpleNamespace(name="test-room", walls=walls, obstacles=obstacles, movers=movers)


def test_weights_png_has_fixed_size(tmp_path):
    out = plot_weights(timeline(), tmp_path / "weights.png")
    assert out == tmp_path / "weights.png"
    assert png_size(out) == WEIGHTS_SIZE_PX


def test_weights_accepts_csv_strings(tmp_path):
    """Rows read back from timeline.csv are strings; they plot the same."""
    rows = timeline(50)
    csv_path = tmp_path / "timeline.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with csv_path.open(newline="") as fh:
        read_back = list(csv.DictReader(fh))
    assert isinstance(read_back[0]["t"], str)
    assert png_size(plot_weights(read_back, tmp_path / "w.png")) == WEIGHTS_SIZE_PX


def test_trajectory_png_has_fixed_size(tmp_path):
    out = plot_trajectory(room(), timeline(), [(3.75, 3.0, 0.75)], [(7.0, 1.5, 0.4)], tmp_path / "sub" / "traj.png")
    assert png_size(out) == TRAJECTORY_SIZE_PX


def test_trajectory_allows_missing_estimate(tmp_path):
    rows = timeline(40)
    for row in rows[:10]:
        row["est_x"] = ""
        row["est_y"] = None
    assert png_size(plot_trajectory(room(), rows, [], [], tmp_path / "t.png")) == TRAJECTORY_SIZE_PX


def test_trajectory_with_bundled_scenario(tmp_path):
    """The real scenario loader's output draws (shared/scenario.py, owned by the simulator)."""
    from shared.scenario import DEFAULT_SCENARIO, load_scenario

    sc = load_scenario(DEFAULT_SCENARIO)
    picks = [o.position for o in sc.objects]
    places = [task.place for task in sc.tasks]
    out = plot_trajectory(sc, timeline(), picks, places, tmp_path / "paper.png")
    assert png_size(out) == TRAJECTORY_SIZE_PX


def test_different_data_gives_different_image(tmp_path):
    """The figure actually depends on the rows (guards against drawing nothing)."""
    a = plot_weights(timeline(), tmp_path / "a.png").read_bytes()
    rows = timeline()
    for row in rows:
        row["w_mobile"] = 0.5
    b = plot_weights(rows, tmp_path / "b.png").read_bytes()
    assert a != b


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda rows: rows[5].pop("w_retract"), r"row 5: missing column 'w_retract'"),
        (lambda rows: rows[7].__setitem__("w_mobile", "abc"), r"row 7: column 'w_mobile' is not a number"),
        (lambda rows: rows[3].__setitem__("t", float("nan")), r"row 3: column 't' is not finite"),
        (lambda rows: rows[9].__setitem__("t", -1.0), r"row 9: time goes backwards"),
        (lambda rows: rows[2].pop("phase"), r"row 2: missing column 'phase'"),
    ],
)
def test_weights_bad_rows_raise_named_error(tmp_path, mutate, message):
    rows = timeline(20)
    mutate(rows)
    with pytest.raises(FigureError, match=message):
        plot_weights(rows, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_empty_rows_raise(tmp_path):
    with pytest.raises(FigureError, match="no timeline rows"):
        plot_weights([], tmp_path / "x.png")
    with pytest.raises(FigureError, match="no timeline rows"):
        plot_trajectory(room(), [], [], [], tmp_path / "y.png")


def test_row_not_a_dict_raises(tmp_path):
    rows = timeline(5)
    rows[1] = [0.1, 0.2]
    with pytest.raises(FigureError, match="row 1: expected a dict"):
        plot_weights(rows, tmp_path / "x.png")


def test_trajectory_bad_points_and_true_pose(tmp_path):
    with pytest.raises(FigureError, match="picks"):
        plot_trajectory(room(), timeline(10), [("a", "b")], [], tmp_path / "x.png")
    rows = timeline(10)
    rows[4]["true_y"] = ""
    with pytest.raises(FigureError, match="row 4: missing column 'true_y'"):
        plot_trajectory(room(), rows, [], [], tmp_path / "x.png")


def test_phase_spans_groups_consecutive_labels():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    spans = phase_spans(t, ["a", "a", "b", "b", "a"])
    assert spans == [PhaseSpan(0.0, 2.0, "a"), PhaseSpan(2.0, 4.0, "b"), PhaseSpan(4.0, 4.0, "a")]
    assert phase_spans(np.zeros(0), []) == []


def test_box_corners_rotate_about_centre():
    corners = box_corners([1.0, 2.0], [2.0, 1.0], math.pi / 2)
    # A quarter turn swaps the extents: x spans 1 m, y spans 2 m.
    assert np.allclose(np.ptp(corners, axis=0), [1.0, 2.0])
    assert np.allclose(corners.mean(axis=0), [1.0, 2.0])
