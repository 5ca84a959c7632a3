"""The mirror's exceptions, all under :class:`MirrorError` (itself a ``PlaygroundError``).

Port errors say which port, what the operating system said, and what to do about it.
"""

from __future__ import annotations

from ..kinematics.errors import InvalidInput, PlaygroundError


class MirrorError(PlaygroundError):
    """Root of every error the hardware mirror raises on purpose."""


class CalibrationError(MirrorError, InvalidInput):
    """A calibration file or value that is malformed, inconsistent or outside its range
    (bad input: the command line exits with status 2)."""


class ProtocolError(MirrorError, ValueError):
    """A value that cannot be put on the wire (not an integer, out of the protocol's range)."""


class FrameError(MirrorError, ValueError):
    """A received frame that is rejected whole.

    Attributes:
        reason: ``"checksum"``, ``"format"`` or ``"range"`` — the nack reasons of the protocol.
        seq: the frame's sequence number when it could be read (0…65535), else ``None``.
        line: the offending bytes (for messages and logs).
    """

    def __init__(self, reason: str, message: str, *, seq: int | None = None,
                 line: bytes = b""):
        super().__init__(message)
        self.reason = reason
        self.seq = seq
        self.line = line


class PortError(MirrorError):
    """A serial port that could not be opened or used. ``url`` is the port asked for."""

    def __init__(self, message: str, *, url: str = ""):
        super().__init__(message)
        self.url = url


class PortMissing(PortError):
    """No such port (unplugged, wrong name)."""


class PortBusy(PortError):
    """Another program holds the port (we open it exclusively)."""


class PortPermissionDenied(PortError):
    """The operating system refused access to the port (Linux: not in the ``dialout`` group)."""


class PortUnavailable(PortError):
    """Any other failure to open or use a port (nothing listening at a socket://, I/O error)."""
