"""The ``mobman`` command line: one subcommand per module in ``shared/commands``."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import shared.commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mobman", description="Mobile manipulator control with the dynamical systems approach.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(shared.commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"shared.commands.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(subparsers)
    for name, (_module, help_text) in DEVICE_COMMANDS.items():
        subparsers.add_parser(name, help=help_text, add_help=False)
    return parser


# Commands that live above shared/ (they drive the devices' codecs): the CLI runs their module
# by name with the rest of the line, as `mobman service NAME` runs a process; shared/ imports no service.
DEVICE_COMMANDS = {
    "hardware": ("services.hardware_check", "hardware bring-up: check every device once (mobman hardware check)"),
    "calibrate": ("services.camera.calibrate", "calibrate a device (mobman calibrate camera: OpenCV chessboard)"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # `mobman service NAME ...` hands the rest of the line to the service's own parser.
    if argv[:1] == ["service"]:
        from shared.commands.service import run_service

        return run_service(argv[1:])
    if argv[:1] and argv[0] in DEVICE_COMMANDS:
        from shared.commands.service import run_module

        return run_module(DEVICE_COMMANDS[argv[0]][0], f"mobman {argv[0]}", argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
