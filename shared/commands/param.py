"""``mobman param list|get|set|dump``: a running service's parameters over ``srv/<service>/params``.

* ``list [SERVICE]``: every parameter with its value, default, unit, range and description (all services without SERVICE).
* ``get SERVICE NAME``: one parameter.
* ``set SERVICE NAME=VALUE… [--at-tick N]``: one change of one or several parameters, applied together at
  a tick boundary (lockstep: at tick N, or the next tick); refused whole, with the reason, if any value is.
* ``dump SERVICE``: the current values as a parameter file (``mobman run --params FILE`` reads it).

Exit 0 done, 1 no service answered, 2 bad input or a refused change (one line on stderr).
"""

from __future__ import annotations

import argparse
import os
import sys

import zenoh

from shared import processes
from shared.bus import Bus
from shared.commands.monitor import add_connection_arguments, connection_settings
from shared.exceptions import SettingsError
from shared.param_client import ServiceQueryError, dump_toml, get_param, list_params, set_params
from shared.params import format_value, parse_value

PROG = "mobman param"


def who() -> str:
    return f"cli:{os.environ.get('USER') or os.environ.get('LOGNAME') or 'unknown'}"


def parse_assignments(items: list[str]) -> dict:
    """``NAME=VALUE`` words as a map. Raises SettingsError."""
    values = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name or not text:
            raise SettingsError(f"{item!r}: expected NAME=VALUE")
        if name in values:
            raise SettingsError(f"{name} given twice")
        values[name] = parse_value(text)
    return values


def format_list(reply: dict) -> str:
    rows = [("name", "value", "default", "unit", "range", "description")]
    for p in reply["params"]:
        rng = "-" if p["type"] == "bool" else f"{format_value(p['min'])} .. {format_value(p['max'])}"
        rows.append((p["name"], format_value(p["value"]), format_value(p["default"]), p["unit"],
                     rng + (" (hard)" if p.get("safety") else ""), p["description"]))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = [f"{reply['service']} (tick {reply.get('tick')}): {len(reply['params'])} parameters"]
    lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5] for r in rows]
    return "\n".join(lines)


def _check_service(name: str) -> None:
    if name not in processes.SERVICES:
        raise SettingsError(f"unknown service {name!r}; known: {', '.join(processes.SERVICES)}")


def run_param(args: argparse.Namespace) -> int:
    try:
        settings = connection_settings(args)
        if getattr(args, "service", None):
            _check_service(args.service)
        values = parse_assignments(args.assignments) if args.action == "set" else {}
        if args.action == "set" and args.at_tick is not None and args.at_tick < 0:
            raise SettingsError(f"--at-tick {args.at_tick}: expected >= 0")
    except SettingsError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    try:
        with Bus(settings, name="mobman-param") as bus:
            if args.action == "list":
                print("\n\n".join(format_list(r) for r in list_params(bus, args.service, args.timeout)))
            elif args.action == "get":
                p = get_param(bus, args.service, args.name, args.timeout)
                print(f"{p['name']} = {format_value(p['value'])} {p['unit']} (default {format_value(p['default'])}); "
                      f"{p['description']}")
            elif args.action == "set":
                reply = set_params(bus, args.service, values, args.at_tick, who(), args.timeout)
                at = reply.get("applies_at_tick")
                print(f"{args.service}: accepted {', '.join(f'{n}={format_value(v)}' for n, v in reply['accepted'].items())}; "
                      f"applies at tick {'the first tick' if at is None else at}")
            else:  # dump
                sys.stdout.write(dump_toml(list_params(bus, args.service, args.timeout)[0]))
    except ServiceQueryError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1 if exc.reason == "no_reply" else 2
    except zenoh.ZError as exc:
        print(f"{PROG}: cannot reach the robot: {str(exc).split(' at ')[0]}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # `mobman param list | head`
        return 0
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    ls = sub.add_parser("list", help="every parameter of a service (or of all)")
    ls.add_argument("service", nargs="?", help="service name (default: every service that answers)")
    get = sub.add_parser("get", help="one parameter")
    get.add_argument("service")
    get.add_argument("name")
    st = sub.add_parser("set", help="set one or several parameters at once (at a tick boundary)")
    st.add_argument("service")
    st.add_argument("assignments", nargs="+", metavar="NAME=VALUE")
    st.add_argument("--at-tick", type=int, default=None, help="lockstep: apply at this tick (default: the next tick)")
    dump = sub.add_parser("dump", help="the current values as a parameter file (for mobman run --params)")
    dump.add_argument("service")
    for q in (ls, get, st, dump):
        q.add_argument("--timeout", type=float, default=5.0, help="s to wait for the answer (default 5)")
        add_connection_arguments(q)


def register(subparsers) -> None:
    p = subparsers.add_parser("param", help="list, get, set or dump a running service's parameters")
    add_arguments(p)
    p.set_defaults(func=run_param)
