"""The Zenoh bus: session settings, typed publish/subscribe under ``mobman/<robot>/``.

Settings are layered once, at the entry point: Zenoh config file → environment
(``MOBMAN_ROBOT``, ``ZENOH_MODE``, ``ZENOH_CONNECT``, ``ZENOH_LISTEN``,
``ZENOH_CONFIG``) → command line. Nothing deeper reads the environment.

Received payloads are decoded and validated (``shared.messages``) in the
subscriber callback, which is cheap and never blocks; invalid payloads are
dropped, counted by reason and logged once per reason per interval. Valid
messages are handed to the user's callback, which must be short too (the
service runtime only stores them).
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import zenoh

from shared import codec, messages
from shared.authority import TOKENS_ALL, UNAUTHORISED, Authority, token_key
from shared.exceptions import DecodeError, MessageError, SettingsError
from shared.transport import Transport, ZenohTransport

log = logging.getLogger("mobman.bus")

DEFAULT_ROBOT = "mm1"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LEASE_MS = 2000  # a killed session's tokens vanish within this (zenoh's default is 10 s)
MODES = ("peer", "client", "router")
# Keys whose publishers block rather than drop under congestion (see Bus.blocking).
BLOCKING_PREFIXES = ("cmd/", "clock", "sensor/", "state/", "coord/", "perception/", "truth/", "telemetry/", "srv/")


def _split(value: str | None) -> list[str]:
    return [v.strip() for v in (value or "").split(",") if v.strip()]


@dataclass
class BusSettings:
    """Everything needed to open a session. ``connect``/``listen`` are zenoh endpoints."""

    robot: str = DEFAULT_ROBOT
    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config_file: str | None = None
    scouting: bool = False  # multicast scouting; off: endpoints are explicit
    adminspace: bool = False

    def __post_init__(self):
        if self.mode not in MODES:
            raise SettingsError(f"zenoh mode {self.mode!r}: expected one of {', '.join(MODES)}")
        if not self.robot or "/" in self.robot or "*" in self.robot:
            raise SettingsError(f"robot name {self.robot!r} must be a single key chunk")

    @classmethod
    def layered(cls, env: Mapping[str, str] | None = None, **overrides) -> "BusSettings":
        """Defaults, then the environment, then explicit overrides (None means not given)."""
        env = os.environ if env is None else env
        values: dict = {}
        if env.get("ZENOH_CONFIG"):
            values["config_file"] = env["ZENOH_CONFIG"]
        if env.get("MOBMAN_ROBOT"):
            values["robot"] = env["MOBMAN_ROBOT"]
        if env.get("ZENOH_MODE"):
            values["mode"] = env["ZENOH_MODE"]
        if env.get("ZENOH_CONNECT"):
            values["connect"] = _split(env["ZENOH_CONNECT"])
        if env.get("ZENOH_LISTEN"):
            values["listen"] = _split(env["ZENOH_LISTEN"])
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)

    def prefix(self) -> str:
        return f"mobman/{self.robot}"

    def zenoh_config(self) -> zenoh.Config:
        conf = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        if not self.config_file:
            conf.insert_json5("scouting/multicast/enabled", json.dumps(self.scouting))
            conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
        if self.adminspace:
            conf.insert_json5("adminspace/enabled", "true")
            conf.insert_json5("adminspace/permissions/read", "true")
        return conf


def add_bus_arguments(parser) -> None:
    """Command-line layer of BusSettings (the top of the stack)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--robot", help="robot name: keys live under mobman/<robot>/ (env MOBMAN_ROBOT)")
    g.add_argument("--mode", choices=MODES, help="zenoh session mode (env ZENOH_MODE, default peer)")
    g.add_argument("--connect", action="append", help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (env ZENOH_CONNECT)")
    g.add_argument("--listen", action="append", help="endpoint to listen on (env ZENOH_LISTEN)")
    g.add_argument("--zenoh-config", help="zenoh json5 config file, the bottom layer (env ZENOH_CONFIG)")


def bus_settings_from_args(args, env: Mapping[str, str] | None = None, **forced) -> BusSettings:
    """Layer the command line over the environment; ``forced`` values win over both."""
    given = {
        "robot": getattr(args, "robot", None),
        "mode": getattr(args, "mode", None),
        "connect": getattr(args, "connect", None),
        "listen": getattr(args, "listen", None),
        "config_file": getattr(args, "zenoh_config", None),
    }
    given.update(forced)
    return BusSettings.layered(env, **given)


class DropCounter:
    """Counts dropped messages by reason and logs each reason at most once per interval."""

    def __init__(self, logger: logging.Logger, interval_s: float = 10.0):
        self.counts: Counter[str] = Counter()
        self._last_log: dict[str, float] = {}
        self._interval = interval_s
        self._log = logger
        self._lock = threading.Lock()

    def drop(self, reason: str, detail: str, key: str) -> None:
        now = time.monotonic()
        with self._lock:
            self.counts[reason] += 1
            last = self._last_log.get(reason)
            should_log = last is None or now - last >= self._interval
            if should_log:
                self._last_log[reason] = now
            total = self.counts[reason]
        if should_log:
            self._log.warning("dropped message key=%s reason=%s detail=%r total=%d", key, reason, detail, total)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)


MessageCallback = Callable[[str, dict], None]


class Bus:
    """A session bound to one robot's key space. Use it as a context manager.

    The transport is Zenoh unless one is given (``shared.transport.MemoryHub``
    for unit tests of the runtime).
    """

    def __init__(self, settings: BusSettings, name: str = "client", transport: Transport | None = None):
        self.settings = settings
        self.name = name
        self.prefix = settings.prefix()
        self.drops = DropCounter(logging.getLogger(f"mobman.{name}"))
        self._transport = transport
        self._seq: Counter[str] = Counter()
        self._pub_lock = threading.Lock()
        self._attachment = name.encode()
        self.zid = ""  # the session's id once open: every published message carries it as ``src``
        self.authority = Authority()
        self.authority.on_holder.append(self._release)

    # -- lifecycle ------------------------------------------------------------
    def open(self) -> "Bus":
        if self._transport is None:
            self._transport = ZenohTransport(self.settings.zenoh_config())
        self._transport.open()
        self.zid = self._transport.zid()
        # who holds which service: every subscriber of a key with a rightful publisher asks (shared/authority.py)
        self._transport.watch_tokens(self.key(TOKENS_ALL), lambda key, alive: self.authority.on_token(self.suffix(key), alive))
        return self

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()

    def __enter__(self) -> "Bus":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        """The Zenoh session (for tools that need raw Zenoh: monitor, record, replay)."""
        if not isinstance(self._transport, ZenohTransport):
            raise RuntimeError("bus is not open on Zenoh")
        return self._transport.session

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def suffix(self, key: str) -> str:
        return key[len(self.prefix) + 1 :] if key.startswith(self.prefix + "/") else key

    # -- publishing -----------------------------------------------------------
    @staticmethod
    def blocking(suffix: str) -> bool:
        """Everything a control loop or the run's timeline is built from blocks rather than
        drops under congestion: a lockstep run must not depend on what a loaded machine
        lost (the timeline's controller weights come from telemetry/). Only health/ drops."""
        return suffix.startswith(BLOCKING_PREFIXES)

    def next_seq(self, suffix: str) -> int:
        with self._pub_lock:
            seq = self._seq[suffix]
            self._seq[suffix] += 1
        return seq

    def publish(self, suffix: str, msg: dict, stamp: float | None = None, tick: int | None = None, check: bool = True) -> dict:
        """Stamp, validate (for schema keys) and publish ``msg`` on ``mobman/<robot>/<suffix>``.

        ``stamp``/``tick`` fill the header unless the message has them. Raises
        MessageError if the message does not match its schema.
        """
        out = dict(msg)
        out.setdefault("stamp", time.time() if stamp is None else stamp)
        out.setdefault("tick", tick)
        out["seq"] = self.next_seq(suffix)
        out["src"] = self.zid
        payload = codec.encode(out)
        if check:
            messages.validate(suffix, codec.decode(payload))
        self.publish_bytes(suffix, payload)
        return out

    def publish_bytes(self, suffix: str, payload: bytes) -> None:
        if self._transport is None:
            raise RuntimeError("bus is not open")
        self._transport.put(self.key(suffix), payload, self.blocking(suffix), self._attachment)

    # -- subscribing ----------------------------------------------------------
    def subscribe(self, suffix: str, callback: MessageCallback, validate: bool = True):
        """Subscribe to one key (or a key expression) under the robot's prefix.

        ``callback(suffix, msg)`` gets only valid, decoded messages; it runs on a
        transport thread and must be short.
        """

        def on_payload(key: str, payload: bytes) -> None:
            key_suffix = self.suffix(key)
            try:
                if len(payload) > messages.MAX_PAYLOAD_BYTES:
                    raise MessageError("too_large", f"{len(payload)} bytes")
                msg = codec.decode(payload)
                if validate:
                    msg = messages.validate(key_suffix, msg)
            except (DecodeError, MessageError) as exc:
                self.drops.drop(exc.reason, str(exc), key_suffix)
                return
            self._judge(key_suffix, msg, callback)

        if self._transport is None:
            raise RuntimeError("bus is not open")
        return self._transport.subscribe(self.key(suffix), on_payload)

    # -- authority (shared/authority.py) ---------------------------------------------------------------
    def _judge(self, suffix: str, msg, callback: MessageCallback) -> None:
        """Deliver ``msg`` if its session may publish ``suffix``; a newcomer's waits for its token."""
        src = msg.get("src") if isinstance(msg, dict) else None
        now = time.monotonic()
        self._judge_expired(now)
        if self.authority.allowed(suffix, src):
            self._deliver(suffix, msg, callback)
        elif not (self.authority.unknown(src) and self.authority.defer(src, (suffix, msg, callback), now)):
            self._unauthorised(suffix, src)

    def _release(self, zid: str) -> None:
        """A session's token arrived: judge the messages it sent before (liveliness thread; store-only callbacks)."""
        ready, expired = self.authority.take_pending(time.monotonic(), zid)
        for suffix, msg, callback in ready:
            if self.authority.allowed(suffix, zid):
                self._deliver(suffix, msg, callback)
            else:
                self._unauthorised(suffix, zid)
        for suffix, msg, _ in expired:
            self._unauthorised(suffix, msg.get("src"))

    def _judge_expired(self, now: float) -> None:
        for suffix, msg, _ in self.authority.take_pending(now)[1]:
            self._unauthorised(suffix, msg.get("src"))

    def _unauthorised(self, suffix: str, src) -> None:
        self.authority.count(suffix)
        self.drops.drop(UNAUTHORISED, f"src {src!r}", suffix)

    def _deliver(self, suffix: str, msg, callback: MessageCallback) -> None:
        try:
            callback(suffix, msg)
        except Exception:  # a bug in a callback must not kill the transport's thread
            log.exception("subscriber callback failed for %s", suffix)
            self.drops.drop("callback_error", "see log", suffix)

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None]):
        """Subscribe to any key expression (not prefixed), with undecoded Zenoh samples."""
        if not isinstance(self._transport, ZenohTransport):
            raise RuntimeError("bus is not open on Zenoh")
        return self._transport.subscribe_samples(key_expr, callback)

    # -- liveliness -----------------------------------------------------------
    def declare_token(self, suffix: str):
        if self._transport is None:
            raise RuntimeError("bus is not open")
        return self._transport.declare_token(self.key(suffix))

    def declare_authority(self, service: str):
        """Declare that this session holds ``service``: ``alive/<service>/<zid>`` (shared/authority.py)."""
        return self.declare_token(token_key(service, self.zid))

    def watch_liveliness(self, suffix_expr: str, on_change: Callable[[str, bool], None]):
        """Call ``on_change(suffix, alive)`` for every token matching, including those already present."""
        if self._transport is None:
            raise RuntimeError("bus is not open")
        return self._transport.watch_tokens(self.key(suffix_expr), lambda key, alive: on_change(self.suffix(key), alive))

    # -- queries --------------------------------------------------------------
    def declare_queryable(self, suffix: str, handler: Callable[[dict, str], dict]):
        """Answer queries on ``mobman/<robot>/<suffix>``: ``handler(request, who) -> reply`` (msgpack maps;
        an empty query payload is ``{}``, ``who`` the querier's name). The handler runs on a transport
        thread and must be short; a request that does not decode, or a handler that raises, answers
        ``{"ok": false, "error": ...}``."""

        def on_query(payload: bytes, who: bytes) -> bytes:
            try:
                request = codec.decode(payload) if payload else {}
                if not isinstance(request, dict):
                    raise DecodeError(f"request is a {type(request).__name__}, expected a map")
            except DecodeError as exc:
                self.drops.drop("bad_request", str(exc), suffix)
                return codec.encode({"ok": False, "error": f"undecodable request: {exc}"})
            try:
                reply = handler(request, who.decode(errors="replace"))
            except Exception as exc:  # a bug in a handler must not kill the transport's thread
                log.exception("queryable handler failed for %s", suffix)
                reply = {"ok": False, "error": f"internal error: {exc}"}
            return codec.encode(reply)

        if self._transport is None:
            raise RuntimeError("bus is not open")
        return self._transport.declare_queryable(self.key(suffix), on_query)

    def query(self, suffix: str, request: dict | None = None, timeout: float = 5.0) -> list[dict]:
        """Ask the queryables of ``mobman/<robot>/<suffix>`` (a key expression); their decoded replies."""
        if self._transport is None:
            raise RuntimeError("bus is not open")
        payload = codec.encode(request) if request else b""
        out = []
        for raw in self._transport.query(self.key(suffix), payload, timeout, self._attachment):
            try:
                out.append(codec.decode(raw))
            except DecodeError as exc:
                self.drops.drop("bad_reply", str(exc), suffix)
        return out
