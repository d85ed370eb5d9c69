"""The one error type of the AR.Drone 2.0 wire protocol layer."""

from __future__ import annotations

__all__ = ["ProtocolError"]


class ProtocolError(ValueError):
    """A malformed AT command, navdata packet or video frame.

    The message names the part that was wrong, what was expected and what came. The client drops
    the offending datagram or frame and counts it; it never lets this escape a receiver thread.
    """
