"""``mobman state SERVICE [--watch]``: a running service's state over ``srv/<service>/state``.

Once: the state as one JSON object. ``--watch``: asks every ``--period`` s and prints a JSON line each
time the state changed; a state with ``phase_changes`` (the coordinator's) prints each new phase change
as one line instead, so none is missed between two asks. It ends when the service stops answering
(after it had answered), on ``--timeout`` or Ctrl-C. Exit 0, 1 no answer, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import zenoh

from shared.bus import Bus
from shared.commands.echo import shorten
from shared.commands.monitor import add_connection_arguments, connection_settings
from shared.commands.param import _check_service
from shared.exceptions import SettingsError
from shared.param_client import ServiceQueryError, state

PROG = "mobman state"


def phase_line(change: dict) -> str:
    return (f"phase {change['old']} -> {change['new']}  t={change['t']:.2f}s task={change['task']} "
            f"({change['pick']}): {change['reason']}")


def watch(bus, service: str, period: float, timeout: float | None, as_json: bool) -> int:
    seen_seq, last, answered = 0, None, False
    deadline = time.monotonic() + timeout if timeout else None
    while deadline is None or time.monotonic() < deadline:
        try:
            reply = state(bus, service, timeout=2.0)
        except ServiceQueryError:
            if answered:
                print(f"{PROG}: {service} stopped answering", file=sys.stderr)
                return 0
            time.sleep(period)
            continue
        answered = True
        body = reply["state"]
        changes = body.get("phase_changes")
        if changes is not None and not as_json:
            for change in changes:
                if change["seq"] > seen_seq:
                    print(phase_line(change), flush=True)
                    seen_seq = change["seq"]
        elif body != last:
            print(json.dumps({"tick": reply.get("tick"), "state": shorten(body)}), flush=True)
            last = body
        time.sleep(period)
    return 0


def run_state(args: argparse.Namespace) -> int:
    try:
        settings = connection_settings(args)
        _check_service(args.service)
        if not args.period > 0:
            raise SettingsError(f"--period {args.period}: expected > 0")
    except SettingsError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    try:
        bus = Bus(settings, name="mobman-state").open()
    except zenoh.ZError as exc:
        print(f"{PROG}: cannot reach the robot: {str(exc).split(' at ')[0]}", file=sys.stderr)
        return 1
    with bus:
        if args.watch:
            try:
                return watch(bus, args.service, args.period, args.timeout, args.json)
            except (KeyboardInterrupt, BrokenPipeError):
                return 0
        try:
            reply = state(bus, args.service, timeout=args.timeout or 5.0)
        except ServiceQueryError as exc:
            print(f"{PROG}: {exc}", file=sys.stderr)
            return 1
        try:
            print(json.dumps({"service": args.service, "tick": reply.get("tick"), "state": shorten(reply["state"])}, indent=1))
        except BrokenPipeError:  # `mobman state X | head`
            pass
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("service", help="service name, e.g. coordinator")
    p.add_argument("--watch", action="store_true", help="keep asking; print every change (the coordinator: every phase change)")
    p.add_argument("--period", type=float, default=0.1, help="--watch: s between asks (default 0.1)")
    p.add_argument("--timeout", type=float, default=None, help="once: s to wait for the answer (default 5); --watch: stop after this")
    p.add_argument("--json", action="store_true", help="--watch: JSON lines of the whole state, also for the coordinator")
    add_connection_arguments(p)


def register(subparsers) -> None:
    p = subparsers.add_parser("state", help="a running service's state (platform, filter, phase, arm, ...)")
    add_arguments(p)
    p.set_defaults(func=run_state)
