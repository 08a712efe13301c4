"""``mobman router``: a Zenoh router (a Python session in router mode, admin space on)."""

from __future__ import annotations

import argparse
import sys

from shared.bus import DEFAULT_ENDPOINT, bus_settings_from_args
from shared.exceptions import SettingsError
from shared.runtime import Node, Settings, setup_logging


def run_router(args: argparse.Namespace) -> int:
    try:
        bus = bus_settings_from_args(args, mode="router", adminspace=True)
        if not bus.listen:
            bus.listen = [DEFAULT_ENDPOINT]
        settings = Settings(name="router", bus=bus, time_mode="realtime", args=args)
    except SettingsError as exc:
        print(f"mobman router: {exc}", file=sys.stderr)
        return 2
    setup_logging("router", args.log_level or "info")
    with Node(settings) as node:
        node.log.info("router listening on %s", ", ".join(bus.listen))
        print(f"mobman router listening on {', '.join(bus.listen)}", flush=True)
        node.stopping.wait()
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", action="append", help=f"endpoint to listen on (default {DEFAULT_ENDPOINT}; env ZENOH_LISTEN)")
    parser.add_argument("--connect", action="append", help="another router to connect to")
    parser.add_argument("--robot", help="robot name for the router's own liveliness token (env MOBMAN_ROBOT)")
    parser.add_argument("--zenoh-config", help="zenoh json5 config file, the bottom layer (env ZENOH_CONFIG)")
    parser.add_argument("--log-level", default=None)


def register(subparsers) -> None:
    p = subparsers.add_parser("router", help="run a Zenoh router for the robot's key space")
    add_arguments(p)
    p.set_defaults(func=run_router)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m shared.commands.router")
    add_arguments(parser)
    raise SystemExit(run_router(parser.parse_args()))
