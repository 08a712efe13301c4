"""Named errors of the arm control service."""

from __future__ import annotations

from shared.exceptions import MobmanError, SettingsError


class ArmControlError(MobmanError):
    """Base class of the arm control service's errors."""


class ArmConfigError(ArmControlError, SettingsError, ValueError):
    """A setting of the arm controller is missing or out of range (the service refuses to start)."""
