"""Both names of the Foxglove WebSocket protocol v1 on one port: a relay in front of the SDK's server.

The protocol's subprotocol name was ``foxglove.websocket.v1``; the ``foxglove-sdk`` server (0.30 on)
accepts only its new name, ``foxglove.sdk.v1``, for the same protocol, and refuses the handshake of
a viewer that offers only the old one (Lichtblick up to 1.21, older Foxglove Studio, many scripts).
``mobman view`` therefore runs the SDK's server on a loopback port of its own and this relay on the
user's port: it accepts either name, opens one connection to the SDK server per viewer and passes
every frame through unchanged, both ways. The protocol is the same under both names, so nothing is
translated; the SDK keeps its per-client queues and drop policy.
"""

from __future__ import annotations

import asyncio
import threading

from websockets.asyncio.client import connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.typing import Subprotocol

SDK_SUBPROTOCOL = Subprotocol("foxglove.sdk.v1")
SUBPROTOCOLS = (SDK_SUBPROTOCOL, Subprotocol("foxglove.websocket.v1"))  # the new and the old name of protocol v1


class RelayStats:
    def __init__(self) -> None:
        self.clients = 0
        self.upstream_failures = 0  # the SDK server refused or dropped a relayed connection
        self.by_subprotocol: dict[str, int] = {}


class SubprotocolRelay:
    """Serves ``host:port`` and relays each viewer's connection to the SDK server at ``upstream_port``."""

    def __init__(self, host: str, port: int, upstream_port: int) -> None:
        self.host, self.port, self.upstream = host, port, f"ws://127.0.0.1:{upstream_port}"
        self.stats = RelayStats()
        self._loop = asyncio.new_event_loop()
        self._server: Server | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="foxglove-relay", daemon=True)

    def start(self) -> SubprotocolRelay:
        """Bind and serve; raises OSError when the port cannot be bound."""
        self._thread.start()
        self._started.wait(30)
        if self._error is not None:
            raise self._error
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._loop.call_soon_threadsafe(self._server.close)
        self._thread.join(5)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._serve())
        finally:
            self._loop.close()

    async def _serve(self) -> None:
        try:
            # compression off: the frames are protobuf, JPEG and small JSON; deflate would cost CPU for little
            self._server = await serve(self._handle, self.host, self.port, subprotocols=list(SUBPROTOCOLS),
                                       max_size=None, compression=None)
        except OSError as exc:
            self._error = exc
            self._started.set()
            return
        sockets = list(self._server.sockets)
        if sockets:
            self.port = sockets[0].getsockname()[1]  # the port actually bound (0: any free one)
        self._started.set()
        await self._server.wait_closed()

    async def _handle(self, viewer: ServerConnection) -> None:
        self.stats.clients += 1
        name = viewer.subprotocol or "none"
        self.stats.by_subprotocol[name] = self.stats.by_subprotocol.get(name, 0) + 1
        try:
            async with connect(self.upstream, subprotocols=[SDK_SUBPROTOCOL], max_size=None, compression=None,
                               proxy=None) as sdk:
                pumps = [asyncio.create_task(_pump(viewer, sdk)), asyncio.create_task(_pump(sdk, viewer))]
                _done, pending = await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
                for task in pending:
                    task.cancel()
        except (OSError, InvalidHandshake, ConnectionClosed):
            self.stats.upstream_failures += 1


async def _pump(source, sink) -> None:
    """Every frame from source to sink, text as text and binary as binary, until either side closes."""
    try:
        async for frame in source:
            await sink.send(frame)
    except ConnectionClosed:
        pass  # one side left: the other is closed by the caller's context
