"""A small real campaign: `mobman campaign run` two at a time, its report, --resume, and the Dask path.

Four cases: the bundled paper scenario (a success) and three generated paper-like scenarios cut to
4 s of simulated time (failures at max_time, cheap). The same cases on a Dask LocalCluster of two
worker processes on loopback must give the same campaign.json verdicts.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from shared.scenario import DEFAULT_SCENARIO
from tests.conftest import ROOT

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(1500)]

PORTS = "17700-17899"
# A loaded machine must not change the lockstep results (docs/outputs.md, timeline.csv).
ENV = dict(os.environ, MOBMAN_LOCKSTEP_TIMEOUT="60", MOBMAN_COMMAND_TIMEOUT="60")
SHORT = ["paper-like-s5-0000", "paper-like-s5-0001", "paper-like-s5-0002"]
CASES = ["paper", *SHORT]


def mobman(*args: str, timeout: float = 1200) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shared.cli", *args], cwd=ROOT, env=ENV, capture_output=True, text=True,
                          timeout=timeout)


def make_campaign(folder: Path) -> None:
    gen = mobman("campaign", "generate", "--n", "3", "--seed", "5", "--profile", "paper-like", "--max-time", "4",
                 "--out", str(folder))
    assert gen.returncode == 0, gen.stderr
    shutil.copy(DEFAULT_SCENARIO, folder / "scenarios" / "paper.toml")


def verdicts(folder: Path) -> dict[str, tuple]:
    data = json.loads((folder / "campaign.json").read_text())
    return {c["name"]: (c["success"], c["cause"], c["tasks_placed"], c["ended_by"]) for c in data["cases"]}


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    folder = tmp_path_factory.mktemp("local")
    make_campaign(folder)
    return folder, mobman("campaign", "run", str(folder), "--jobs", "2", "--ports", PORTS)


def test_every_case_keeps_its_outputs_and_its_command(local):
    folder, proc = local
    assert proc.returncode == 0, proc.stderr
    assert "campaign: 4/4 done, 1 succeeded" in proc.stdout
    lo, hi = map(int, PORTS.split("-"))
    robots = set()
    for name in CASES:
        run = folder / "runs" / name
        for f in ("metrics.json", "trajectory.png", "timeline.csv", "logs/sim.log", "logs/coordinator.log"):
            assert (run / f).is_file(), f"{name}: no {f}"
        case = json.loads((run / "case.json").read_text())
        assert lo <= case["port"] <= hi
        robots.add(case["robot"])
        assert case["command"].startswith("MOBMAN_LOCKSTEP_TIMEOUT=60 MOBMAN_COMMAND_TIMEOUT=60 mobman run --scenario "
                                          f"{folder / 'scenarios' / name}.toml ")
        assert f"--listen tcp/127.0.0.1:{case['port']}" in case["command"]
    assert len(robots) == len(CASES)


def test_the_report_lists_every_run_with_its_cause(local):
    folder, _ = local
    report = mobman("campaign", "report", str(folder), "--min-success", "0.25")
    assert report.returncode == 0, report.stderr
    assert "1/4 succeeded (25.0 %, 95 % interval 4.6–69.9 %)" in report.stdout
    md = (folder / "report.md").read_text()
    html = (folder / "report.html").read_text()
    for name in CASES:
        assert f"| {name} |" in md and f"<td>{name}</td>" in html
    for f in ("distributions.png", "failed_trajectories.png"):
        assert (folder / f).stat().st_size > 1000
    v = verdicts(folder)
    assert v["paper"] == (True, None, 1, "done")
    for name in SHORT:  # the coordinator's own failure code for the unfinished task (#19) outranks the generic cause
        assert v[name] == (False, "task failure: timeout", 0, "max_time")
    data = json.loads((folder / "campaign.json").read_text())
    assert data["profiles"]["paper-like"]["cases"] == 3
    assert data["causes"]["task failure: timeout"]["count"] == 3
    assert mobman("campaign", "report", str(folder), "--min-success", "0.3").returncode == 1


def test_a_resumed_campaign_runs_only_the_unfinished_cases(local):
    folder, _ = local
    again = mobman("campaign", "run", str(folder), "--ports", PORTS)
    assert again.returncode == 2 and "--resume" in again.stderr
    shutil.rmtree(folder / "runs" / SHORT[1])  # as if the campaign had been stopped before this case finished
    kept = {n: (folder / "runs" / n / "metrics.json").stat().st_mtime_ns for n in CASES if n != SHORT[1]}
    resumed = mobman("campaign", "run", str(folder), "--resume", "--jobs", "2", "--ports", PORTS)
    assert resumed.returncode == 0, resumed.stderr
    assert "campaign: 1 to run, 3 already finished" in resumed.stdout
    assert "campaign: 4/4 done, 1 succeeded" in resumed.stdout
    assert {n: (folder / "runs" / n / "metrics.json").stat().st_mtime_ns for n in kept} == kept
    assert (folder / "runs" / SHORT[1] / "case.json").is_file()


def test_dask_gives_the_same_verdicts_as_the_local_run(local, tmp_path):
    from distributed import LocalCluster

    folder, _ = local
    assert mobman("campaign", "report", str(folder)).returncode == 0
    remote = tmp_path / "dask"
    make_campaign(remote)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        proc = mobman("campaign", "run", str(remote), "--dask", cluster.scheduler_address, "--ports", PORTS)
    assert proc.returncode == 0, proc.stderr
    assert f"the Dask cluster at {cluster.scheduler_address}" in proc.stdout
    assert mobman("campaign", "report", str(remote)).returncode == 0
    assert verdicts(remote) == verdicts(folder)
    for name in CASES:  # the files came back from the workers
        assert (remote / "runs" / name / "trajectory.png").is_file()
        assert (remote / "runs" / name / "logs" / "sim.log").is_file()
