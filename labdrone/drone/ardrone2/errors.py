"""The error types of the AR.Drone 2.0 layer: the wire protocol, and capture files read back."""

from __future__ import annotations

__all__ = ["ProtocolError", "CaptureError"]


class ProtocolError(ValueError):
    """A malformed AT command, navdata packet or video frame.

    The message names the part that was wrong, what was expected and what came. The client drops
    the offending datagram or frame and counts it; it never lets this escape a receiver thread.
    """


class CaptureError(ValueError):
    """A capture file that cannot be read as AR.Drone traffic: the message names the file, what
    was expected (pcap, pcapng, a raw navdata packet, a raw video stream) and what it holds."""
