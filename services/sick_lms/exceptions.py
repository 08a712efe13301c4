"""Named errors of the SICK LMS2xx codec and bridge."""

from shared.exceptions import MobmanError


class LmsError(MobmanError):
    """Base of every LMS error."""


class CrcMismatch(LmsError):
    """A telegram's CRC does not match its bytes."""


class MalformedTelegram(LmsError):
    """A telegram is structurally wrong (length, code, field count)."""


class Nak(LmsError):
    """The scanner answered a request with NAK (0x15)."""


class DeviceTimeout(LmsError):
    """No (complete) answer came within the time-out, after every retry."""


class HandshakeFailed(LmsError):
    """The start-up sequence could not bring the scanner into streaming mode."""
