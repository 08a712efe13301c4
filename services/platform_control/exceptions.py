"""Named errors of the platform control service."""

from __future__ import annotations

from shared.exceptions import MobmanError, ScanError

__all__ = ["PlatformControlError", "ScanError"]


class PlatformControlError(MobmanError):
    """Base of this service's errors."""

