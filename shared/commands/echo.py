"""``mobman echo KEY``: print each message on KEY as one JSON line, arrays shortened unless ``--full``.

Each line is ``{"key": ..., "from": <publisher name or null>, "size": <bytes>, "msg": {...}}``;
a payload that is not a msgpack map gives ``{"key": ..., "error": ..., "size": ...}``
instead (counted, never fatal). Bytes fields print as ``"<N bytes>"`` (base64
with ``--full``). The callback only queues; decoding and printing run on the
main thread.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import queue
import sys
import time

import zenoh

from shared import codec
from shared.commands.monitor import (
    add_connection_arguments,
    attachment_name,
    connection_settings,
    resolve_keyexpr,
)
from shared.exceptions import DecodeError, SettingsError

SHORT_LIST = 16  # longer lists are shortened to their first and last few; a 4x4 pose still prints whole
KEEP_EACH_END = 3


def shorten(value, full: bool = False):
    """A JSON-able copy of a decoded message: long lists cut, bytes summarised, NaN/inf as strings."""
    if isinstance(value, dict):
        return {str(k): shorten(v, full) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = [shorten(v, full) for v in value]
        if not full and len(items) > SHORT_LIST:
            hidden = len(items) - 2 * KEEP_EACH_END
            return items[:KEEP_EACH_END] + [f"...{hidden} more..."] + items[-KEEP_EACH_END:]
        return items
    if isinstance(value, (bytes, bytearray)):
        return base64.b64encode(value).decode("ascii") if full else f"<{len(value)} bytes>"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # JSON has no NaN/inf
    return value


def echo_line(key: str, payload: bytes, attachment: bytes | None, full: bool = False) -> tuple[str, bool]:
    """The JSON line for one sample, and whether it decoded."""
    head = {"key": key, "from": attachment_name(attachment), "size": len(payload)}
    try:
        msg = codec.decode(payload)
    except DecodeError as exc:
        return json.dumps({**head, "error": str(exc)}), False
    return json.dumps({**head, "msg": shorten(msg, full)}), True


def run_echo(args: argparse.Namespace) -> int:
    try:
        settings = connection_settings(args)
        keyexpr = resolve_keyexpr(args.key, settings.robot)
    except SettingsError as exc:
        print(f"mobman echo: {exc}", file=sys.stderr)
        return 2
    pending: queue.SimpleQueue = queue.SimpleQueue()

    def on_sample(sample: zenoh.Sample) -> None:
        att = sample.attachment
        pending.put((str(sample.key_expr), sample.payload.to_bytes(), att.to_bytes() if att is not None else None))

    printed = undecodable = 0
    deadline = time.monotonic() + args.timeout if args.timeout else math.inf
    try:
        session = zenoh.open(settings.zenoh_config())
    except zenoh.ZError as exc:
        print(f"mobman echo: cannot open a zenoh session: {exc}", file=sys.stderr)
        return 2
    with session:
        session.declare_subscriber(keyexpr, on_sample)
        try:
            while (args.count is None or printed < args.count) and time.monotonic() < deadline:
                try:
                    key, payload, att = pending.get(timeout=min(0.2, max(deadline - time.monotonic(), 0.001)))
                except queue.Empty:
                    continue
                line, ok = echo_line(key, payload, att, args.full)
                undecodable += not ok
                print(line, flush=True)
                printed += 1
        except KeyboardInterrupt:
            pass
        except BrokenPipeError:  # `mobman echo ... | head`
            return 0
    if undecodable:
        print(f"mobman echo: {undecodable} undecodable payloads", file=sys.stderr)
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("key", help="key or key expression, e.g. sensor/odom (under mobman/<robot>/) or mobman/*/state/pose")
    parser.add_argument("--full", action="store_true", help="print arrays in full and bytes as base64")
    parser.add_argument("--count", "-n", type=int, default=None, help="exit after this many messages")
    parser.add_argument("--timeout", type=float, default=None, help="exit after this many seconds")
    add_connection_arguments(parser)


def register(subparsers) -> None:
    p = subparsers.add_parser("echo", help="print the messages on a key as JSON lines")
    add_arguments(p)
    p.set_defaults(func=run_echo)


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m shared.commands.echo")
    add_arguments(_parser)
    raise SystemExit(run_echo(_parser.parse_args()))
