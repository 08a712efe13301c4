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
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # `mobman service NAME ...` hands the rest of the line to the service's own parser.
    if argv[:1] == ["service"]:
        from shared.commands.service import run_service

        return run_service(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
