"""A minimal Foxglove WebSocket (v1) client for the tests and the benchmark, on the `websockets` package.

Protocol: the Foxglove WebSocket protocol v1. Its subprotocol name was
``foxglove.websocket.v1``; the foxglove-sdk server (0.30) accepts only the new name of the
same protocol, ``foxglove.sdk.v1``, and answers HTTP 400 "Missing expected
sec-websocket-protocol header" to a client that offers only the old one; ``mobman view``'s
relay (shared/foxglove_relay.py) accepts both. The client offers both by default, as Foxglove
does (``subprotocols`` to offer one only), and records which one the server chose. The server sends JSON text frames ``serverInfo`` and
``advertise`` (channels with id, topic, encoding, schemaName, schema, schemaEncoding);
the client sends ``subscribe`` with its own subscription ids; data comes as binary
frames: opcode 0x01, uint32 subscription id, uint64 log time [ns], payload (all little-endian).
"""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field

import websockets
import websockets.exceptions

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")  # the old and the new name of protocol v1
MESSAGE_DATA = 0x01
# no server behind the port yet: refused, or accepted and closed before any HTTP answer
NOT_LISTENING_YET = (ConnectionRefusedError, ConnectionResetError, websockets.exceptions.InvalidMessage)


@dataclass
class Received:
    """Everything a session saw: server info, advertised channels by topic, messages by topic."""

    subprotocol: str | None = None  # what the server chose of SUBPROTOCOLS
    server_info: dict | None = None
    channels: dict[str, dict] = field(default_factory=dict)  # topic -> advertised channel
    messages: dict[str, list[tuple[float, int, bytes]]] = field(default_factory=dict)  # topic -> (arrival, log ns, payload)
    subscribed_at: float | None = None
    ended_at: float | None = None
    text_ops: list[str] = field(default_factory=list)

    def rate(self, topic: str) -> float:
        """Messages per second on ``topic`` between the first and the last arrival."""
        arrivals = [a for a, _, _ in self.messages.get(topic, [])]
        if len(arrivals) < 2 or arrivals[-1] <= arrivals[0]:
            return 0.0
        return (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])


async def _session(url: str, subscribe: tuple[str, ...], duration: float, wait_channels: tuple[str, ...], timeout: float,
                   on_subscribed=None, subprotocols: tuple[str, ...] = SUBPROTOCOLS) -> Received:
    got = Received()
    subs: dict[int, str] = {}
    # proxy=None: never route a loopback test through an HTTP proxy from the environment
    async with websockets.connect(url, subprotocols=list(subprotocols), max_size=None, open_timeout=timeout, proxy=None) as ws:
        got.subprotocol = ws.subprotocol
        deadline = time.monotonic() + timeout
        end: float | None = None
        while True:
            now = time.monotonic()
            if end is None and now > deadline:
                missing = [t for t in wait_channels if t not in got.channels]
                raise TimeoutError(f"no advertise of {missing} after {timeout} s (have {sorted(got.channels)})")
            if end is not None and now >= end:
                break
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            except websockets.exceptions.ConnectionClosedOK:
                if end is None:
                    raise  # closed before the channels came: a failure
                break  # the run ended (the viewer stops with it) while we watched: the session is over
            if isinstance(frame, str):
                msg = json.loads(frame)
                got.text_ops.append(msg.get("op", ""))
                if msg.get("op") == "serverInfo":
                    got.server_info = msg
                elif msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        got.channels[ch["topic"]] = ch
                if end is None and got.server_info and all(t in got.channels for t in wait_channels):
                    wanted = [{"id": i, "channelId": got.channels[t]["id"]} for i, t in enumerate(subscribe, start=1)]
                    subs = {w["id"]: t for w, t in zip(wanted, subscribe)}
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
                    got.subscribed_at = time.monotonic()
                    end = got.subscribed_at + duration
                    if on_subscribed is not None:
                        on_subscribed()
            else:
                if frame[0] != MESSAGE_DATA:
                    continue
                sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
                topic = subs.get(sub_id)
                if topic is not None:
                    got.messages.setdefault(topic, []).append((time.monotonic(), log_ns, bytes(frame[13:])))
        got.ended_at = time.monotonic()
    return got


def watch(port: int, subscribe: tuple[str, ...], duration: float, wait_channels: tuple[str, ...] = (), timeout: float = 60.0,
          on_subscribed=None, subprotocols: tuple[str, ...] = SUBPROTOCOLS) -> Received:
    """Connect to ws://127.0.0.1:port, wait for serverInfo and the advertise of ``wait_channels`` and
    ``subscribe``, subscribe to ``subscribe`` and collect their messages for ``duration`` seconds
    (``on_subscribed()`` is called once, right after the subscribe is sent)."""
    url = f"ws://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while True:
        try:
            return asyncio.run(_session(url, subscribe, duration, tuple(wait_channels) + tuple(subscribe), timeout,
                                        on_subscribed, subprotocols))
        except NOT_LISTENING_YET:
            # As Foxglove does, try again while the server is not up: a port Docker publishes
            # accepts the connection and closes it without an answer until the container listens.
            # A server that answers and refuses (an HTTP status) is not retried.
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)
