"""Mission robustness: every bundled scenario through `mobman run` over several seeds.

The seed changes every random stream of the simulator (slip, odometry, laser and camera noise),
so a scenario that only succeeds for its own seed shows up here. Prints, per scenario, the
success count and the median / worst sim time, wall time and place error, and every failure's
summary line.

Run: .venv/bin/python tests/bench/bench_missions.py [--seeds 1 2 3] [--scenario F ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.conftest import free_port  # noqa: E402

SCENARIOS = sorted((ROOT / "shared" / "scenarios").glob("*.toml"))


def run_once(scenario: Path, seed: int, out: Path) -> tuple[int, dict | None, str]:
    argv = [sys.executable, "-m", "shared.cli", "run", "--scenario", str(scenario), "--seed", str(seed),
            "--out", str(out), "--listen", f"tcp/127.0.0.1:{free_port()}", "--quiet"]
    res = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=1800)
    summary = next((line for line in res.stdout.splitlines() if " — " in line), res.stderr.strip()[-300:])
    metrics = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else None
    return res.returncode, metrics, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--scenario", type=Path, nargs="+", default=SCENARIOS)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenario:
            ok, sim_t, wall_t, err, failures = 0, [], [], [], []
            for seed in args.seeds:
                code, m, summary = run_once(scenario, seed, Path(tmp) / f"{scenario.stem}-{seed}")
                if code == 0 and m is not None and m["success"]:
                    ok += 1
                    sim_t.append(m["sim_time_s"])
                    wall_t.append(m["wall_time_s"])
                    err.extend(100.0 * t["place_error_m"] for t in m["tasks"])
                else:
                    failures.append(f"seed {seed}: exit {code}: {summary}")
            line = f"{scenario.name:22s} {ok}/{len(args.seeds)} succeeded"
            if ok:
                line += (f"  sim s median {np.median(sim_t):6.1f} max {max(sim_t):6.1f}"
                         f"  wall s median {np.median(wall_t):6.1f}"
                         f"  place error cm median {np.median(err):4.1f} max {max(err):4.1f}")
            print(line, flush=True)
            for f in failures:
                print("    " + f, flush=True)


if __name__ == "__main__":
    main()
