"""``mobman evaluate --out DIR``: join a running mission as a listener and write its outputs.

``mobman run`` evaluates its own run in process; this command is the same
evaluation (shared/evaluation.py) as a process of its own, for a stack that
something else started (``docker compose up``, the real robot). It only
listens: ``truth/*``, ``coord/*``, ``state/pose`` and the controllers'
telemetry. Once the mission is done (or reaches the scenario's max_time) it
writes metrics.json, timeline.csv and the figures into ``--out`` and, with
``--exit-when-done``, exits 0 on success and 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from shared import keys
from shared.bus import Bus, add_bus_arguments, bus_settings_from_args
from shared.evaluation import RunRecorder, run_end
from shared.exceptions import MobmanError
from shared.runtime import setup_logging
from shared.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario

POLL_S = 0.1


def evaluate(args: argparse.Namespace) -> int:
    try:
        settings = bus_settings_from_args(args)
        scenario = load_scenario(args.scenario or os.environ.get("MOBMAN_SCENARIO") or DEFAULT_SCENARIO)
    except ScenarioError as exc:
        print(f"mobman evaluate: invalid scenario: {exc}", file=sys.stderr)
        return 2
    except MobmanError as exc:
        print(f"mobman evaluate: {exc}", file=sys.stderr)
        return 2
    setup_logging("evaluate")
    out = Path(args.out)
    recorder = RunRecorder(scenario)
    started = time.monotonic()
    ended_by = "interrupted"
    try:
        with Bus(settings, name="evaluate") as bus:
            for key in RunRecorder.KEYS:
                bus.subscribe(key, recorder.on_message)
            bus.declare_token(keys.alive("evaluate"))  # heard from here on: the simulator may start
            print(f"mobman evaluate: listening for scenario {scenario.name}; outputs in {out}", flush=True)
            while True:
                end = run_end(recorder)
                if end is not None:
                    ended_by = end
                    time.sleep(0.3)  # let the last messages of the tick arrive
                    break
                time.sleep(POLL_S)
    except KeyboardInterrupt:
        pass
    metrics = recorder.write(out, time.monotonic() - started, ended_by)
    print(f"mobman evaluate: {'SUCCESS' if metrics['success'] else 'FAILED'} ({ended_by}); outputs in {out}", flush=True)
    if args.exit_when_done:
        return 0 if metrics["success"] else 1
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="listen to a running mission and write its outputs (metrics.json, ...)")
    add_bus_arguments(p)
    p.add_argument("--scenario", help="the mission's scenario file (default: the bundled paper scenario; env MOBMAN_SCENARIO)")
    p.add_argument("--out", required=True, help="folder for metrics.json, timeline.csv, weights.png, trajectory.png")
    p.add_argument("--exit-when-done", action="store_true", help="exit code 0 on success, 1 on a failed mission")
    p.set_defaults(func=evaluate)
