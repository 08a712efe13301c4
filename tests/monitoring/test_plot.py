"""`mobman plot`: timeline rebuilt from a recording (joined by stamp), picks/places, figures, damaged files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared import codec
from shared.cli import main as cli_main
from shared.commands.plot import PlotError, build_timeline, collect
from shared.figures import TRAJECTORY_SIZE_PX, WEIGHTS_SIZE_PX
from shared.recording import RecordingWriter, iter_messages
from tests.monitoring.test_figures import png_size

DT = 0.05


def tool_pose(x: float, y: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3], T[1, 3], T[2, 3] = x, y, 0.8
    return T


def run_messages(robot: str = "mm1", n: int = 120) -> list[tuple[str, dict]]:
    """A short fake run: drive, pick at tick 40 (tool at 3.7, 3.0), place at tick 90 (tool at 7.0, 1.5)."""
    out = []
    for k in range(n):
        t = k * DT
        phase = "drive" if k < 30 else ("acquire" if k < 40 else ("transport" if k < 90 else "place"))
        holding = "bottle" if 40 <= k < 90 else None
        tool = (3.7, 3.0) if k < 60 else (7.0, 1.5)
        head = {"stamp": t, "seq": k, "tick": k}
        msgs = [
            ("truth/state", {**head, "x": 1.0 + 0.05 * k, "y": 3.0, "theta": 0.0, "tool_pose": tool_pose(*tool), "holding": holding, "collision": False}),
            ("state/pose", {**head, "x": 1.0 + 0.05 * k + 0.02, "y": 3.01, "theta": 0.0, "cov": np.eye(3) * 1e-4, "lines_matched": 3}),
            ("coord/plan", {**head, "phase": phase, "task": 0, "platform_target": [3.0, 3.0], "tool_target": None, "visual_servo": False}),
            ("coord/weights", {**head, "w_mobile": 1.0 if phase != "acquire" else 0.0, "w_acquisition": 1.0 if phase == "acquire" else 0.0, "w_retract": 0.0 if phase == "acquire" else 1.0}),
        ]
        # Arrival order on the wire varies from tick to tick; weights first on odd ticks.
        out.extend(reversed(msgs) if k % 2 else msgs)
    return [(f"mobman/{robot}/{key}", msg) for key, msg in out]


def write_recording(path, messages) -> None:
    with RecordingWriter(path, chunk_size=4096) as w:
        for i, (key, msg) in enumerate(messages):
            w.write(key, codec.encode(msg), log_time_ns=i * 1000)


def test_timeline_joins_by_stamp_not_arrival(tmp_path):
    path = tmp_path / "run.mcap"
    write_recording(path, run_messages())
    per_key, skipped, robot = collect(iter_messages(path))
    assert robot == "mm1" and skipped == {}
    tl = build_timeline(per_key)
    assert len(tl.rows) == 120 and tl.has_truth
    row = tl.rows[35]
    assert row["t"] == pytest.approx(35 * DT)
    assert row["true_x"] == pytest.approx(1.0 + 0.05 * 35)  # the truth of the same tick, whatever came first
    assert row["est_x"] == pytest.approx(1.0 + 0.05 * 35 + 0.02)
    assert row["phase"] == "acquire" and row["w_acquisition"] == 1.0
    assert tl.picks == [(3.7, 3.0)]
    assert tl.places == [(7.0, 1.5)]


def test_invalid_messages_are_skipped_and_counted(tmp_path):
    msgs = run_messages(n=10)
    msgs.append(("mobman/mm1/coord/weights", {"stamp": 1.0, "seq": 99, "w_mobile": "high"}))
    msgs.append(("mobman/mm1/truth/state", {"stamp": 1.0, "seq": 99}))
    path = tmp_path / "run.mcap"
    write_recording(path, msgs)
    per_key, skipped, _ = collect(iter_messages(path))
    assert skipped == {"wrong_type": 1, "missing_field": 1}
    assert len(build_timeline(per_key).rows) == 10


def test_missing_pose_gives_nan_not_error(tmp_path):
    msgs = [(k, m) for k, m in run_messages(n=20) if not (k.endswith("state/pose") and m["seq"] < 5)]
    path = tmp_path / "run.mcap"
    write_recording(path, msgs)
    tl = build_timeline(collect(iter_messages(path))[0])
    assert math.isnan(tl.rows[0]["est_x"]) and not math.isnan(tl.rows[10]["est_x"])


def test_plot_cli_writes_both_figures(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    write_recording(path, run_messages())
    assert cli_main(["plot", str(path), "-o", str(tmp_path / "figs")]) == 0
    assert png_size(tmp_path / "figs" / "weights.png") == WEIGHTS_SIZE_PX
    assert png_size(tmp_path / "figs" / "trajectory.png") == TRAJECTORY_SIZE_PX
    assert "120 rows" in capsys.readouterr().out


def test_plot_cli_truncated_recording_still_plots(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    write_recording(path, run_messages())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert cli_main(["plot", str(cut), "-o", str(tmp_path / "figs")]) == 0
    captured = capsys.readouterr()
    assert "damaged after" in captured.err and "(recording damaged)" in captured.out
    assert png_size(tmp_path / "figs" / "weights.png") == WEIGHTS_SIZE_PX


def test_plot_cli_bad_inputs(tmp_path, capsys):
    text = tmp_path / "x.mcap"
    text.write_text("not a recording")
    assert cli_main(["plot", str(text), "-o", str(tmp_path)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    empty = tmp_path / "empty.mcap"
    write_recording(empty, [("mobman/mm1/sensor/odom", {"stamp": 0.0, "seq": 0})])
    assert cli_main(["plot", str(empty), "-o", str(tmp_path)]) == 2
    assert "no coord/weights" in capsys.readouterr().err
    two = tmp_path / "two.mcap"
    write_recording(two, run_messages("r1", 5) + run_messages("r2", 5))
    assert cli_main(["plot", str(two), "-o", str(tmp_path)]) == 2
    assert "--robot" in capsys.readouterr().err
    assert cli_main(["plot", str(two), "-o", str(tmp_path / "r2"), "--robot", "r2"]) == 0
    with pytest.raises(PlotError):
        collect(iter_messages(two))
