"""``mobman record -o FILE.mcap [KEYEXPR...]``: record the key space to MCAP (layout in shared/recording.py).

The Zenoh callback copies the payload and enqueues it (no disk I/O, no
decoding); the QueuedRecorder's thread writes. Ctrl-C / SIGTERM / ``--duration``
stop the subscribers first, then drain the queue and write the MCAP summary
and footer, so a stopped recording is complete. Exit code 0, or 1 if any
message was dropped (queue over its limit, write error), 2 on bad input.

Unless ``--no-foxglove``, the robot's messages are also written in Foxglove's schemas
(shared/foxglove_tap.py), so Foxglove shows the scene, scan, image and plots of the file;
the world comes from ``--scenario`` (default ``$MOBMAN_SCENARIO``, set by ``mobman run``).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import zenoh

from shared.commands.monitor import DEFAULT_KEYEXPR, add_connection_arguments, connection_settings, resolve_keyexpr
from shared.exceptions import MobmanError, SettingsError
from shared.recording import QueuedRecorder, RecordingError, RecordingWriter


def dedupe_keyexprs(exprs: list[str]) -> list[str]:
    """Drop expressions another one already includes, so no sample is recorded twice."""
    kept: list[str] = []
    for expr in dict.fromkeys(exprs):
        ke = zenoh.KeyExpr(expr)
        if any(zenoh.KeyExpr(k).includes(ke) for k in kept):
            continue
        kept = [k for k in kept if not ke.includes(zenoh.KeyExpr(k))]
        kept.append(expr)
    return kept


def zenoh_time_ns(timestamp: zenoh.Timestamp | None) -> int | None:
    """A sample's Zenoh timestamp (HLC, Unix epoch) in ns, or None when it has none."""
    if timestamp is None:
        return None
    return timestamp.get_time_as_ntp64().as_nanos()


class Recording:
    """Subscribers on ``keyexprs`` feeding a QueuedRecorder. ``start`` on an open session; ``stop`` returns stats."""

    def __init__(self, session: zenoh.Session, keyexprs: list[str], recorder: QueuedRecorder):
        self.session = session
        self.keyexprs = dedupe_keyexprs(keyexprs)
        self.recorder = recorder
        self._subscribers: list = []

    def _callback(self, earlier: list[zenoh.KeyExpr]):
        enqueue = self.recorder.enqueue

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            # Partly overlapping expressions: the earliest subscriber that matches records it.
            if earlier and any(e.includes(zenoh.KeyExpr(key)) for e in earlier):
                return
            try:
                enqueue(key, sample.payload.to_bytes(), time.time_ns(), zenoh_time_ns(sample.timestamp))
            except Exception as exc:  # never lose a sample silently on a zenoh thread
                self.recorder.drop(f"callback error on {key}: {type(exc).__name__}: {exc}")

        return on_sample

    def start(self) -> "Recording":
        for i, expr in enumerate(self.keyexprs):
            ke = zenoh.KeyExpr(expr)
            earlier = [zenoh.KeyExpr(e) for e in self.keyexprs[:i] if zenoh.KeyExpr(e).intersects(ke)]
            self._subscribers.append(self.session.declare_subscriber(expr, self._callback(earlier)))
        return self

    def stop(self):
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass  # the session is already closing
        self._subscribers.clear()
        return self.recorder.close()


def _tap_robot(keyexprs: list[str], default: str) -> str:
    """The robot whose Foxglove channels are written: that of the first expression naming one (mobman/<robot>/…)."""
    for expr in keyexprs:
        parts = expr.split("/")
        if len(parts) >= 2 and parts[0] == "mobman" and parts[1] and "*" not in parts[1] and "$" not in parts[1]:
            return parts[1]
    return default


def run_record(args: argparse.Namespace) -> int:
    try:
        settings = connection_settings(args)
        keyexprs = [resolve_keyexpr(e, settings.robot) for e in (args.keyexprs or [DEFAULT_KEYEXPR])]
    except SettingsError as exc:
        print(f"mobman record: {exc}", file=sys.stderr)
        return 2
    out = Path(args.output)
    metadata = {
        "keyexprs": " ".join(keyexprs),
        "robot": settings.robot,
        "connect": ",".join(settings.connect),
        "host": socket.gethostname(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    # Foxglove channels beside the msgpack ones (a local addition: the tap runs on the writer thread).
    scenario_path = args.scenario or os.environ.get("MOBMAN_SCENARIO")
    metadata["foxglove"] = "off" if args.no_foxglove else "on"
    tap = None
    try:
        writer = RecordingWriter(out, metadata)
        if not args.no_foxglove:
            from shared.foxglove_tap import FoxgloveTap
            from shared.scenario import load_scenario

            tap = FoxgloveTap(writer, _tap_robot(keyexprs, settings.robot), load_scenario(scenario_path) if scenario_path else None)
        recorder = QueuedRecorder(writer, after_write=tap)
    except (RecordingError, MobmanError) as exc:
        print(f"mobman record: {exc}", file=sys.stderr)
        return 2

    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    started = time.monotonic()
    try:
        session = zenoh.open(settings.zenoh_config())
    except zenoh.ZError as exc:
        recorder.close()
        print(f"mobman record: cannot open a zenoh session: {exc}", file=sys.stderr)
        return 2
    try:
        with session:
            recording = Recording(session, keyexprs, recorder).start()
            if not args.quiet:
                print(f"mobman record: recording {' '.join(recording.keyexprs)} to {out} (Ctrl-C to stop)", file=sys.stderr, flush=True)
            stop.wait(args.duration)
            stats = recording.stop()
    finally:
        recorder.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    elapsed = time.monotonic() - started
    keys = len(recorder.writer.keys)
    print(
        f"mobman record: {stats.written} messages ({stats.bytes_received / 1e6:.2f} MB) on {keys} keys in {elapsed:.1f} s "
        f"to {out}; dropped {stats.dropped}" + (f"; errors: {stats.errors}" if stats.errors else ""),
        file=sys.stderr,
        flush=True,
    )
    if tap is not None:
        print(f"mobman record: Foxglove channels: {tap.stats.written} messages from {tap.stats.converted} converted; "
              f"{tap.stats.errors} not convertible" + (f" ({tap.stats.last_errors[:3]})" if tap.stats.errors else ""),
              file=sys.stderr, flush=True)
    return 1 if stats.dropped else 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyexprs", nargs="*", metavar="KEYEXPR", help=f"key expressions to record (default {DEFAULT_KEYEXPR})")
    parser.add_argument("-o", "--output", required=True, help="MCAP file to write")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: until Ctrl-C/SIGTERM)")
    parser.add_argument("--quiet", action="store_true", help="no start-up line")
    parser.add_argument("--no-foxglove", action="store_true", help="only the msgpack channels, no Foxglove-schema channels")
    parser.add_argument("--scenario", help="scenario whose world the Foxglove channels draw (default $MOBMAN_SCENARIO; else none)")
    add_connection_arguments(parser)


def register(subparsers) -> None:
    p = subparsers.add_parser("record", help="record keys to an MCAP file")
    add_arguments(p)
    p.set_defaults(func=run_record)


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m shared.commands.record")
    add_arguments(_parser)
    raise SystemExit(run_record(_parser.parse_args()))
