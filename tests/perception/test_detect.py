"""Marker detection on images from the simulated camera: accuracy and robustness (paper §V-A)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.perception.detect import NOT_VISIBLE, DetectorParams, detect_marker, shape_stats
from services.perception.exceptions import ImageError
from shared.marker_geometry import marker_centre, pregrasp_tool_pose, projected_marker
from shared.robot import CAMERA_HEIGHT, CAMERA_WIDTH, camera_in_tool, camera_matrix
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim.camera import render_camera

K = camera_matrix()
SCENARIO = load_scenario(DEFAULT_SCENARIO)
BOTTLE = SCENARIO.objects[0]
CENTRE = marker_centre(BOTTLE.position, BOTTLE.height)


def camera_at(standoff: float, lateral: float = 0.0, vertical: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """Camera pose with the tool at a pre-grasp-like pose displaced from the bottle's marker.

    Tool x points down and the image u along it, so moving the tool up (vertical > 0) moves the
    marker towards larger u; moving it left (lateral > 0, world +y) moves the marker to smaller v.
    """
    return pregrasp_tool_pose(CENTRE + [0.0, lateral, vertical], yaw, standoff) @ camera_in_tool()


def looking_away() -> np.ndarray:
    """Aimed 0.6 m to the left of the bottle: the bottle is outside the ~60 degree view."""
    return pregrasp_tool_pose(CENTRE + [0.0, 0.6, 0.0], 0.0, 0.3) @ camera_in_tool()


def render(T, seed=0, **kw):
    return render_camera(SCENARIO, {}, T, np.random.default_rng(seed), **kw)


def test_centroid_within_one_pixel_of_projected_marker_at_random_poses():
    rng = np.random.default_rng(42)
    checked = 0
    for trial in range(25):
        standoff = rng.uniform(0.08, 0.9)
        reach = 0.35 * (standoff + 0.12)  # keep the marker inside the ~60 degree view
        T = camera_at(standoff, rng.uniform(-reach, reach), rng.uniform(-reach, reach) * 0.6, rng.uniform(-0.3, 0.3))
        expected = projected_marker(K, T, BOTTLE.position, BOTTLE.radius, BOTTLE.height)
        found = detect_marker(render(T, seed=trial))
        assert found.visible, f"trial {trial}: marker at {expected} not found"
        if found.touches_border:
            continue
        assert abs(found.u - expected.u) < 1.0 and abs(found.v - expected.v) < 1.0, (trial, found, expected)
        checked += 1
    assert checked >= 20


def test_area_decreases_steadily_with_distance():
    standoffs = np.linspace(0.08, 1.2, 15)
    areas = [detect_marker(render(camera_at(s, 0.01, -0.01), seed=i)).area for i, s in enumerate(standoffs)]
    assert all(a > 0 for a in areas)
    assert all(near > far for near, far in zip(areas, areas[1:])), areas
    # Roughly 1/Z^2: doubling the camera distance quarters the area (within the band model's +-25 %).
    z = standoffs + 0.12
    ratio = areas[0] / areas[-1] / (z[-1] / z[0]) ** 2
    assert 0.75 < ratio < 1.25


def test_no_marker_reports_not_visible_with_zeros():
    T = looking_away()
    found = detect_marker(render(T))
    assert found == NOT_VISIBLE._replace(candidates=found.candidates, rejected=found.rejected)
    assert (found.u, found.v, found.area) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("sigma", [8.0, 15.0])
def test_robust_to_strong_sensor_noise(sigma):
    T = camera_at(0.3, 0.03, 0.02)
    expected = projected_marker(K, T, BOTTLE.position, BOTTLE.radius, BOTTLE.height)
    image = render_camera(SCENARIO, {}, T, None).astype(float)
    image += np.random.default_rng(7).normal(0.0, sigma, image.shape)
    found = detect_marker(np.clip(image, 0, 255).astype(np.uint8))
    assert found.visible
    assert abs(found.u - expected.u) < 1.0 and abs(found.v - expected.v) < 1.0
    assert found.area == pytest.approx(expected.area, rel=0.1)


@pytest.mark.parametrize("brightness", [0.45, 0.7, 1.4, 2.0])
def test_robust_to_brightness_change(brightness):
    T = camera_at(0.25, -0.04, 0.01)
    expected = projected_marker(K, T, BOTTLE.position, BOTTLE.radius, BOTTLE.height)
    found = detect_marker(render(T, brightness=brightness))
    assert found.visible
    assert abs(found.u - expected.u) < 1.0 and abs(found.v - expected.v) < 1.0
    assert found.area == pytest.approx(expected.area, rel=0.05)


def test_too_dark_is_rejected_not_guessed():
    found = detect_marker(render(camera_at(0.25), brightness=0.1))
    assert not found.visible and found.area == 0.0


def test_marker_cut_by_the_border_is_flagged_and_on_the_right_side():
    # Tool 9 cm to the left of the bottle at 22 cm: the band sticks out of the top edge (v = 0).
    T = camera_at(0.10, lateral=0.09)
    expected = projected_marker(K, T, BOTTLE.position, BOTTLE.radius, BOTTLE.height)
    assert expected.v < 10  # the whole band (about 75 px across) would reach past v = 0
    found = detect_marker(render(T))
    assert found.visible and found.touches_border
    assert found.v < 30 and abs(found.u - expected.u) < 1.0
    assert found.area < 0.7 * expected.area


def test_marker_mostly_outside_is_rejected_as_a_sliver():
    T = camera_at(0.10, lateral=-0.12)  # about 8 pixel rows of the band remain at the bottom
    found = detect_marker(render(T))
    assert not found.visible


def draw_distractor(image, kind):
    green = (40, 185, 45)
    out = image.copy()
    if kind == "line":  # right colour, wrong shape: a thin stripe larger than the marker
        cv2.line(out, (10, 20), (300, 40), green, 4)
    elif kind == "ring":  # a large ring (a hose, a tape roll): low solidity
        cv2.circle(out, (250, 190), 35, green, 5)
    elif kind == "speck":  # a tiny green dot: too small
        cv2.circle(out, (40, 200), 3, green, -1)
    elif kind == "poster":  # a solid green poster left of the bottle: convex, but far too large
        marker = cv2.inRange(cv2.cvtColor(out, cv2.COLOR_BGR2HSV), (45, 100, 40), (75, 255, 255))
        x, _, _, _ = cv2.boundingRect(marker)
        assert (x - 10) * out.shape[0] > DetectorParams().max_area
        out[:, : x - 10] = green
    elif kind == "L":  # an L-shaped green bracket
        cv2.rectangle(out, (20, 150), (90, 165), green, -1)
        cv2.rectangle(out, (20, 150), (35, 230), green, -1)
    return out


@pytest.mark.parametrize("kind", ["line", "ring", "speck", "L", "poster"])
def test_green_distractor_of_wrong_shape_or_size_is_ignored(kind):
    T = camera_at(0.4, 0.02, 0.0)
    expected = projected_marker(K, T, BOTTLE.position, BOTTLE.radius, BOTTLE.height)
    image = draw_distractor(render(T), kind)
    found = detect_marker(image)
    assert found.visible
    assert abs(found.u - expected.u) < 1.0 and abs(found.v - expected.v) < 1.0
    assert found.candidates >= 2 and found.rejected >= 1


@pytest.mark.parametrize("kind", ["line", "ring", "L"])
def test_distractor_alone_is_not_a_marker(kind):
    T = looking_away()
    found = detect_marker(draw_distractor(render(T), kind))
    assert not found.visible


def test_shape_stats_by_hand():
    square = np.zeros((40, 40), np.uint8)
    square[10:30, 10:20] = 1
    stats = shape_stats(square)
    assert stats.aspect == pytest.approx(2.0, rel=0.05) and stats.solidity > 0.98
    ring = np.zeros((80, 80), np.uint8)
    cv2.circle(ring, (40, 40), 30, 1, 4)
    assert shape_stats(ring).solidity < 0.5


@pytest.mark.parametrize(
    "bad",
    [np.zeros((240, 320), np.uint8), np.zeros((240, 320, 3), np.float32), np.zeros((240, 320, 4), np.uint8),
     [[0, 0, 0]], np.zeros((4, 4, 3), np.uint8)],
)
def test_bad_images_raise_a_named_error(bad):
    with pytest.raises(ImageError):
        detect_marker(bad)


def test_thresholds_are_configurable():
    T = camera_at(0.25)
    strict = DetectorParams(min_area=100_000)
    assert not detect_marker(render(T), strict).visible
    assert detect_marker(np.zeros((CAMERA_HEIGHT, CAMERA_WIDTH, 3), np.uint8)).visible is False


def reference_detect_marker(image, params=None):
    """detect_marker as it was before issue 21: connected components over the whole frame."""
    import cv2

    from services.perception.detect import DetectorParams, Detection, green_mask, shape_stats

    params = params or DetectorParams()
    mask = green_mask(image, params)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    height, width = mask.shape
    candidates = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] > 0]
    valid = []
    for i in candidates:
        x, y, w, h, area = (int(s) for s in stats[i])
        if not params.min_area <= area <= params.max_area:
            continue
        shape = shape_stats((labels[y:y + h, x:x + w] == i).astype(np.uint8))
        if shape.solidity < params.min_solidity or shape.aspect > params.max_aspect:
            continue
        valid.append((area, i))
    if not valid:
        return Detection(False, 0.0, 0.0, 0.0, False, len(candidates), len(candidates))
    _, best = max(valid)
    x, y, w, h, _ = (int(s) for s in stats[best])
    moments = cv2.moments((labels[y:y + h, x:x + w] == best).astype(np.uint8), binaryImage=True)
    touches = x == 0 or y == 0 or x + w == width or y + h == height
    return Detection(True, float(x + moments["m10"] / moments["m00"]), float(y + moments["m01"] / moments["m00"]),
                     float(moments["m00"]), bool(touches), len(candidates), len(candidates) - len(valid))


def test_labelling_the_green_box_only_gives_the_full_frame_result():
    """The detector labels the bounding box of the green pixels; on rendered frames (near, far, cut by
    the border, none) and on frames with distractor blobs it finds exactly what the full-frame labelling found."""
    from services.perception.bench import frames

    images = frames(40, seed=5)
    rng = np.random.default_rng(2)
    for image in images[:10]:  # distractors: green squares and bars elsewhere in the frame
        extra = image.copy()
        x, y = int(rng.integers(0, 290)), int(rng.integers(0, 210))
        extra[y:y + int(rng.integers(3, 30)), x:x + int(rng.integers(3, 30))] = (40, 185, 45)
        images.append(extra)
    images.append(np.zeros((240, 320, 3), np.uint8))
    seen = 0
    for image in images:
        got, ref = detect_marker(image), reference_detect_marker(image)
        assert got == ref
        seen += got.visible
    assert seen >= 30  # most frames show the marker: the comparison is not of empty detections
