"""Named errors of the FRI codec and bridge."""


class FriError(Exception):
    """Base of every FRI error."""


class BadDatagram(FriError):
    """A datagram has the wrong size, identifier or packet-size field."""
