"""The fast renderer (sim/camera.py) against the reference renderer (tests/sim/reference_camera.py).

Tolerance: on every pose, at most 0.5 % of the pixels differ by more than 2 grey levels (of 255) in
any channel, and the marker perception measures (centroid, area) agree within 0.5 px and 1 %.
Clean images (no noise), so the comparison sees the geometry and shading only; the noise is the
same pool and the same rng draws in both (checked on one noisy frame, byte for byte).
"""

from __future__ import annotations

import numpy as np
import pytest

from services.perception.detect import detect_marker
from shared.marker_geometry import marker_centre, pregrasp_tool_pose
from shared.robot import camera_in_tool
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import sensors
from sim.camera import render_camera
from sim.world import World
from tests.sim import reference_camera

MAX_SHARE_OFF = 0.005  # of the pixels may differ by more than ...
GREY_LEVELS = 2


def poses(sc, n: int, seed: int) -> list[np.ndarray]:
    """The camera at the start, then servo poses before the first object: near, far, off-axis."""
    out = [sensors.camera_pose(World.from_scenario(sc))]
    obj = sc.objects[0]
    centre = marker_centre(obj.position, obj.height)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        standoff = rng.uniform(0.08, 1.5)
        reach = 0.3 * (standoff + 0.12)
        out.append(pregrasp_tool_pose(centre + [0.0, rng.uniform(-reach, reach), rng.uniform(-reach, reach)],
                                      rng.uniform(-0.6, 0.6), standoff) @ camera_in_tool())
    return out


@pytest.mark.parametrize("name", ["paper.toml", "two-tasks.toml", "mover-crossing.toml"])
def test_fast_renderer_agrees_with_the_reference(name):
    sc = load_scenario(DEFAULT_SCENARIO.parent / name)
    for T in poses(sc, 12, seed=len(name)):
        fast = render_camera(sc, {}, T, None).astype(int)
        ref = reference_camera.render_camera(sc, {}, T, None).astype(int)
        off = (np.abs(fast - ref).max(axis=2) > GREY_LEVELS).mean()
        assert off <= MAX_SHARE_OFF, f"{off:.2%} of the pixels differ by more than {GREY_LEVELS} levels"
        a, b = detect_marker(fast.astype(np.uint8)), detect_marker(ref.astype(np.uint8))
        assert a.visible == b.visible
        if a.visible:
            assert abs(a.u - b.u) < 0.5 and abs(a.v - b.v) < 0.5
            assert abs(a.area - b.area) <= 0.01 * b.area


def test_noisy_frames_agree_too():
    """Brightness, blur and the seeded noise come after the geometry; the same rng gives the same noise."""
    sc = load_scenario(DEFAULT_SCENARIO)
    for T in poses(sc, 3, seed=3):
        fast = render_camera(sc, {}, T, np.random.default_rng(5), brightness=0.9).astype(int)
        ref = reference_camera.render_camera(sc, {}, T, np.random.default_rng(5), brightness=0.9).astype(int)
        assert (np.abs(fast - ref).max(axis=2) > GREY_LEVELS).mean() <= MAX_SHARE_OFF
