"""Localization and missions under the `ideal` and `realistic` sensor profiles, side by side.

Each bundled scenario (or --scenario FILE ...) is run through `mobman run` (lockstep) with its
[sensors] profile set to each of --profiles, over --seeds, one run at a time on ports from
--port-base. Prints per scenario and profile: successes, collisions, sim time median / max, and the
localization rms / max position error, rms heading error, mean NEES and time not tracking
(median and worst over the seeds), and the minimum arm clearance.

Run: .venv/bin/python tests/bench/bench_sensor_profiles.py --seeds 1 2 3 --port-base 17200
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "shared" / "scenarios").glob("*.toml"))


def with_profile(scenario: Path, profile: str, out_dir: Path) -> Path:
    """A copy of the scenario with [sensors] profile = PROFILE appended (the bundled files have none)."""
    text = scenario.read_text()
    if "[sensors]" in text:
        raise SystemExit(f"{scenario} already has a [sensors] table")
    path = out_dir / f"{scenario.stem}-{profile}.toml"
    path.write_text(text + f'\n[sensors]\nprofile = "{profile}"\n')
    return path


def run_once(scenario: Path, seed: int, out: Path, port: int) -> dict | None:
    argv = [sys.executable, "-m", "shared.cli", "run", "--scenario", str(scenario), "--seed", str(seed),
            "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}", "--quiet"]
    env = dict(os.environ, MOBMAN_LOCKSTEP_TIMEOUT="60", MOBMAN_COMMAND_TIMEOUT="60")
    subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=3600, env=env)
    path = out / "metrics.json"
    return json.loads(path.read_text()) if path.exists() else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--scenario", type=Path, nargs="+", default=SCENARIOS)
    ap.add_argument("--profiles", nargs="+", default=["ideal", "realistic"])
    ap.add_argument("--port-base", type=int, default=17200)
    ap.add_argument("--json", type=Path, default=None, help="also write every run's metrics here")
    args = ap.parse_args()
    results: dict = {}
    port = args.port_base
    with tempfile.TemporaryDirectory() as tmp:
        # seed-major: every scenario and profile once before the next seed (a partial campaign covers all)
        for seed in args.seeds:
            for sc in args.scenario:
                for profile in args.profiles:
                    path = with_profile(sc, profile, Path(tmp)) if seed == args.seeds[0] else Path(tmp) / f"{sc.stem}-{profile}.toml"
                    m = run_once(path, seed, Path(tmp) / f"{sc.stem}-{profile}-{seed}", port)
                    port += 1
                    results.setdefault((sc.name, profile), []).append(m)
                    loc = (m or {}).get("localization", {})
                    print(f"{sc.name} {profile} seed {seed}: success {m and m['success']}, sim {m and m['sim_time_s']} s, "
                          f"rms {loc.get('rms_position_error_m')} max {loc.get('max_position_error_m')} m, "
                          f"heading {loc.get('rms_heading_error_deg')} deg, NEES {loc.get('mean_nees')}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({f"{k[0]}|{k[1]}": v for k, v in results.items()}, indent=1))
    print("\n| scenario | profile | succeeded | collisions | sim time median / max s | rms pos median / max cm "
          "| max pos worst cm | rms heading median / max deg | mean NEES median | not tracking max s | min arm clearance cm |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (name, profile), runs in results.items():
        ok = [m for m in runs if m]
        if not ok:
            print(f"| {name} | {profile} | 0/{len(runs)} | | | | | | | | |")
            continue

        def col(f, ok=ok):
            return np.array([f(m) for m in ok], dtype=float)

        t = col(lambda m: m["sim_time_s"])
        rms = col(lambda m: m["localization"]["rms_position_error_m"]) * 100
        mx = col(lambda m: m["localization"]["max_position_error_m"]) * 100
        hd = col(lambda m: m["localization"]["rms_heading_error_deg"])
        nees = col(lambda m: m["localization"]["mean_nees"] or np.nan)
        nt = col(lambda m: m["localization"]["time_not_tracking_s"])
        arm = col(lambda m: m["min_arm_clearance_m"] if m["min_arm_clearance_m"] is not None else np.nan) * 100
        succ = sum(bool(m["success"]) for m in ok)
        coll = sum(int(m["collisions"]) for m in ok)
        print(f"| {name} | {profile} | {succ}/{len(runs)} | {coll} | {np.median(t):.1f} / {t.max():.1f} | "
              f"{np.median(rms):.2f} / {rms.max():.2f} | {mx.max():.2f} | {np.median(hd):.3f} / {hd.max():.3f} | "
              f"{np.nanmedian(nees):.2f} | {nt.max():.2f} | {np.nanmin(arm):.1f} |")


if __name__ == "__main__":
    main()
