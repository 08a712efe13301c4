"""sick_lms bridge service: LMS291 over RS-232/422 -> sensor/scan.

Device settings: ``--port`` (serial device), ``--baud`` (38400 or 500000 after the
switch from the power-on 9600), ``--resolution`` (1.0 or 0.5 deg, 180 deg variant);
each also from ``MOBMAN_<NAME>``. A realtime bridge on the runtime's Node: the
serial loop runs in its own thread; nothing blocks the Zenoh side.
"""

from __future__ import annotations

import logging

from services.sick_lms.bridge import LmsBridge, LmsSettings
from shared import keys
from shared.exceptions import SettingsError
from shared.runtime import DeviceBridge, main_for

NAME = "sick_lms"
log = logging.getLogger(f"mobman.{NAME}")


def add_arguments(parser) -> None:
    parser.add_argument("--port", default="/dev/ttyUSB0", help="serial device of the scanner (env MOBMAN_PORT)")
    parser.add_argument("--baud", type=int, default=500000, help="rate after the handshake: 38400 or 500000 (env MOBMAN_BAUD)")
    parser.add_argument("--resolution", type=float, default=1.0, help="angular resolution in deg: 1.0 (181 beams) or 0.5 (361) (env MOBMAN_RESOLUTION)")
    parser.add_argument("--scan-timeout", type=float, default=0.5, help="s without a scan before the scanner counts as lost")
    parser.add_argument("--baud-switch-wait", type=float, default=0.3, help="s to wait after a baud change (250-500 ms)")


def device_settings(args) -> LmsSettings:
    try:
        return LmsSettings(port=args.port, baud=args.baud, resolution=args.resolution,
                           scan_timeout=args.scan_timeout, baud_switch_wait=args.baud_switch_wait)
    except ValueError as exc:
        raise SettingsError(str(exc)) from exc


class SickLms(DeviceBridge):
    """sick_lms bridge: LMS291 telegrams over serial -> sensor/scan."""

    name = NAME
    thread_name = "lms-device"
    add_arguments = staticmethod(add_arguments)

    def __init__(self, settings):
        super().__init__(settings)
        self.lms = device_settings(settings.args)
        self.device = LmsBridge(self.lms, lambda msg: self.publish_reading(keys.SCAN, msg, "scan_rejected"))

    def describe(self) -> str:
        return f"LMS291 on {self.lms.port}, {self.lms.baud} baud, {self.lms.resolution:.1f} deg"


def main(argv: list[str] | None = None) -> int:
    return main_for(SickLms, argv)
