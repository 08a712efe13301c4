"""Named errors of the perception package."""

from __future__ import annotations

from shared.exceptions import GeometryError, MobmanError

__all__ = ["GeometryError", "ImageError", "PerceptionError"]


class PerceptionError(MobmanError, ValueError):
    """Base class of perception errors."""


class ImageError(PerceptionError):
    """An image that is not (H, W, 3) uint8, or intrinsics that are not a 3x3 pinhole matrix."""

