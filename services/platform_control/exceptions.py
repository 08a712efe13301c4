"""Named errors of the platform control service."""

from __future__ import annotations

from shared.exceptions import MobmanError


class PlatformControlError(MobmanError):
    """Base of this service's errors."""


class ScanError(PlatformControlError):
    """A scan message is inconsistent (e.g. non-finite range, bad increment)."""
