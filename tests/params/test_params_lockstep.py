"""Run-time changes in a lockstep mission (`mobman run --params`, every service a process, a real router):
a change applies at the tick it names, so two runs with the same changes give the same timeline, a
different one from the run without them; a lower speed limit slows the platform from that tick; and a
`mobman state coordinator --watch` client sees every phase change of the run."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from shared.scenario import DEFAULT_SCENARIO
from tests.conftest import ROOT, free_port, wait_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

RUN_TIMEOUT_S = 600
# A loaded machine must not change the lockstep results (as tests/campaign): no input may be given up on.
ENV = dict(os.environ, MOBMAN_LOCKSTEP_TIMEOUT="60", MOBMAN_COMMAND_TIMEOUT="60")
DT = 0.05  # s, the paper scenario's 20 Hz
TAU_TICK, SLOW_TICK, FAST_TICK = 40, 50, 70
V_SLOW = 0.15  # m/s
MAX_TIME = 17.0  # s: the approach, the visual servo and the grasp (phase changes for the watcher)
CHANGES = f"""
[[at]]
tick = {TAU_TICK}
service = "platform_control"
set = {{ tau = 0.4 }}

[[at]]
tick = {SLOW_TICK}
service = "platform_control"
set = {{ v_max = {V_SLOW} }}

[[at]]
tick = {FAST_TICK}
service = "platform_control"
set = {{ v_max = 1.0 }}
"""
PHASE_LOG = re.compile(r"t=([\d.]+) task (\d+) \((.*?)\): (\S+) -> (\S+): ")
PHASE_WATCH = re.compile(r"phase (\S+) -> (\S+)  t=([\d.]+)s task=(\d+) ")


def short_scenario(tmp: Path, max_time: float) -> Path:
    path = tmp / f"paper-{max_time:g}s.toml"
    text = DEFAULT_SCENARIO.read_text()
    path.write_text(re.sub(r"(?m)^max_time = [\d.]+", f"max_time = {max_time}", text, count=1))
    return path


def run(out: Path, scenario: Path, *args: str, watch: bool = False) -> tuple[subprocess.CompletedProcess, str]:
    """A `mobman run` (and, with ``watch``, a `mobman state coordinator --watch` beside it): its result, the watcher's output."""
    port = free_port()
    argv = [sys.executable, "-m", "shared.cli", "run", "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}",
            "--scenario", str(scenario), "--quiet", *args]
    proc = subprocess.Popen(argv, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watcher = None
    try:
        if watch:
            wait_port(port, timeout=120)
            watcher = subprocess.Popen([sys.executable, "-m", "shared.cli", "state", "coordinator", "--watch",
                                        "--connect", f"tcp/127.0.0.1:{port}", "--timeout", str(RUN_TIMEOUT_S)],
                                       cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
        watched = watcher.communicate(timeout=30)[0] if watcher is not None else ""
    finally:
        for p in (proc, watcher):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
    return subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr), watched


def within(path: Path, max_time: float) -> list[str]:
    """The lines of a timeline.csv (header included) up to ``max_time``."""
    lines = path.read_text().splitlines()
    return lines[:1] + [line for line in lines[1:] if float(line.split(",", 1)[0]) < max_time - 1e-9]


def rows_of(out: Path) -> list[dict]:
    with open(out / "timeline.csv") as f:
        return list(csv.DictReader(f))


def speed(rows: list[dict], k: int) -> float:
    """The true platform speed between ticks k and k + 1 [m/s]."""
    a, b = rows[k], rows[k + 1]
    return math.hypot(float(b["true_x"]) - float(a["true_x"]), float(b["true_y"]) - float(a["true_y"])) / DT


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lockstep-params")
    params = tmp / "changes.toml"
    params.write_text(CHANGES)
    scenario = short_scenario(tmp, MAX_TIME)
    first, _ = run(tmp / "first", scenario, "--params", str(params))
    second, watched = run(tmp / "second", scenario, "--params", str(params), watch=True)
    without, _ = run(tmp / "without", short_scenario(tmp, 4.0))
    for res in (first, second, without):
        assert "max_time" in res.stderr, res.stdout[-2000:] + res.stderr[-2000:]
    return tmp, watched


def test_the_same_changes_give_the_same_timeline_and_another_than_without(runs):
    tmp, _ = runs
    # A run that ends at max_time is stopped by `mobman run` once it hears the simulator pass it, so one
    # run may hold a tick more at the end; every tick up to max_time is the same, byte for byte.
    first, second = (within(tmp / name / "timeline.csv", MAX_TIME) for name in ("first", "second"))
    timeouts = [json.loads((tmp / n / "metrics.json").read_text())["lockstep"] for n in ("first", "second")]
    assert len(first) > (MAX_TIME - 0.5) / DT and first == second, f"lockstep timeouts: {timeouts}"
    changed, without = rows_of(tmp / "first"), rows_of(tmp / "without")
    assert len(without) >= SLOW_TICK
    differ = [k for k in range(len(without)) if changed[k] != without[k]]
    # identical up to the named tick; the platform's weights of that very tick already differ
    assert differ and differ[0] == TAU_TICK, differ[:5]


def test_the_changes_are_in_metrics_with_their_ticks(runs):
    tmp, _ = runs
    m = json.loads((tmp / "first" / "metrics.json").read_text())
    assert [(c["service"], c["tick"], c["changes"]) for c in m["param_changes"]] == [
        ("platform_control", TAU_TICK, {"tau": {"old": 0.1, "new": 0.4}}),
        ("platform_control", SLOW_TICK, {"v_max": {"old": 1.0, "new": V_SLOW}}),
        ("platform_control", FAST_TICK, {"v_max": {"old": V_SLOW, "new": 1.0}}),
    ]
    assert all(c["who"].startswith("mobman run --params") for c in m["param_changes"])
    assert "param_changes" in json.loads((tmp / "without" / "metrics.json").read_text())


def test_a_lower_speed_limit_slows_the_platform_from_its_tick(runs):
    tmp, _ = runs
    rows = rows_of(tmp / "first")
    before = speed(rows, SLOW_TICK - 1)
    assert before > V_SLOW + 0.1, "the platform must be faster than the new limit for the test to mean anything"
    # the command of tick SLOW_TICK is the first limited one: the speed falls at once, at about A_MAX (0.8 m/s²)
    after = [speed(rows, k) for k in range(SLOW_TICK, FAST_TICK)]
    assert after[0] < before - 0.02 and after[1] < after[0] - 0.02
    assert max(after[6:]) <= V_SLOW + 0.01
    assert speed(rows, FAST_TICK + 20) > V_SLOW + 0.03  # and speeds up again after the limit is lifted


def test_a_watching_client_sees_every_phase_change(runs):
    tmp, watched = runs
    logged = [(float(t), old, new) for t, _task, _pick, old, new in
              PHASE_LOG.findall((tmp / "second" / "logs" / "coordinator.log").read_text())]
    seen = [(float(t), old, new) for old, new, t, _task in PHASE_WATCH.findall(watched)]
    assert len(logged) >= 3, logged  # mission start, approach -> servo, servo -> reach at least
    assert seen == logged
