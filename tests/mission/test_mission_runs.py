"""The whole mission through `mobman run`: every service a process, over a real router on loopback."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, free_port, process_gone, process_state, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SCENARIOS = ROOT / "shared" / "scenarios"
RUN_TIMEOUT_S = 900


def mobman_run(out: Path, *args: str, quiet: bool = True) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "shared.cli", "run", "--out", str(out), "--listen", f"tcp/127.0.0.1:{free_port()}", *args]
    if quiet:
        argv.append("--quiet")
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)


def metrics_of(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def timeline_of(out: Path) -> list[dict]:
    with open(out / "timeline.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("default")
    return out, mobman_run(out)


def test_default_scenario_succeeds_in_lockstep(default_run):
    out, res = default_run
    assert res.returncode == 0, res.stdout + res.stderr
    m = metrics_of(out)
    assert m["success"] and m["ended_by"] == "done"
    assert m["collisions"] == 0
    assert all(t["placed"] and t["place_error_m"] <= 0.05 for t in m["tasks"])
    # the COMMANDED speeds (cmd/arm): the applied ones are clipped by the simulator and could not fail
    assert m["limits"]["joint_limit_violations"] == 0 and m["limits"]["max_commanded_joint_velocity_ratio"] <= 1.0
    assert m["sensor_profile"] == "realistic" and m["seed"] == 7
    loc = m["localization"]
    assert loc["rms_position_error_m"] <= 0.03 and loc["max_position_error_m"] <= 0.08 and loc["rms_heading_error_deg"] <= 0.5
    assert loc["time_not_tracking_s"] < 2.0 and loc["mean_nees"] is not None
    for name in ("timeline.csv", "weights.png", "trajectory.png"):
        assert (out / name).stat().st_size > 1000
    assert "SUCCESS" in res.stdout and "router on tcp/127.0.0.1:" in res.stdout


def first_time(rows, predicate, after: float = 0.0) -> float:
    for r in rows:
        t = float(r["t"])
        if t >= after and predicate(r):
            return t
    raise AssertionError("the condition never held")


def test_default_run_follows_the_papers_sequence(default_run):
    """Fig. 6 / §V-B: Mobile and Retract first; near the table Retract off and Acquisition on,
    then Mobile off; after the grasp Retract on, Acquisition off, Mobile held off until the arm
    is home; then Mobile to the box, where Acquisition comes back to place."""
    out, _ = default_run
    rows = timeline_of(out)
    w = lambda r, k: float(r[k])  # noqa: E731
    early = [r for r in rows if 1.5 <= float(r["t"]) <= 3.0]
    assert all(w(r, "w_mobile") > 0.8 and w(r, "w_retract") > 0.8 and w(r, "w_acquisition") < 0.2 for r in early)
    t_acq_on = first_time(rows, lambda r: w(r, "w_acquisition") > 0.8 and w(r, "w_retract") < 0.2)
    t_mobile_off = first_time(rows, lambda r: w(r, "w_mobile") < 0.2, after=t_acq_on - 1.0)
    assert t_acq_on <= t_mobile_off
    t_transport = first_time(rows, lambda r: r["phase"] == "transport")
    t_retract_on = first_time(rows, lambda r: w(r, "w_retract") > 0.8 and w(r, "w_acquisition") < 0.2, after=t_transport)
    t_mobile_on = first_time(rows, lambda r: w(r, "w_mobile") > 0.8, after=t_transport)
    assert t_retract_on < t_mobile_on  # Mobile waits for the arm to come home (Eq. 7)
    t_place_acq = first_time(rows, lambda r: w(r, "w_acquisition") > 0.8, after=t_mobile_on)
    assert first_time(rows, lambda r: r["phase"] == "release", after=t_place_acq) > t_place_acq


def test_same_seed_gives_an_identical_timeline(default_run, tmp_path):
    out, first = default_run
    assert first.returncode == 0
    res = mobman_run(tmp_path / "again")
    assert res.returncode == 0, res.stdout + res.stderr
    assert (tmp_path / "again" / "timeline.csv").read_bytes() == (out / "timeline.csv").read_bytes()


def successful_run(out: Path, scenario: str | Path) -> dict:
    """metrics.json of a `mobman run` of a bundled scenario (or a file) that must succeed without contact."""
    res = mobman_run(out, "--scenario", str(SCENARIOS / scenario))
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    m = metrics_of(out)
    assert m["success"] and m["collisions"] == 0 and m["min_platform_clearance_m"] > 0.0
    assert all(t["placed"] and t["place_error_m"] <= 0.05 for t in m["tasks"])
    return m


def test_two_task_scenario_succeeds(tmp_path):
    m = successful_run(tmp_path / "two", "two-tasks.toml")
    assert [t["pick"] for t in m["tasks"]] == ["bottle", "can"]
    assert m["tasks"][0]["t_placed_s"] < m["tasks"][1]["t_picked_s"]  # in order
    assert [r["phase"] for r in timeline_of(tmp_path / "two")][-1] == "done"


def test_scenario_with_movers_crossing_the_path_succeeds(tmp_path):
    m = successful_run(tmp_path / "movers", "mover-crossing.toml")
    assert len(m["tasks"]) == 1


def test_map_without_the_pillar_and_with_shifted_walls_still_succeeds(tmp_path):
    # realistic: the world's walls and obstacles are off the map by up to 2 cm and 0.3 degrees, and
    # here the map lacks the pillar beside the way to the box: the laser must see it, nobody plans with it
    path = tmp_path / "no-pillar.toml"
    path.write_text((SCENARIOS / "paper.toml").read_text() + "\n[sensors]\nunmapped_obstacles = [2]\n")
    m = successful_run(tmp_path / "out", path)
    assert m["sensor_profile"] == "realistic" and m["localization"]["rms_position_error_m"] <= 0.03


BAD_SCENARIOS = {
    "missing-field": ("name = 'x'\nseed = 1\nrate = 20.0\n[robot]\nstart = [1.0, 1.0, 0.0]\n", "max_time"),
    "wrong-type": ("name = 'x'\nseed = 'seven'\nmax_time = 10.0\nrate = 20.0\n[robot]\nstart = [1.0, 1.0, 0.0]\n", "seed"),
    "not-toml": ("name = [unclosed\n", ""),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
def test_invalid_scenarios_exit_2_with_a_clear_message(case, tmp_path):
    text, field = BAD_SCENARIOS[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    res = mobman_run(tmp_path / "out", "--scenario", str(path))
    assert res.returncode == 2
    assert str(path) in res.stderr and field in res.stderr
    assert not (tmp_path / "out" / "metrics.json").exists()  # refused before anything started


def test_killing_a_service_mid_run_stops_the_robot_and_is_reported(tmp_path):
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "shared.cli", "run", "--out", str(out), "--listen", f"tcp/127.0.0.1:{free_port()}"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        pids = out / "logs" / "pids.json"
        wait_until(lambda: pids.exists() and "sim" in json.loads(pids.read_text()), timeout=120, what="the simulator started")
        # let the platform get going towards the table, then kill localization
        for line in proc.stdout:
            if line.startswith("t=") and float(line.split("s", 1)[0][2:]) >= 4.0:
                break
        os.kill(json.loads(pids.read_text())["localization"], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 1
    assert "localization died" in stderr
    m = metrics_of(out)
    assert m["ended_by"] == "service_died:localization" and not m["success"]
    assert abs(m["final_state"]["v_mps"]) < 0.05 and m["final_state"]["max_abs_qd_radps"] < 0.05
    # nothing left behind
    left = {n: process_state(p) for n, p in json.loads(pids.read_text()).items() if not process_gone(p)}
    assert not left, f"still running (state letters): {left}"


def test_sigkill_of_mobman_run_leaves_no_process_behind(tmp_path):
    """Each child runs in its own session, so only PR_SET_PDEATHSIG ties it to the run (shared/commands/run.py)."""
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "shared.cli", "run", "--out", str(out), "--listen", f"tcp/127.0.0.1:{free_port()}"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    pids_file = out / "logs" / "pids.json"
    try:
        wait_until(lambda: pids_file.exists() and "sim" in json.loads(pids_file.read_text()), timeout=180,
                   what="every process started")
        pids = json.loads(pids_file.read_text())
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        killed = time.monotonic()

        try:
            wait_until(lambda: all(process_gone(p) for p in pids.values()), timeout=30, what="the run's children gone")
        except AssertionError as e:
            raise AssertionError(f"{e}: state letters {({n: process_state(p) for n, p in pids.items()})}") from None
        print(f"{len(pids)} children gone {time.monotonic() - killed:.2f} s after SIGKILL of mobman run")
    finally:
        for pid in json.loads(pids_file.read_text()).values() if pids_file.exists() else ():
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
