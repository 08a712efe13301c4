"""``mobman hardware check``: talk to every configured device once and print a table.

The first thing to run when the robot is powered on (with the bridges stopped: a bridge holds
its serial and UDP ports). Devices and their settings are the hardware compose file's
variables (``MOBMAN_CAN_INTERFACE``, ``MOBMAN_CAN_CHANNEL``, ``MOBMAN_LMS_PORT``,
``MOBMAN_FRI_BIND``, ``MOBMAN_CAMERA_SOURCE``, ``MOBMAN_PG70_MODULE``, ...), or the options.
``--emulators`` starts the five device emulators and checks those instead (a dry run).
``--only rmp,lms,...`` limits the check. Exit code 0 when every checked device answered, 1
otherwise, 2 for bad options.
"""

from __future__ import annotations

import argparse
import os
import sys

DEVICES = ("rmp", "lms", "fri", "camera", "pg70")


def _env(name: str, default: str) -> str:
    return os.environ.get(name, default)


def run_check(args: argparse.Namespace) -> int:
    from services import bringup as b

    only = [d.strip() for d in args.only.split(",")] if args.only else list(DEVICES)
    unknown = [d for d in only if d not in DEVICES]
    try:
        if unknown:
            raise ValueError(f"--only: unknown device(s) {', '.join(unknown)}; known: {', '.join(DEVICES)}")
        width, height = (int(v) for v in args.camera_size.lower().split("x"))
    except ValueError as exc:
        print(f"mobman hardware check: {exc}", file=sys.stderr)
        return 2
    results: list = []

    def run_all(rmp_ch, lms_port, fri_bind, cam_src, pg70_ch, iface, open_wait) -> None:
        checks = {
            "rmp": lambda: b.check_rmp(iface, rmp_ch, args.can_bitrate, slcan_open_wait=open_wait),
            "lms": lambda: b.check_lms(lms_port, args.lms_baud),
            "fri": lambda: b.check_fri(fri_bind),
            "camera": lambda: b.check_camera(cam_src, (width, height)),
            "pg70": lambda: b.check_pg70(args.pg70_interface or iface, pg70_ch, args.can_bitrate, args.pg70_module,
                                         slcan_open_wait=open_wait),
        }
        for name in only:
            results.append(checks[name]())

    if args.emulators:
        with b.Emulators(b.free_udp_port()) as emu:
            run_all(emu.rmp.path, emu.lms.path, emu.fri_bind, emu.camera.pattern, emu.pg70.path, "slcan", 0.1)
    else:
        run_all(args.can_channel, args.lms_port, args.fri_bind, args.camera_source, args.pg70_channel or args.can_channel,
                args.can_interface, 2.0)
    print(b.format_table(results))
    missing = [r.device for r in results if not r.answered]
    print(f"{len(results) - len(missing)} of {len(results)} devices answered" + (f"; silent: {', '.join(missing)}" if missing else ""))
    return 1 if missing else 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mobman hardware", description="hardware bring-up: check every device once")
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    c = sub.add_parser("check", help="talk to every configured device once; print a table", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("--emulators", action="store_true", help="start the five device emulators and check them")
    c.add_argument("--only", default=None, help=f"comma-separated subset of {','.join(DEVICES)}")
    c.add_argument("--can-interface", default=_env("MOBMAN_CAN_INTERFACE", "socketcan"))
    c.add_argument("--can-channel", default=_env("MOBMAN_CAN_CHANNEL", "can0"))
    c.add_argument("--can-bitrate", type=int, default=int(_env("MOBMAN_CAN_BITRATE", "500000")))
    c.add_argument("--lms-port", default=_env("MOBMAN_LMS_PORT", "/dev/ttyUSB0"))
    c.add_argument("--lms-baud", type=int, default=int(_env("MOBMAN_LMS_BAUD", "500000")))
    c.add_argument("--fri-bind", default=_env("MOBMAN_FRI_BIND", "127.0.0.1:49938"))
    c.add_argument("--camera-source", default=_env("MOBMAN_CAMERA_SOURCE", "0"))
    c.add_argument("--camera-size", default=_env("MOBMAN_CAMERA_SIZE", "320x240"))
    c.add_argument("--pg70-interface", default=_env("MOBMAN_PG70_INTERFACE", "") or None,
                   help="default: the CAN interface (the PG70 shares the RMP's bus)")
    c.add_argument("--pg70-channel", default=_env("MOBMAN_PG70_CHANNEL", "") or None, help="default: the CAN channel")
    c.add_argument("--pg70-module", type=int, default=int(_env("MOBMAN_PG70_MODULE", "12")))
    c.set_defaults(func=run_check)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
