"""``mobman bench --quick`` runs end to end: every stage measured, the table printed, bench.json written.

No timing is asserted (figures depend on the machine and its load); what is checked is that every
stage produced figures, that each ratio's floor is in the same run, and that a missing peer (pink)
is reported as such rather than left out.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
STAGES = ("bus hop, mobman bus (1 KiB)", "bus hop, raw zenoh (1 KiB)", "sim tick, every sensor on", "sim tick, sensors off",
          "localization update per scan", "perception per frame", "platform tick", "arm tick",
          "QP solve (IK fast path)", "QP floor: one 7x7 Cholesky solve")


@pytest.mark.integration
def test_bench_quick_prints_the_table_and_writes_bench_json(tmp_path):
    out = tmp_path / "bench.json"
    done = subprocess.run([sys.executable, "-m", "shared.cli", "bench", "--quick", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=240)
    print(done.stdout)  # the figures, in the test log
    assert done.returncode == 0, done.stderr[-2000:]
    assert "[1/6] bus hop" in done.stderr  # progress while it runs
    result = json.loads(out.read_text())
    rows = {r["stage"]: r for r in result["rows"]}
    for stage in STAGES:
        assert stage in rows, f"no row {stage!r}: {sorted(rows)}"
        assert rows[stage]["p50_us"] is not None and rows[stage]["p50_us"] > 0.0, rows[stage]
        assert rows[stage]["p99_us"] >= rows[stage]["p50_us"]
        assert stage in done.stdout
        floor = rows[stage]["floor"]
        assert not floor or floor in rows, f"{stage}: floor {floor!r} was not measured in the run"
    pink = rows["pink IK step (peer)"]
    assert pink["p50_us"] is not None or pink["note"].startswith(("not installed", "installed"))
    assert result["quick"] is True and not result["mission"]
