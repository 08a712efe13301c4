"""The simulated wrist camera: projection, rendering geometry, occlusion, noise."""

from __future__ import annotations

import numpy as np
import pytest

from services.perception.detect import detect_marker, green_mask
from services.perception.exceptions import GeometryError
from shared.geometry import rot_x, rot_z, transform
from shared.marker_geometry import marker_centre, pregrasp_tool_pose, projected_marker
from shared.robot import CAMERA_HEIGHT, CAMERA_WIDTH, camera_in_tool, camera_matrix
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim.camera import project_point, render_camera

ROOM = """
name = "camera-test"
seed = 1
max_time = 10.0
rate = 20.0
[robot]
start = [1.0, 3.0, 0.0]
[[walls]]
from = [0.0, 0.0]
to = [8.0, 0.0]
[[walls]]
from = [8.0, 0.0]
to = [8.0, 6.0]
[[walls]]
from = [8.0, 6.0]
to = [0.0, 6.0]
[[walls]]
from = [0.0, 6.0]
to = [0.0, 0.0]
[[obstacles]]
shape = "box"
center = [4.0, 3.0]
size = [0.8, 0.8]
yaw = 0.0
height = 0.75
[[objects]]
name = "rod"
position = [3.68, 3.0, 0.75]
radius = {radius}
height = 0.25
[[tasks]]
pick = "rod"
place = [3.7, 3.3, 0.75]
"""


def room(tmp_path, radius: float):
    path = tmp_path / "room.toml"
    path.write_text(ROOM.replace("{radius}", str(radius)))
    return load_scenario(path)


def look_at(eye, target) -> np.ndarray:
    """Camera pose (4, 4) at eye looking at target, image v pointing as close to down as possible."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return transform(np.column_stack([x, np.cross(z, x), z]), eye)


def test_project_point_pinhole_by_hand():
    # Camera at the origin looking along world +x, image x = world -y, image y = world -z.
    T = transform(np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]), [0.0, 0.0, 0.0])
    f = camera_matrix()[0, 0]
    u, v = project_point(T, [2.0, -0.5, 0.25])
    assert u == pytest.approx(CAMERA_WIDTH / 2 + f * 0.5 / 2.0)
    assert v == pytest.approx(CAMERA_HEIGHT / 2 - f * 0.25 / 2.0)
    with pytest.raises(GeometryError):
        project_point(T, [-1.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "eye_offset, yaw, pitch",
    [((-0.4, 0.0, 0.0), 0.0, 0.0), ((-0.5, 0.1, 0.0), 0.15, 0.0), ((-0.45, -0.12, 0.0), 0.1, 0.1),
     ((-0.35, 0.05, 0.0), 0.1, -0.15), ((-0.6, -0.2, 0.0), 0.05, 0.05)],
)
def test_small_marker_renders_at_its_projected_pixel(tmp_path, eye_offset, yaw, pitch):
    """A thin rod's band is nearly a point: its detected centroid is the projection of its centre."""
    sc = room(tmp_path, 0.01)
    rod = sc.objects[0]
    centre = marker_centre(rod.position, rod.height)
    eye = centre + np.asarray(eye_offset)
    # Start looking straight along +x from the band's height, then turn and tilt the camera.
    looking_along_x = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])
    T = transform(rot_z(yaw) @ looking_along_x @ rot_x(pitch), eye)
    image = render_camera(sc, {}, T, np.random.default_rng(4))
    found = detect_marker(image)
    u, v = project_point(T, centre)
    assert found.visible
    assert 5 < u < CAMERA_WIDTH - 5 and 5 < v < CAMERA_HEIGHT - 5
    assert abs(found.u - u) < 0.5 and abs(found.v - v) < 0.5


@pytest.mark.parametrize("standoff, lateral, vertical", [(0.10, 0.0, 0.0), (0.20, 0.05, 0.0), (0.25, -0.07, 0.04),
                                                         (0.40, 0.1, -0.05), (0.8, -0.2, 0.1)])
def test_rendered_band_matches_its_analytic_outline(standoff, lateral, vertical):
    """Rendered marker pixels: centroid within 0.75 px and area within 3 % of the analytic outline.

    Rasterising the outline moves its pixel centroid by up to ~0.45 px (std 0.2 px over random
    poses, no bias), hence 0.75 px here; the point test above holds 0.5 px for a thin rod.
    """
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    centre = marker_centre(bottle.position, bottle.height)
    T = pregrasp_tool_pose(centre + [0.0, lateral, vertical], 0.0, standoff) @ camera_in_tool()
    expected = projected_marker(camera_matrix(), T, bottle.position, bottle.radius, bottle.height)
    found = detect_marker(render_camera(sc, {}, T, np.random.default_rng(5)))
    assert found.visible and not found.touches_border
    assert abs(found.u - expected.u) < 0.75 and abs(found.v - expected.v) < 0.75
    assert found.area == pytest.approx(expected.area, rel=0.03, abs=20.0)  # fillPoly keeps boundary pixels


def test_object_positions_override_scenario_positions():
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    T = pregrasp_tool_pose(marker_centre(bottle.position, bottle.height), 0.0, 0.3) @ camera_in_tool()
    moved = bottle.position + np.array([0.0, -0.04, 0.0])
    found = detect_marker(render_camera(sc, {"bottle": moved}, T, None))
    expected = projected_marker(camera_matrix(), T, moved, bottle.radius, bottle.height)
    # 4 cm to the right of the approach: image v shrinks (v points left, see pregrasp_tool_pose).
    assert abs(found.v - expected.v) < 0.5 and found.v < CAMERA_HEIGHT / 2 - 20


def test_table_hides_a_marker_behind_it(tmp_path):
    """z-buffer: from below the table top, a bottle on the far side of the table is not seen."""
    sc = room(tmp_path, 0.03)
    rod = sc.objects[0]
    hidden = {"rod": np.array([4.3, 3.0, 0.75])}  # on the far side of the 0.8 m table
    eye = np.array([3.0, 3.0, 0.55])
    T = look_at(eye, [4.3, 3.0, 0.75 + 0.125])
    assert not detect_marker(render_camera(sc, hidden, T, None)).visible
    T_above = look_at([3.0, 3.0, 1.3], [4.3, 3.0, 0.75 + 0.125])
    assert detect_marker(render_camera(sc, hidden, T_above, None)).visible
    assert rod.name == "rod"


def test_scene_has_texture_and_seeded_noise():
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    T = look_at([2.8, 2.6, 1.4], marker_centre(bottle.position, bottle.height))
    clean = render_camera(sc, {}, T, None)
    a = render_camera(sc, {}, T, np.random.default_rng(9))
    b = render_camera(sc, {}, T, np.random.default_rng(9))
    c = render_camera(sc, {}, T, np.random.default_rng(10))
    assert clean.shape == (CAMERA_HEIGHT, CAMERA_WIDTH, 3) and clean.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    noise = a.astype(float) - clean.astype(float)
    assert 2.0 < noise.std() < 4.0
    # Floor tiles, walls, table, bottle: many distinct grey levels, not a flat picture.
    assert len(np.unique(clean.reshape(-1, 3), axis=0)) > 200
    # The only saturated green is the marker.
    mask = green_mask(clean)
    expected = projected_marker(camera_matrix(), T, bottle.position, bottle.radius, bottle.height)
    assert abs(int(np.count_nonzero(mask)) - expected.area) < 0.1 * expected.area + 20


def test_brightness_scales_the_scene():
    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.objects[0]
    T = pregrasp_tool_pose(marker_centre(bottle.position, bottle.height), 0.0, 0.2) @ camera_in_tool()
    dim = render_camera(sc, {}, T, None, brightness=0.5).astype(float)
    normal = render_camera(sc, {}, T, None).astype(float)
    assert dim.mean() == pytest.approx(0.5 * normal.mean(), rel=0.02)
