"""Green-marker blob detection (paper §V-A feature extraction). Pure: image in, Detection out.

Pipeline (docs/perception.md gives the numbers and why):

1. BGR -> HSV; keep pixels with hue in [hue_low, hue_high], saturation >= sat_min and
   value >= val_min (hue and saturation do not change with the light level, so a brighter or
   darker scene keeps the marker).
2. Morphological opening (removes isolated noise pixels), then closing (fills pinholes).
3. Connected components; each with ``min_area`` to ``max_area`` pixels is a candidate and must pass
   the shape tests: solidity (pixels / pixels of the filled convex hull) >= ``min_solidity`` and the
   aspect ratio of its minimum-area rectangle <= ``max_aspect``. A band seen from any
   distance is a convex, moderately elongated patch; lines, rings and ragged patches fail.
4. The largest valid candidate is the marker; its area (pixel count) and centroid come from
   the image moments of its pixels. None valid -> ``visible = False`` with zeros, never a guess.

A blob touching the image border is still reported (its centroid lies on the correct side,
so centring works), flagged ``touches_border``: its area is cut, and the servo must not use it
for the approach.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from .exceptions import ImageError


@dataclass(frozen=True)
class DetectorParams:
    """Thresholds of the marker detector (OpenCV HSV: hue 0-179, saturation and value 0-255)."""

    hue_low: int = 45  # marker hue is 60 (pure green); +-15 covers shading and white balance
    hue_high: int = 75
    sat_min: int = 100  # greys, wood and walls stay below ~60 even with pixel noise
    val_min: int = 40  # rejects dark pixels whose hue and saturation are noise
    open_px: int = 3  # opening kernel (px): removes specks of 1-2 px
    close_px: int = 5  # closing kernel (px): fills pinholes left by noise inside the marker
    min_area: int = 40  # px; the marker at ~1.2 m, farther than the servo ever starts
    max_area: int = 25_000  # px, a third of the image: the band with the tool point on the axis is ~18 000
    min_solidity: float = 0.85  # a band's projection is convex: ~0.95-1.0
    max_aspect: float = 4.0  # a band of an object up to r = 0.08 m is at most ~4:1


class Detection(NamedTuple):
    """Result of one detection.

    visible: a valid marker was found. u, v: centroid [px] (0 when not visible).
    area: marker pixel count [px] (0 when not visible). touches_border: the marker is cut by the
    image border. candidates: green components considered; rejected: of those, how many failed
    the size or shape tests.
    """

    visible: bool
    u: float
    v: float
    area: float
    touches_border: bool
    candidates: int
    rejected: int


NOT_VISIBLE = Detection(False, 0.0, 0.0, 0.0, False, 0, 0)


def validate_image(image) -> np.ndarray:
    """The image as an (H, W, 3) uint8 array.

    Raises:
        ImageError: wrong type, shape or dtype.
    """
    if not isinstance(image, np.ndarray):
        raise ImageError(f"expected a numpy image, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 8 or image.shape[1] < 8:
        raise ImageError(f"expected an (H, W, 3) BGR image, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise ImageError(f"expected dtype uint8, got {image.dtype}")
    return image


def green_mask(image: np.ndarray, params: DetectorParams = DetectorParams()) -> np.ndarray:
    """Binary mask (H, W) uint8 {0, 255} of marker-green pixels after opening and closing."""
    hsv = cv2.cvtColor(validate_image(image), cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, (params.hue_low, params.sat_min, params.val_min), (params.hue_high, 255, 255))
    if params.open_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (params.open_px,) * 2))
    if params.close_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (params.close_px,) * 2))
    return mask


class ShapeStats(NamedTuple):
    """Shape of one component: solidity (0-1) and aspect ratio (>= 1) of its min-area rectangle."""

    solidity: float
    aspect: float


def shape_stats(component: np.ndarray) -> ShapeStats:
    """Solidity and aspect of the blob in a binary mask (uint8, 0/1).

    Solidity counts pixels against the pixels of the filled convex hull, so holes (a ring) and
    concavities (an L) lower it, and a convex blob scores ~1 whatever its size.
    """
    contours, _ = cv2.findContours(component, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    points = np.vstack(contours)
    hull = np.zeros_like(component)
    cv2.fillConvexPoly(hull, cv2.convexHull(points), 1)
    hull_pixels = int(np.count_nonzero(hull))
    solidity = float(np.count_nonzero(component)) / max(hull_pixels, 1)
    # Contours run through pixel centres; +1 px restores the pixels' own extent on each axis.
    (_, _), (w, h), _ = cv2.minAreaRect(points)
    w, h = w + 1.0, h + 1.0
    return ShapeStats(min(solidity, 1.0), float(max(w, h) / min(w, h)))


def detect_marker(image: np.ndarray, params: DetectorParams = DetectorParams()) -> Detection:
    """Find the green marker in a BGR image.

    Raises:
        ImageError: the image is not (H, W, 3) uint8.
    """
    mask = green_mask(image, params)
    height, width = mask.shape
    # Label only the bounding box of the green pixels (often a small part of the frame): the
    # components and their statistics are the same, offset by the box's corner.
    bx, by, bw, bh = cv2.boundingRect(mask)
    if bw == 0 or bh == 0:
        return Detection(False, 0.0, 0.0, 0.0, False, 0, 0)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask[by:by + bh, bx:bx + bw], connectivity=8)
    stats[:, cv2.CC_STAT_LEFT] += bx  # stats in the frame; labels stay in the box
    stats[:, cv2.CC_STAT_TOP] += by
    candidates = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] > 0]
    valid = []
    for i in candidates:
        x, y, w, h, area = (int(s) for s in stats[i])
        if not params.min_area <= area <= params.max_area:
            continue
        component = (labels[y - by : y - by + h, x - bx : x - bx + w] == i).astype(np.uint8)
        shape = shape_stats(component)
        if shape.solidity < params.min_solidity or shape.aspect > params.max_aspect:
            continue
        valid.append((area, i))
    if not valid:
        return Detection(False, 0.0, 0.0, 0.0, False, len(candidates), len(candidates))
    _, best = max(valid)
    x, y, w, h, _ = (int(s) for s in stats[best])
    moments = cv2.moments((labels[y - by : y - by + h, x - bx : x - bx + w] == best).astype(np.uint8), binaryImage=True)
    u = x + moments["m10"] / moments["m00"]
    v = y + moments["m01"] / moments["m00"]
    touches = x == 0 or y == 0 or x + w == width or y + h == height
    return Detection(True, float(u), float(v), float(moments["m00"]), bool(touches), len(candidates),
                     len(candidates) - len(valid))
