"""``mobman view``: a live Foxglove view of a run, over the Foxglove WebSocket protocol.

It joins the run as a Zenoh client, turns the messages it needs (shared/foxglove_convert.py,
the same conversion ``mobman record`` writes into recordings) into Foxglove's built-in
schemas and serves them with the ``foxglove-sdk`` WebSocket server on ``--host:--port``
(127.0.0.1:8765), behind a relay that accepts both names of the protocol's subprotocol
(shared/foxglove_relay.py). Open it in Foxglove with "Open connection" → Foxglove WebSocket →
``ws://127.0.0.1:8765``; the layout is docs/foxglove-layout.json.

The viewer only listens. Zenoh callbacks append the payload to a bounded queue (camera
frames: the latest only); one thread decodes, converts and logs. When the queue is full
the oldest sample is dropped and counted; a sample that cannot be decoded or converted is
counted too; the view never stops for bad input. The camera is taken from Zenoh (and
converted to JPEG) only while a client is subscribed to its image or calibration.

The view is an observer and must not slow the loop it watches: each input key is taken at
most ``--max-rate`` times per wall second on average (a token bucket of 10) (30 Hz: every tick of a 20 Hz real-time run,
a thinned stream of a lockstep run that goes faster than real time; the thinned samples
are counted, not errors), and the process runs under Linux's ``SCHED_IDLE`` (``--idle-priority``,
on by default; ``--nice``, 10, where that is off or unavailable) so the control processes win
the CPU whenever both want it.
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from shared.commands.monitor import add_connection_arguments, connection_settings
from shared.exceptions import MobmanError, SettingsError

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"
QUEUE_LEN = 2000  # samples waiting to be converted (a few seconds of the whole system)
STATS_EVERY_S = 10.0
DEFAULT_MAX_RATE_HZ = 30.0  # above the paper's 20 Hz, so a real-time run is shown tick by tick
DEFAULT_NICE = 10
BURST = 10.0  # samples per key that may come at once (a lockstep run under load is bursty)
CAMERA_KEY = "sensor/camera"
CAMERA_TOPICS = ("/camera/image", "/camera/calibration")  # the channels made of sensor/camera
CAMERA_SYNC_S = 0.5  # how often the camera subscription follows the clients' subscriptions


class ViewerStats:
    """What the viewer did: samples received, converted, dropped (queue full, undecodable, unconvertible)."""

    def __init__(self) -> None:
        self.received = 0
        self.converted = 0
        self.published = 0
        self.queue_full = 0
        self.camera_superseded = 0
        self.camera_skipped = 0  # no client subscribed to the image: not encoded
        self.rate_limited = 0  # samples above --max-rate per key: thinned, not lost data
        self.bad_payload = 0
        self.conversion_errors = 0
        self.last_error = ""

    def line(self) -> str:
        return (f"received {self.received}, converted {self.converted}, published {self.published} Foxglove messages; "
                f"thinned to --max-rate {self.rate_limited}; "
                f"dropped: queue full {self.queue_full}, camera superseded {self.camera_superseded}, "
                f"undecodable {self.bad_payload}, unconvertible {self.conversion_errors}"
                + (f" (last: {self.last_error})" if self.last_error else ""))


class RateLimiter:
    """--max-rate per key as a token bucket: the mean rate is bounded, a burst of a loaded lockstep run is not cut."""

    def __init__(self, rate_hz: float, burst: float = BURST) -> None:
        self.rate_hz = rate_hz  # 0: no limit
        self.burst = burst
        self._tokens: dict[str, tuple[float, float]] = {}  # key -> (tokens, when)

    def take(self, key: str, now: float) -> bool:
        if self.rate_hz <= 0:
            return True
        tokens, then = self._tokens.get(key, (self.burst, now))
        tokens = min(self.burst, tokens + (now - then) * self.rate_hz)
        taken = tokens >= 1.0
        self._tokens[key] = (tokens - 1.0 if taken else tokens, now)
        return taken


class Viewer:
    """Zenoh subscribers → conversion → Foxglove channels on one foxglove.Context (the server's)."""

    def __init__(self, session: zenoh.Session, robot: str, scenario, context, max_rate_hz: float = DEFAULT_MAX_RATE_HZ) -> None:
        from shared import foxglove_convert as fc

        self._fc = fc
        self.session = session
        self.prefix = f"mobman/{robot}/"
        self.converter = fc.Converter(scenario)
        self.stats = ViewerStats()
        self.channels = make_channels(context)
        self._queue: collections.deque = collections.deque()
        self._camera: tuple[str, bytes] | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._subs: list[Any] = []
        self._camera_sub: Any = None
        self._limiter = RateLimiter(max_rate_hz)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a zenoh thread: copy, enqueue, return.
        key = str(sample.key_expr)[len(self.prefix):]
        now = time.monotonic()
        with self._lock:
            self.stats.received += 1
            if not self._limiter.take(key, now):
                self.stats.rate_limited += 1
                return
        data = sample.payload.to_bytes()
        with self._lock:
            if key == "sensor/camera":
                if self._camera is not None:
                    self.stats.camera_superseded += 1
                self._camera = (key, data)
            else:
                if len(self._queue) >= QUEUE_LEN:
                    self._queue.popleft()
                    self.stats.queue_full += 1
                self._queue.append((key, data))
        self._wake.set()

    def start(self) -> Viewer:
        for key in self._fc.INPUT_KEYS:
            if key != CAMERA_KEY:  # the camera only while someone watches it: sync_camera_subscription
                self._subs.append(self.session.declare_subscriber(self.prefix + key, self._on_sample))
        for out in self.converter.world(0.0):
            self.publish(out)
        return self

    def sync_camera_subscription(self) -> None:
        """Take ``sensor/camera`` from Zenoh only while a client is subscribed to a channel made of it.

        A frame is 230 kB a tick (4.6 MB/s at 20 Hz): unwatched, the router would still copy every
        one to the viewer, and that copy is on the control loop's CPU."""
        watched = any(self.channels[t].has_sinks() for t in CAMERA_TOPICS)
        if watched and self._camera_sub is None:
            self._camera_sub = self.session.declare_subscriber(self.prefix + CAMERA_KEY, self._on_sample)
        elif not watched and self._camera_sub is not None:
            try:
                self._camera_sub.undeclare()
            except zenoh.ZError:
                pass  # the session is closing
            self._camera_sub = None

    def stop(self) -> None:
        if self._camera_sub is not None:
            self._subs.append(self._camera_sub)
            self._camera_sub = None
        for sub in self._subs:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass  # the session is closing
        self._subs.clear()

    def publish(self, out) -> None:
        self.channels[out.topic].log(out.message)  # typed channels take the message, JSON ones the dict
        self.stats.published += 1

    def _next(self) -> tuple[str, bytes] | None:
        with self._lock:
            if self._queue:
                return self._queue.popleft()
            if self._camera is not None:
                item, self._camera = self._camera, None
                return item
            self._wake.clear()
            return None

    def process(self, key: str, data: bytes) -> None:
        """Decode, convert and publish one sample (on the viewer's own thread)."""
        if key == "sensor/camera" and not self.channels["/camera/image"].has_sinks():
            self.stats.camera_skipped += 1  # nobody looks: no JPEG encoding
            return
        try:
            msg = msgpack.unpackb(data, raw=False)
        except Exception as exc:  # noqa: BLE001 -- msgpack raises several unrelated types on garbage
            self.stats.bad_payload += 1
            self.stats.last_error = f"{key}: undecodable payload ({type(exc).__name__})"
            return
        try:
            outs = self.converter.convert(key, msg)
        except (self._fc.ConversionError, ValueError, TypeError) as exc:
            self.stats.conversion_errors += 1
            self.stats.last_error = str(exc)
            return
        self.stats.converted += 1
        for out in outs:
            self.publish(out)

    def run(self, stop: threading.Event, quiet: bool = False) -> None:
        next_stats = time.monotonic() + STATS_EVERY_S
        next_sync = 0.0
        while not stop.is_set():
            if time.monotonic() >= next_sync:
                next_sync = time.monotonic() + CAMERA_SYNC_S
                self.sync_camera_subscription()
            item = self._next()
            if item is None:
                self._wake.wait(0.2)
            else:
                self.process(*item)
            if not quiet and time.monotonic() >= next_stats:
                next_stats += STATS_EVERY_S
                print(f"mobman view: {self.stats.line()}", file=sys.stderr, flush=True)


def make_channels(context) -> dict:
    """One Foxglove channel per topic of the conversion, on ``context``."""
    import foxglove
    import foxglove.channels as fch

    from shared import foxglove_convert as fc

    channels: dict[str, Any] = {}
    for topic, cls in fc.PROTOBUF_CHANNELS.items():
        channels[topic] = getattr(fch, cls.__name__ + "Channel")(topic, context=context)
    for topic, schema in fc.JSON_CHANNELS.items():
        channels[topic] = foxglove.Channel(topic, schema=schema, context=context)
    return channels


def lower_priority(idle: bool, nice: int) -> str:
    """Make this process an observer of the CPU; what it got ("SCHED_IDLE", "nice N" or "unchanged").

    Called before any thread starts (Linux applies both per thread; later threads inherit). SCHED_IDLE
    runs the viewer only on a core the control processes leave idle: with the loop's processes all
    waking at each tick, a nice-10 viewer still takes ~10 % of a core inside that burst, an idle one
    waits for its end. Where SCHED_IDLE is not available, ``nice`` is the fallback.
    """
    if idle and hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return "SCHED_IDLE"
        except OSError:
            pass  # e.g. a seccomp profile that forbids it: fall back to nice below
    if nice:
        os.nice(nice)
        return f"nice {nice}"
    return "unchanged"


def scenario_from(args: argparse.Namespace):
    """The scenario to draw: --scenario, else $MOBMAN_SCENARIO (set by `mobman run`), else none."""
    from shared.scenario import load_scenario

    path = args.scenario or os.environ.get("MOBMAN_SCENARIO")
    return load_scenario(Path(path)) if path else None


def run_view(args: argparse.Namespace) -> int:
    try:
        settings = connection_settings(args)
        scenario = scenario_from(args)
    except (SettingsError, MobmanError) as exc:
        print(f"mobman view: {exc}", file=sys.stderr)
        return 2
    if args.max_rate < 0:
        print("mobman view: --max-rate must be ≥ 0 (0: no limit)", file=sys.stderr)
        return 2
    priority = lower_priority(args.idle_priority, args.nice)
    import foxglove

    context = foxglove.Context()
    # The SDK's server speaks only the protocol's new name; unless --direct, it listens on a loopback
    # port of its own and the relay (shared/foxglove_relay.py) serves both names on the user's port.
    sdk_host, sdk_port = (args.host, args.port) if args.direct else ("127.0.0.1", 0)
    try:
        server = foxglove.start_server(name=f"mobman {settings.robot}", host=sdk_host, port=sdk_port, context=context)
    except Exception as exc:  # noqa: BLE001 -- the SDK raises its own error types (port in use, bad host)
        print(f"mobman view: cannot start the Foxglove server on {sdk_host}:{sdk_port}: {exc}", file=sys.stderr)
        return 2
    relay = None
    if not args.direct:
        from shared.foxglove_relay import SubprotocolRelay

        try:
            relay = SubprotocolRelay(args.host, args.port, server.port).start()
        except OSError as exc:
            server.stop()
            print(f"mobman view: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
            return 2
    public_port = relay.port if relay is not None else server.port
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    viewer: Viewer | None = None
    try:
        with zenoh.open(settings.zenoh_config()) as session:
            viewer = Viewer(session, settings.robot, scenario, context, args.max_rate).start()
            if not args.quiet:
                print(f"mobman view: Foxglove WebSocket on ws://{args.host}:{public_port} for mobman/{settings.robot}/** "
                      f"via {','.join(settings.connect) or settings.mode}"
                      + (f"; world from {scenario.name}" if scenario else "; no scenario: no world scene")
                      + f"; priority {priority}",
                      file=sys.stderr, flush=True)
            try:
                viewer.run(stop, args.quiet)
            finally:
                viewer.stop()
    except zenoh.ZError as exc:
        print(f"mobman view: cannot open a zenoh session: {exc}", file=sys.stderr)
        return 2
    finally:
        if relay is not None:
            relay.stop()
        server.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if viewer is not None:
        print(f"mobman view: {viewer.stats.line()}", file=sys.stderr, flush=True)
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT}; 0: any free port)")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help=f"address to bind (default {DEFAULT_HOST}; only loopback unless you say otherwise)")
    parser.add_argument("--scenario", help="scenario whose world to draw (default $MOBMAN_SCENARIO, set by `mobman run`; else none)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: until Ctrl-C)")
    parser.add_argument("--quiet", action="store_true", help="no start-up and statistics lines")
    parser.add_argument("--max-rate", type=float, default=DEFAULT_MAX_RATE_HZ,
                        help=f"at most this many samples per key per wall second (default {DEFAULT_MAX_RATE_HZ:g} Hz; 0: every sample)")
    parser.add_argument("--nice", type=int, default=DEFAULT_NICE,
                        help=f"raise the process's niceness by this much where --idle-priority is off or unavailable "
                        f"(default {DEFAULT_NICE}; 0: unchanged)")
    parser.add_argument("--direct", action="store_true",
                        help="serve the SDK's WebSocket server itself on --port: only the protocol's new name "
                        "(foxglove.sdk.v1), no relay for viewers that offer only foxglove.websocket.v1")
    parser.add_argument("--idle-priority", action=argparse.BooleanOptionalAction, default=True,
                        help="run under Linux's SCHED_IDLE: only on CPU the control processes leave idle (default on)")
    add_connection_arguments(parser)


def register(subparsers) -> None:
    p = subparsers.add_parser("view", help="live Foxglove view of a run (Foxglove WebSocket server)")
    add_arguments(p)
    p.set_defaults(func=run_view)


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m shared.commands.view")
    add_arguments(_parser)
    raise SystemExit(run_view(_parser.parse_args()))
