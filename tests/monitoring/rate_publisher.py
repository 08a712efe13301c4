"""A publisher at known rates, run by the real runtime's Node (liveliness token, health at 1 Hz).

``python -m tests.monitoring.rate_publisher --name pub --key telemetry/pub/a:20 --key sensor/odom:50 --log sent.json``

Each ``--key SUFFIX:HZ[:BYTES]`` is published on an absolute schedule (no drift), or as
fast as possible with ``--burst N`` (N messages per key, then idle). Keys with a
schema get a valid message (``sensor/odom``, ``sensor/camera``); others get a
free-form map. On stop it writes, per key, the send times (monotonic s) and the
number sent to ``--log``, so a test knows the true publishing rate.
"""

from __future__ import annotations

import argparse
import heapq
import json
import time

import numpy as np

from shared.bus import BusSettings
from shared.robot import CAMERA_HEIGHT, CAMERA_WIDTH, camera_matrix
from shared.runtime import Node, Settings, setup_logging


def message_for(suffix: str, i: int, size: int = 0) -> dict:
    if suffix == "sensor/odom":
        return {"v_left": 0.001 * i, "v_right": 0.0, "dist_left": 0.0, "dist_right": 0.0, "yaw_rate": 0.0, "pitch": 0.0}
    if suffix == "sensor/camera":
        data = bytes([i % 256]) * (CAMERA_WIDTH * CAMERA_HEIGHT * 3)
        return {"width": CAMERA_WIDTH, "height": CAMERA_HEIGHT, "encoding": "bgr8", "data": data, "K": camera_matrix()}
    if size:
        return {"i": i, "pad": bytes(size)}  # a free-form payload of about ``size`` bytes
    return {"i": i, "values": np.linspace(0.0, 1.0, 40)}


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--name", default="ratepub")
    p.add_argument("--key", action="append", required=True, help="SUFFIX:HZ or SUFFIX:HZ:BYTES (free-form payload size)")
    p.add_argument("--burst", type=int, default=0, help="send this many per key as fast as possible")
    p.add_argument("--log", required=True)
    p.add_argument("--listen", action="append", help="peer mode: endpoint to listen on")
    args = p.parse_args()
    setup_logging(args.name, "warning")
    keys = []
    for spec in args.key:
        parts = spec.split(":")
        keys.append((parts[0], float(parts[1]), int(parts[2]) if len(parts) > 2 else 0))
    bus = BusSettings.layered(listen=args.listen, mode="peer" if args.listen else None)
    sent: dict[str, list[float]] = {k: [] for k, _, _ in keys}
    with Node(Settings(name=args.name, bus=bus, time_mode="realtime")) as node:
        time.sleep(0.3)  # let the token and the publishers' routes settle
        if args.burst:
            for i in range(args.burst):
                for suffix, _, size in keys:
                    node.bus.publish(suffix, message_for(suffix, i, size), stamp=float(i))
                    sent[suffix].append(time.monotonic())
            node.stopping.wait()
        else:
            t0 = time.monotonic()
            queue = [(t0, j, 0) for j in range(len(keys))]
            while not node.stopping.is_set():
                due, j, i = heapq.heappop(queue)
                if node.stopping.wait(max(0.0, due - time.monotonic())):
                    break
                suffix, hz, size = keys[j]
                node.bus.publish(suffix, message_for(suffix, i, size))
                sent[suffix].append(time.monotonic())
                heapq.heappush(queue, (t0 + (i + 1) / hz, j, i + 1))
    with open(args.log, "w") as fh:
        json.dump(sent, fh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
