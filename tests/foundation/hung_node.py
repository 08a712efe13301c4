"""A Node whose work ignores ``stopping``, as a hung stop would: for the forced-exit test."""

import sys
import time

from shared import runtime
from shared.bus import BusSettings

runtime.STOP_GRACE_S = float(sys.argv[1])  # the test's short grace period

if __name__ == "__main__":
    settings = runtime.Settings(name="hung", bus=BusSettings.layered(), time_mode="lockstep")
    with runtime.Node(settings):
        print("entered", flush=True)
        while True:  # never looks at node.stopping
            time.sleep(0.1)
