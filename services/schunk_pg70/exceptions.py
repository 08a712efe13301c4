"""Named errors of the Schunk PG70 (SMP over CAN) codec and bridge."""

from shared.exceptions import MobmanError


class Pg70Error(MobmanError):
    """Base of every PG70 error."""


class MalformedFrame(Pg70Error):
    """A CAN frame that is not a well-formed SMP message (length, fragment order, payload)."""
