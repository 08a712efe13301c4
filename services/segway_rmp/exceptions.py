"""Named errors of the Segway RMP codec and bridge."""


class RmpError(Exception):
    """Base of every RMP error."""


class MalformedFrame(RmpError):
    """A CAN frame (or slcan line) that is not what its identifier promises."""
