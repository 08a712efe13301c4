"""``mobman bench`` stage: perception per frame (detect + servo) against the HSV threshold alone (its floor).

Run: python -m services.perception.bench [--quick]. Frames are rendered by the simulator's camera
at random poses before the paper scenario's bottle (tests/bench/bench_perception.py's poses);
the floor is the first step of any colour detector, ``cv2.cvtColor`` to HSV and ``cv2.inRange``.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.perception.detect import DetectorParams
from services.perception.ibvs import desired_features
from services.perception.step import PerceptionConfig, perceive
from shared.benchmark import Row, row, stage_main, time_calls
from shared.marker_geometry import marker_centre, pregrasp_tool_pose
from shared.robot import camera_in_tool, camera_matrix
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim.camera import render_camera


def frames(n: int, seed: int = 1) -> list[np.ndarray]:
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    centre = marker_centre(bottle.position, bottle.height)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        standoff = rng.uniform(0.08, 0.8)
        reach = 0.3 * (standoff + 0.12)
        T = pregrasp_tool_pose(centre + [0.0, rng.uniform(-reach, reach), rng.uniform(-reach, reach)],
                               rng.uniform(-0.3, 0.3), standoff) @ camera_in_tool()
        out.append(render_camera(sc, {}, T, rng))
    return out


def run(quick: bool) -> list[Row]:
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    images = frames(60 if quick else 300)
    K, desired, config = camera_matrix(), desired_features(bottle.radius, bottle.height), PerceptionConfig()
    n = len(images)
    p = DetectorParams()
    low, high = (p.hue_low, p.sat_min, p.val_min), (p.hue_high, 255, 255)
    seen = sum(perceive(image, K, desired, config).detection.visible for image in images)
    return [
        row("perception per frame", time_calls(lambda k: perceive(images[k % n], K, desired, config), 3 * n),
            floor="perception floor: HSV threshold", note=f"detect + servo, 320x240; marker seen in {seen}/{n} frames"),
        row("perception floor: HSV threshold", time_calls(lambda k: cv2.inRange(cv2.cvtColor(images[k % n], cv2.COLOR_BGR2HSV), low, high), 3 * n),
            note="cv2.cvtColor + cv2.inRange"),
    ]


if __name__ == "__main__":
    raise SystemExit(stage_main(run))
