"""Transports under the Bus: Zenoh for the product, an in-memory hub for fast runtime tests.

A transport moves payloads (bytes) between full key names and keeps liveliness
tokens; the Bus above it adds the robot prefix, the message header, encoding,
validation and drop counting. Both transports deliver on their own terms:
Zenoh on its threads, the memory hub synchronously on the publisher's thread,
so callbacks must be short either way (the runtime's only store and notify).

Key expressions follow Zenoh: ``*`` matches one chunk, ``**`` any number.
"""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from typing import Protocol

import zenoh

PayloadCallback = Callable[[str, bytes], None]
TokenCallback = Callable[[str, bool], None]
# A queryable's handler: the query's payload (b"" for none) and the querier's attachment -> the reply's payload.
QueryHandler = Callable[[bytes, bytes], bytes]


class Transport(Protocol):
    """What the Bus needs of a transport."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def put(self, key: str, payload: bytes, blocking: bool, attachment: bytes) -> None: ...

    def subscribe(self, key_expr: str, callback: PayloadCallback) -> object: ...

    def declare_token(self, key: str) -> object: ...

    def watch_tokens(self, key_expr: str, callback: TokenCallback) -> object: ...

    def declare_queryable(self, key: str, handler: QueryHandler) -> object: ...

    def query(self, key_expr: str, payload: bytes, timeout: float, attachment: bytes) -> list[bytes]: ...
    def zid(self) -> str: ...


def key_matches(key_expr: str, key: str) -> bool:
    """Zenoh key-expression matching of a concrete key: ``*`` one chunk, ``**`` zero or more."""
    return _match(key_expr.split("/"), key.split("/"))


def _match(expr: list[str], chunks: list[str]) -> bool:
    if not expr:
        return not chunks
    head, rest = expr[0], expr[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    if not chunks:
        return False
    return (head == "*" or head == chunks[0]) and _match(rest, chunks[1:])


# --- Zenoh --------------------------------------------------------------------------------
class ZenohTransport:
    """A Zenoh session: one publisher per key (BLOCK or DROP congestion control), express."""

    def __init__(self, config: zenoh.Config):
        self._config = config
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._entities: list = []

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("bus is not open")
        return self._session

    def open(self) -> None:
        self._session = zenoh.open(self._config)

    def zid(self) -> str:
        """The session's Zenoh id (hex): what the authority tokens and the ``src`` header name."""
        return str(self.session.zid())

    def close(self) -> None:
        if self._session is None:
            return
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass  # already gone with its session
        self._entities.clear()
        self._publishers.clear()
        session, self._session = self._session, None
        session.close()

    def put(self, key: str, payload: bytes, blocking: bool, attachment: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                encoding=zenoh.Encoding.APPLICATION_MSGPACK if hasattr(zenoh.Encoding, "APPLICATION_MSGPACK") else None,
                congestion_control=zenoh.CongestionControl.BLOCK if blocking else zenoh.CongestionControl.DROP,
                express=True,
            )
            self._publishers[key] = pub
            self._entities.append(pub)
        pub.put(payload, attachment=attachment)

    def subscribe(self, key_expr: str, callback: PayloadCallback):
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        return self.subscribe_samples(key_expr, on_sample)

    def subscribe_samples(self, key_expr: str, callback: Callable[[zenoh.Sample], None]):
        sub = self.session.declare_subscriber(key_expr, callback)
        self._entities.append(sub)
        return sub

    def declare_token(self, key: str):
        token = self.session.liveliness().declare_token(key)
        self._entities.append(token)
        return token

    def watch_tokens(self, key_expr: str, callback: TokenCallback):
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        self._entities.append(sub)
        return sub

    def declare_queryable(self, key: str, handler: QueryHandler):
        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            who = query.attachment.to_bytes() if query.attachment is not None else b""
            # on its own key, not the query's expression: replies to srv/*/params must stay apart
            query.reply(key, handler(payload, who))

        queryable = self.session.declare_queryable(key, on_query)
        self._entities.append(queryable)
        return queryable

    def query(self, key_expr: str, payload: bytes, timeout: float, attachment: bytes) -> list[bytes]:
        out = []
        # ALL: a key expression (srv/*/params) asks every matching queryable, not the best one
        replies = self.session.get(key_expr, payload=payload, timeout=timeout, attachment=attachment,
                                   target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.ConsolidationMode.NONE)
        for reply in replies:
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out


# --- in memory ------------------------------------------------------------------------------
class MemoryHub:
    """An in-process bus shared by MemoryTransports: no network, synchronous delivery.

    For unit tests of the runtime (lockstep, staleness, liveliness) without
    Zenoh; the integration tests keep running the services over real Zenoh.
    """

    def __init__(self):
        self._lock = threading.RLock()
        self._subscribers: list[tuple[str, PayloadCallback]] = []
        self._token_watchers: list[tuple[str, TokenCallback]] = []
        self._tokens: dict[str, int] = {}
        self._queryables: list[tuple[str, QueryHandler]] = []

    def add_queryable(self, key: str, handler: QueryHandler):
        entry = (key, handler)
        with self._lock:
            self._queryables.append(entry)
        return entry

    def remove_queryable(self, entry) -> None:
        with self._lock:
            if entry in self._queryables:
                self._queryables.remove(entry)

    def query(self, key_expr: str, payload: bytes, attachment: bytes) -> list[bytes]:
        with self._lock:
            targets = [h for key, h in self._queryables if key_matches(key_expr, key)]
        return [h(payload, attachment) for h in targets]

    def transport(self) -> "MemoryTransport":
        return MemoryTransport(self)

    def deliver(self, key: str, payload: bytes) -> None:
        with self._lock:
            targets = [cb for expr, cb in self._subscribers if key_matches(expr, key)]
        for cb in targets:
            cb(key, payload)

    def add_subscriber(self, key_expr: str, callback: PayloadCallback) -> tuple[str, PayloadCallback]:
        entry = (key_expr, callback)
        with self._lock:
            self._subscribers.append(entry)
        return entry

    def remove_subscriber(self, entry) -> None:
        with self._lock:
            if entry in self._subscribers:
                self._subscribers.remove(entry)

    def set_token(self, key: str, present: bool) -> None:
        with self._lock:
            count = self._tokens.get(key, 0) + (1 if present else -1)
            if count > 0:
                self._tokens[key] = count
            else:
                self._tokens.pop(key, None)
            changed = (present and count == 1) or (not present and count == 0)
            watchers = [cb for expr, cb in self._token_watchers if key_matches(expr, key)] if changed else []
        for cb in watchers:
            cb(key, present)

    def add_token_watcher(self, key_expr: str, callback: TokenCallback):
        entry = (key_expr, callback)
        with self._lock:
            self._token_watchers.append(entry)
            present = [k for k in self._tokens if key_matches(key_expr, k)]
        for k in present:  # history: the tokens already there
            callback(k, True)
        return entry

    def remove_token_watcher(self, entry) -> None:
        with self._lock:
            if entry in self._token_watchers:
                self._token_watchers.remove(entry)


class MemoryTransport:
    """One session on a MemoryHub; closing it withdraws its tokens as a dying session's would vanish."""

    def __init__(self, hub: MemoryHub):
        self.hub = hub
        self._subs: list = []
        self._watchers: list = []
        self._tokens: list[str] = []
        self._queryables: list = []
        self._open = False
        self._zid = uuid.uuid4().hex  # a session id, as Zenoh's

    def zid(self) -> str:
        return self._zid

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        if not self._open:
            return
        self._open = False
        for entry in self._subs:
            self.hub.remove_subscriber(entry)
        for entry in self._watchers:
            self.hub.remove_token_watcher(entry)
        for key in self._tokens:
            self.hub.set_token(key, False)
        for entry in self._queryables:
            self.hub.remove_queryable(entry)
        self._queryables.clear()
        self._subs.clear()
        self._watchers.clear()
        self._tokens.clear()

    def _check_open(self) -> None:
        if not self._open:
            raise RuntimeError("bus is not open")

    def put(self, key: str, payload: bytes, blocking: bool, attachment: bytes) -> None:
        self._check_open()
        self.hub.deliver(key, payload)

    def subscribe(self, key_expr: str, callback: PayloadCallback):
        self._check_open()
        entry = self.hub.add_subscriber(key_expr, callback)
        self._subs.append(entry)
        return entry

    def declare_token(self, key: str):
        self._check_open()
        self._tokens.append(key)
        self.hub.set_token(key, True)
        return key

    def watch_tokens(self, key_expr: str, callback: TokenCallback):
        self._check_open()
        entry = self.hub.add_token_watcher(key_expr, callback)
        self._watchers.append(entry)
        return entry

    def declare_queryable(self, key: str, handler: QueryHandler):
        self._check_open()
        entry = self.hub.add_queryable(key, handler)
        self._queryables.append(entry)
        return entry

    def query(self, key_expr: str, payload: bytes, timeout: float, attachment: bytes) -> list[bytes]:
        self._check_open()
        return self.hub.query(key_expr, payload, attachment)
