"""``mobman plot FILE.mcap``: weights.png and trajectory.png (docs/outputs.md) from a recording.

The timeline is rebuilt from the recorded keys: one row per ``coord/weights``
message (its ``stamp`` is the row's t), joined with the latest ``truth/state``,
``state/pose`` and ``coord/plan`` stamped at or before it. Joining by stamp,
not by arrival order, makes the rows the same however the messages
interleaved on the wire. Picks and places are where ``truth/state.holding``
changes (tool position at that moment); without ground truth, the scenario's
object positions and task places stand in.
"""

from __future__ import annotations

import argparse
import bisect
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from shared import codec, keys
from shared.exceptions import DecodeError, MessageError
from shared.messages import validate
from shared.recording import NotARecording, RecordingDamaged, iter_messages
from shared.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario

PLOT_KEYS = (keys.WEIGHTS, keys.TRUTH_STATE, keys.POSE, keys.PLAN)
NAN = float("nan")


class PlotError(Exception):
    """The recording holds nothing to plot (no coord/weights), or several robots and no --robot."""


class Timeline(NamedTuple):
    """Rows in the timeline.csv layout, pick and place points (x, y) [m], and what was skipped."""

    rows: list[dict]
    picks: list[tuple[float, float]]
    places: list[tuple[float, float]]
    has_truth: bool
    skipped: dict[str, int]


def _robots(keys) -> set[str]:
    return {k.split("/")[1] for k in keys if k.startswith("mobman/") and k.count("/") >= 2}


def collect(messages, robot: str | None = None) -> tuple[dict[str, list[dict]], dict[str, int], str]:
    """Decode and validate the plotted keys of ``messages`` (RecordedMessage iterable), per key, sorted by stamp.

    Returns (per-key messages, skipped counts by reason, the robot used).

    Raises:
        PlotError: several robots in the recording and ``robot`` not given.
    """
    per_key: dict[str, list[dict]] = {k: [] for k in PLOT_KEYS}
    skipped: dict[str, int] = {}
    seen_robots: dict[str, dict[str, list[dict]]] = {}
    for msg in messages:
        parts = msg.key.split("/", 2)
        if len(parts) != 3 or parts[0] != "mobman" or parts[2] not in per_key:
            continue
        if robot is not None and parts[1] != robot:
            continue
        try:
            decoded = validate(parts[2], codec.decode(msg.data))
        except (DecodeError, MessageError) as exc:
            skipped[exc.reason] = skipped.get(exc.reason, 0) + 1
            continue
        seen_robots.setdefault(parts[1], {k: [] for k in PLOT_KEYS})[parts[2]].append(decoded)
    if not seen_robots:
        return per_key, skipped, robot or ""
    if len(seen_robots) > 1:
        raise PlotError(f"the recording holds robots {sorted(seen_robots)}: choose one with --robot")
    (name, per_key), = seen_robots.items()
    for msgs in per_key.values():
        msgs.sort(key=lambda m: m["stamp"])  # stable: equal stamps keep file order
    return per_key, skipped, name


def _latest(msgs: list[dict], stamps: list[float], t: float) -> dict | None:
    i = bisect.bisect_right(stamps, t)
    return msgs[i - 1] if i else None


def build_timeline(per_key: dict[str, list[dict]], skipped: dict[str, int] | None = None) -> Timeline:
    """Join the per-key messages into timeline rows (see the module docstring)."""
    stamps = {k: [m["stamp"] for m in v] for k, v in per_key.items()}
    rows: list[dict] = []
    for w in per_key[keys.WEIGHTS]:
        t = w["stamp"]
        truth = _latest(per_key[keys.TRUTH_STATE], stamps[keys.TRUTH_STATE], t)
        pose = _latest(per_key[keys.POSE], stamps[keys.POSE], t)
        plan = _latest(per_key[keys.PLAN], stamps[keys.PLAN], t)
        rows.append(
            {
                "t": t,
                "w_mobile": w["w_mobile"],
                "w_acquisition": w["w_acquisition"],
                "w_retract": w["w_retract"],
                "true_x": truth["x"] if truth else NAN,
                "true_y": truth["y"] if truth else NAN,
                "true_theta": truth["theta"] if truth else NAN,
                "est_x": pose["x"] if pose else NAN,
                "est_y": pose["y"] if pose else NAN,
                "est_theta": pose["theta"] if pose else NAN,
                "phase": plan["phase"] if plan else "unknown",
            }
        )
    picks, places = [], []
    previous = None
    for truth in per_key[keys.TRUTH_STATE]:
        holding = truth["holding"]
        tool_xy = (float(truth["tool_pose"][0, 3]), float(truth["tool_pose"][1, 3]))
        if holding and not previous:
            picks.append(tool_xy)
        elif previous and not holding:
            places.append(tool_xy)
        previous = holding
    return Timeline(rows, picks, places, bool(per_key[keys.TRUTH_STATE]), dict(skipped or {}))


class _UpToDamage:
    """Iterate a recording, stopping quietly at damage; ``damage`` then holds the error."""

    def __init__(self, path):
        self.path = path
        self.damage: RecordingDamaged | None = None

    def __iter__(self):
        try:
            yield from iter_messages(self.path)
        except RecordingDamaged as exc:
            self.damage = exc


def run_plot(args: argparse.Namespace) -> int:
    # matplotlib takes seconds to import: only `mobman plot` pays for it, not every `mobman` command.
    from shared.figures import FigureError, plot_trajectory, plot_weights

    out_dir = Path(args.out)
    messages = _UpToDamage(args.file)
    try:
        per_key, skipped, robot = collect(messages, args.robot)  # streamed: camera frames never pile up
        timeline = build_timeline(per_key, skipped)
        if not timeline.rows:
            raise PlotError(f"{args.file}: no coord/weights messages{f' for robot {robot}' if robot else ''}: nothing to plot")
        written = [plot_weights(timeline.rows, out_dir / "weights.png")]
        if timeline.has_truth:
            picks, places = timeline.picks, timeline.places
            scenario = _scenario(args.scenario)
            if not picks and not places:
                picks = [tuple(np.asarray(o.position)[:2]) for o in scenario.objects]
                places = [tuple(np.asarray(task.place)[:2]) for task in scenario.tasks]
            written.append(plot_trajectory(scenario, timeline.rows, picks, places, out_dir / "trajectory.png"))
        else:
            print("mobman plot: no truth/state in the recording: trajectory.png needs the true path, skipped", file=sys.stderr)
    except NotARecording as exc:
        print(f"mobman plot: {exc}", file=sys.stderr)
        return 2
    except (PlotError, FigureError, ScenarioError) as exc:
        print(f"mobman plot: {exc}", file=sys.stderr)
        return 2
    damage = messages.damage
    if damage:
        print(f"mobman plot: warning: {damage}; plotted the messages before the damage", file=sys.stderr)
    if timeline.skipped:
        print(f"mobman plot: skipped invalid messages: {timeline.skipped}", file=sys.stderr)
    print(f"mobman plot: {len(timeline.rows)} rows{' (recording damaged)' if damage else ''} -> " + ", ".join(map(str, written)))
    return 0


def _scenario(path: str | None):
    return load_scenario(path or DEFAULT_SCENARIO)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="MCAP recording holding coord/weights, truth/state, state/pose, coord/plan")
    parser.add_argument("-o", "--out", default=".", help="directory for weights.png and trajectory.png (default .)")
    parser.add_argument("--scenario", default=None, help="scenario TOML for the map (default: the bundled paper scenario)")
    parser.add_argument("--robot", default=None, help="robot to plot when the recording holds several")


def register(subparsers) -> None:
    p = subparsers.add_parser("plot", help="weights.png and trajectory.png from an MCAP recording")
    add_arguments(p)
    p.set_defaults(func=run_plot)


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m shared.commands.plot")
    add_arguments(_parser)
    raise SystemExit(run_plot(_parser.parse_args()))
