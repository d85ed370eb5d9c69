"""The video's outputs: stream URLs and recording paths, the live-stream socket, the muxers.

`VideoOut` (``labdrone.telemetry.video``) encodes each frame once; the H.264 packets go to a
`LiveStream` and/or a `Recording` through `mux_into`.

- `LiveStream`: an MPEG-TS (``udp://``) or RTP H.264 (``rtp://``, RFC 6184 packetization-mode 1,
  90 kHz clock, no RTCP) muxer writing into a `DatagramSink`, whose datagrams go out of a
  connected, non-blocking UDP socket owned here. A send failure discards the frame's remaining
  datagrams and is returned as text, never raised.
- `Recording`: ``.mp4`` (fragmented at every keyframe), ``.mkv`` or ``.ts``, the file opened at
  once so an unwritable path fails at construction.
- `parse_video_url`, `check_recording_path`: validation of the options' ``url`` and ``path``.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Literal
from urllib.parse import urlsplit

import av

if TYPE_CHECKING:  # video.py imports this module: the options type is only an annotation here
    from labdrone.telemetry.video import VideoOptions

__all__ = [
    "STREAM_SCHEMES",
    "RECORDING_FORMATS",
    "TS_PACKET_BYTES",
    "CLOCK_HZ",
    "TIME_BASE",
    "EXPECTED_PATH",
    "VideoEndpoint",
    "parse_video_url",
    "check_recording_suffix",
    "check_recording_path",
    "DatagramSink",
    "LiveStream",
    "Recording",
    "mux_into",
]

STREAM_SCHEMES = ("udp", "rtp")
RECORDING_FORMATS = {".mp4": "mp4", ".mkv": "matroska", ".ts": "mpegts"}  # suffix -> muxer
TS_PACKET_BYTES = 188
CLOCK_HZ = 90_000  # MPEG-TS PTS clock and the RTP H.264 clock (RFC 6184 §8.2.1)
TIME_BASE = Fraction(1, CLOCK_HZ)
SEND_BUFFER_BYTES = 1 << 20  # room for an IDR's burst of datagrams (the kernel caps it at wmem_max)


@dataclass(frozen=True)
class VideoEndpoint:
    """Where the live stream goes: ``scheme`` ("udp" = MPEG-TS, "rtp" = RTP H.264), host, port."""

    scheme: Literal["udp", "rtp"]
    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


def parse_video_url(url: str) -> VideoEndpoint:
    """Parse ``udp://HOST:PORT`` or ``rtp://HOST:PORT`` (IPv6 hosts in brackets); no DNS look-up.

    Raises
    ------
    ValueError
        Another scheme, a missing host or port, a port outside 1..65535, or a path/query part.
    """
    expected = "expected udp://HOST:PORT (MPEG-TS) or rtp://HOST:PORT (RTP H.264)"
    if not isinstance(url, str):
        raise ValueError(f"video URL: {expected}; got {url!r}")
    parts = urlsplit(url)
    if parts.scheme not in STREAM_SCHEMES:
        raise ValueError(f"video URL {url!r}: scheme {parts.scheme!r} is not supported; {expected}")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"video URL {url!r}: port must be an integer in 1..65535; {expected}") from None
    if not parts.hostname or port is None or not 0 < port < 65536:
        raise ValueError(f"video URL {url!r}: needs a host and a port in 1..65535; {expected}")
    if parts.path not in ("", "/") or parts.query or parts.fragment or parts.username:
        raise ValueError(f"video URL {url!r}: no path, query or user part is understood; {expected}")
    return VideoEndpoint(parts.scheme, parts.hostname, port)  # type: ignore[arg-type]


EXPECTED_PATH = "expected a file ending in " + ", ".join(RECORDING_FORMATS) + " in a writable directory"


def check_recording_suffix(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.suffix.lower() not in RECORDING_FORMATS:
        raise ValueError(f"video recording path {str(p)!r}: unknown suffix {p.suffix!r}; {EXPECTED_PATH}")
    return p


def check_recording_path(path: str | os.PathLike) -> Path:
    """The recording file as a Path, its suffix known and its directory writable.

    Raises
    ------
    ValueError
        An unknown suffix, a missing or unwritable directory, or a path that is a directory.
    """
    p = check_recording_suffix(path)
    expected = EXPECTED_PATH
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise ValueError(f"video recording path {str(p)!r} is a directory; {expected}")
    if not parent.is_dir():
        raise ValueError(f"video recording path {str(p)!r}: directory {str(parent)!r} does not exist; {expected}")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ValueError(f"video recording path {str(p)!r} is not writable; {expected}")
    return p


class DatagramSink:
    """File object PyAV's muxer writes into; cuts what it wrote into UDP payloads.

    MPEG-TS: a byte stream, cut at whole 188-byte TS packets into payloads of up to
    ``datagram_bytes``. RTP: FFmpeg's RTP muxer flushes its I/O after every RTP packet, so each
    write is one RTP packet (its size bounded by the muxer's ``packetsize``).
    """

    def __init__(self, *, ts: bool, datagram_bytes: int) -> None:
        self._ts = ts
        self._chunk = datagram_bytes // TS_PACKET_BYTES * TS_PACKET_BYTES
        self._buffer = bytearray()
        self._packets: list[bytes] = []

    def write(self, data) -> int:  # called by FFmpeg: must not raise
        if self._ts:
            self._buffer += data
        else:
            self._packets.append(bytes(data))
        return len(data)

    def take(self) -> list[bytes]:
        """The complete datagrams written since the last call."""
        if not self._ts:
            out, self._packets = self._packets, []
            return out
        n = len(self._buffer) // TS_PACKET_BYTES * TS_PACKET_BYTES
        out = [bytes(self._buffer[i:min(i + self._chunk, n)]) for i in range(0, n, self._chunk)]
        del self._buffer[:n]
        return out


class LiveStream:
    """A muxer (MPEG-TS or RTP) into a `DatagramSink`, and the connected UDP socket it feeds."""

    def __init__(self, endpoint: VideoEndpoint, options: VideoOptions, width: int, height: int) -> None:
        try:
            infos = socket.getaddrinfo(endpoint.host, endpoint.port, type=socket.SOCK_DGRAM)
        except OSError as exc:
            raise ValueError(f"video URL {endpoint.url!r}: cannot resolve host {endpoint.host!r} ({exc})") from None
        family, _, _, _, address = infos[0]
        self.endpoint = endpoint
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
            if family == socket.AF_INET:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
            # connected: a host or port that refuses shows up as an error on a later send
            sock.connect(address)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise ValueError(f"video URL {endpoint.url!r}: cannot send there ({exc})") from None
        self.socket = sock
        ts = endpoint.scheme == "udp"
        self.sink = DatagramSink(ts=ts, datagram_bytes=options.datagram_bytes)
        if ts:
            self.container = av.open(self.sink, "w", format="mpegts", options={"flush_packets": "1"})
        else:
            rtp_options = {"packetsize": str(options.datagram_bytes), "rtpflags": "skip_rtcp",
                           "payload_type": str(options.payload_type)}
            self.container = av.open(self.sink, "w", format="rtp", options=rtp_options)
        self.stream = self.container.add_mux_stream("h264", width=width, height=height, time_base=TIME_BASE)

    def send_pending(self) -> str:
        """Send what the muxer wrote; on the first failure the rest is discarded. Error text or ""."""
        for datagram in self.sink.take():
            try:
                self.socket.send(datagram)
            except OSError as exc:
                self.sink.take()
                return f"stream {self.endpoint.url}: {type(exc).__name__}: {exc}"
        return ""

    def close(self) -> str:
        error = ""
        try:
            self.container.close()
            error = self.send_pending()
        except Exception as exc:  # the trailer is best effort: the viewer already has the frames
            error = f"stream {self.endpoint.url}: closing: {type(exc).__name__}: {exc}"
        finally:
            self.socket.close()
        return error


class Recording:
    """The recording's muxer, writing a file opened here (so a path that cannot be written fails
    at once: FFmpeg would only open it with the first packet)."""

    def __init__(self, path: Path, width: int, height: int) -> None:
        fmt = RECORDING_FORMATS[path.suffix.lower()]
        # fragmented MP4: a fragment per keyframe, readable up to the last one after a crash
        options = {"movflags": "frag_keyframe+empty_moov+default_base_moof"} if fmt == "mp4" else {}
        self.path = path
        try:
            self.file = open(path, "wb")
        except OSError as exc:
            raise ValueError(f"video recording path {str(path)!r}: cannot open for writing ({exc}); "
                             f"{EXPECTED_PATH}") from None
        try:
            self.container = av.open(self.file, "w", format=fmt, options=options)
            self.stream = self.container.add_mux_stream("h264", width=width, height=height, time_base=TIME_BASE)
        except Exception:
            self.file.close()
            raise

    def close(self) -> str:
        """Write the trailer and close the file; error text or ""."""
        error = ""
        try:
            self.container.close()
        except Exception as exc:
            error = f"recording {self.path}: closing: {type(exc).__name__}: {exc}"
        try:
            self.file.close()
        except OSError as exc:
            error = error or f"recording {self.path}: closing: {type(exc).__name__}: {exc}"
        return error


def mux_into(output: LiveStream | Recording, packet: av.Packet, pts: int, dts: int) -> None:
    """Mux one encoder packet into an output (mux rebases the packet's time in place: reset it)."""
    packet.stream = output.stream
    packet.pts, packet.dts, packet.time_base = pts, dts, TIME_BASE
    output.container.mux(packet)
