"""``mobman service NAME [options]``: start one process, as ``python -m services.NAME`` does."""

from __future__ import annotations

import importlib
import importlib.util
import runpy
import sys

from shared import processes


def service_names() -> list[str]:
    return sorted(processes.SERVICES)


def run_service(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: mobman service NAME [options]\n\nservices: " + ", ".join(service_names()))
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in processes.SERVICES:
        print(f"mobman service: unknown service {name!r}; known: {', '.join(service_names())}", file=sys.stderr)
        return 2
    return run_module(processes.module_for(name), f"mobman service {name}", rest)


def run_module(module: str, prog: str, argv: list[str]) -> int:
    """Run ``python -m module`` in this process with ``argv``; its exit code."""
    # Fail early with a clear error, without importing the module itself: runpy would then find it
    # in sys.modules and warn ("found in sys.modules ... unpredictable behaviour") on every run.
    if importlib.util.find_spec(module) is None:
        raise ModuleNotFoundError(f"no module named {module!r}", name=module)
    sys.argv = [prog, *argv]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("service", help="start one service (same as python -m services.NAME)", add_help=False)
    p.set_defaults(func=lambda args: run_service(sys.argv[2:]))
