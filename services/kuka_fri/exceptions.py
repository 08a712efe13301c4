"""Named errors of the FRI codec and bridge."""

from shared.exceptions import MobmanError


class FriError(MobmanError):
    """Base of every FRI error."""


class BadDatagram(FriError):
    """A datagram has the wrong size, identifier or packet-size field."""
