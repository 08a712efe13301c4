"""A stand-in platform_control for fault tests: ``python -m tests.sim.commander_process SPEED``.

Its own process and session (so a test can SIGKILL or SIGSTOP it); holds platform_control's
tokens and publishes cmd/wheels for SPEED m/s straight ahead at 20 Hz (realtime, no tick).
"""

from __future__ import annotations

import math
import sys
import time

from shared import keys, processes, robot
from shared.bus import Bus, BusSettings


def main() -> None:
    u = float(sys.argv[1]) / (math.pi * robot.WHEEL_DIAMETER)
    with Bus(BusSettings.layered(), name=processes.PLATFORM_CONTROL) as bus:
        bus.declare_authority(processes.PLATFORM_CONTROL)
        bus.declare_token(keys.alive(processes.PLATFORM_CONTROL))
        while True:
            bus.publish(keys.CMD_WHEELS, {"u_left": u, "u_right": u}, tick=None)
            time.sleep(0.05)


if __name__ == "__main__":
    main()
