"""``mobman replay FILE.mcap``: republish a recording with its original timing, or faster.

Payload bytes go out exactly as recorded. ``--rate R`` plays R times as fast
(``--rate 0``: as fast as the bus takes them). ``--robot NEW`` rewrites every
``mobman/<old>/`` prefix to ``mobman/NEW/``, so a recording can be replayed
next to a live robot. Publishers use congestion control BLOCK, so a slow
subscriber slows the replay instead of losing messages. A damaged recording
is replayed up to the damage, with a warning; exit code 0, 2 on bad input.
"""

from __future__ import annotations

import argparse
import itertools
import signal
import sys
import threading
import time
from collections.abc import Iterable

import zenoh

from shared.commands.monitor import add_connection_arguments, connection_settings
from shared.exceptions import SettingsError
from shared.recording import (
    NotARecording,
    RecordedMessage,
    RecordingDamaged,
    iter_messages,
)

REPLAY_ATTACHMENT = b"replay"


def rewrite_robot(key: str, robot: str | None) -> str:
    """``mobman/<old>/rest`` → ``mobman/<robot>/rest``; other keys, or robot None, unchanged."""
    if robot is None:
        return key
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == "mobman":
        return f"mobman/{robot}/{parts[2]}"
    return key


def schedule_offset(t0_ns: int, t_ns: int, rate: float, previous_s: float = 0.0) -> float:
    """Offset [s] from the replay start at which a message logged at ``t_ns`` goes out (rate 0: at once).

    Log times can step back by a hair (receipt on two zenoh threads); the
    schedule never goes backwards (``previous_s`` is the last offset).
    """
    if rate <= 0.0:
        return 0.0
    return max(previous_s, (t_ns - t0_ns) / 1e9 / rate)


def replay_schedule(log_times_ns: list[int], rate: float) -> list[float]:
    """Offsets [s] for a whole list of log times (see ``schedule_offset``)."""
    out: list[float] = []
    for t in log_times_ns:
        out.append(schedule_offset(log_times_ns[0], t, rate, out[-1] if out else 0.0))
    return out


class Replayer:
    """Publishes RecordedMessages on a session, one declared publisher per (rewritten) key."""

    def __init__(self, session: zenoh.Session, robot: str | None = None):
        self.session = session
        self.robot = robot
        self._publishers: dict[str, zenoh.Publisher] = {}
        self.sent = 0

    def publish(self, msg: RecordedMessage) -> None:
        key = rewrite_robot(msg.key, self.robot)
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        pub.put(msg.data, attachment=REPLAY_ATTACHMENT)
        self.sent += 1

    def close(self) -> None:
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        self._publishers.clear()


def flush_session(session: zenoh.Session, timeout_s: float = 5.0) -> int:
    """Wait until what was put has reached the router: a query round trip travels behind the data.

    Closing a session right after a burst of puts drops what is still queued.
    The router's admin space answers a query once it has handled everything
    sent before it on the same link (same priority, one TCP stream). A query on
    a key nobody serves is no barrier: the session answers it locally. Returns
    how many routers answered (0 without a router or admin space).
    """
    answered = 0
    for reply in session.get("@/*/router", timeout=timeout_s):
        answered += reply.ok is not None
    return answered


def replay_messages(replayer: Replayer, messages: Iterable[RecordedMessage], rate: float, stop: threading.Event) -> int:
    """Send ``messages`` (streamed, never all in memory) on their schedule until done or ``stop``.

    Returns how many went out. RecordingDamaged from the iterator propagates
    after the messages before the damage have been sent.
    """
    start = t0 = None
    offset = 0.0
    for msg in messages:
        if t0 is None:
            t0, start = msg.log_time_ns, time.monotonic()
        offset = schedule_offset(t0, msg.log_time_ns, rate, offset)
        delay = start + offset - time.monotonic()
        if delay > 0 and stop.wait(delay):
            break
        if stop.is_set():
            break
        replayer.publish(msg)
    return replayer.sent


def run_replay(args: argparse.Namespace) -> int:
    try:
        settings = connection_settings(args)
        if args.rate < 0:
            raise SettingsError(f"--rate {args.rate}: expected >= 0 (0 = as fast as possible)")
        if args.robot and ("/" in args.robot or "*" in args.robot):
            raise SettingsError(f"--robot {args.robot!r} must be a single key chunk")
    except SettingsError as exc:
        print(f"mobman replay: {exc}", file=sys.stderr)
        return 2
    messages = iter_messages(args.file)
    try:
        first = next(messages, None)  # a file that is not a recording is refused before connecting
    except NotARecording as exc:
        print(f"mobman replay: {exc}", file=sys.stderr)
        return 2
    except RecordingDamaged as exc:
        print(f"mobman replay: {exc}; nothing to replay", file=sys.stderr)
        return 2
    if first is None:
        print(f"mobman replay: {args.file} holds no messages", file=sys.stderr)
        return 0
    damage = None

    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh.open(settings.zenoh_config())
    except zenoh.ZError as exc:
        print(f"mobman replay: cannot open a zenoh session: {exc}", file=sys.stderr)
        return 2
    try:
        with session:
            replayer = Replayer(session, args.robot)
            if args.wait > 0:
                stop.wait(args.wait)  # let subscribers' interests reach us before the first put
            try:
                replay_messages(replayer, itertools.chain([first], messages), args.rate, stop)
            except RecordingDamaged as exc:
                damage = exc
                print(f"mobman replay: warning: {exc}; replayed the messages before the damage", file=sys.stderr)
            sent = replayer.sent
            if flush_session(session) == 0:
                stop.wait(args.linger)  # peer to peer or no admin space: no barrier, give the queues time
            replayer.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(
        f"mobman replay: sent {sent} messages from {args.file}"
        + (f" onto robot {args.robot}" if args.robot else "")
        + (" (recording damaged)" if damage else ""),
        file=sys.stderr,
    )
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="MCAP recording made by `mobman record`")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor: 1 = original timing, 2 = twice as fast, 0 = no waiting")
    parser.add_argument("--linger", type=float, default=2.0, help="seconds to wait before closing when no router answers the flush query (default 2)")
    parser.add_argument("--wait", type=float, default=0.5, help="seconds to wait after connecting before the first message (default 0.5)")
    add_connection_arguments(parser)
    # --robot here means the target robot: replace the help text the connection group gave it.
    for action in parser._actions:
        if action.dest == "robot":
            action.help = "republish under mobman/<NEW>/ instead of the recorded robot name"
            action.metavar = "NEW"


def register(subparsers) -> None:
    p = subparsers.add_parser("replay", help="republish an MCAP recording")
    add_arguments(p)
    p.set_defaults(func=run_replay)


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m shared.commands.replay")
    add_arguments(_parser)
    raise SystemExit(run_replay(_parser.parse_args()))
