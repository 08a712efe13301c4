"""Named errors of the Segway RMP codec and bridge."""

from shared.exceptions import MobmanError


class RmpError(MobmanError):
    """Base of every RMP error."""


class MalformedFrame(RmpError):
    """A CAN frame (or slcan line) that is not what its identifier promises."""
