"""Video of the AR.Drone 2.0 (TCP 5555): PaVE framing, stream reassembly, H.264 decode and encode.

Each frame on the stream is a PaVE header (reference/ardrone2-protocol.md, ARDroneLib
``video_encapsulation.h``) followed by ``payload_size`` bytes of H.264 Baseline in Annex-B NAL
units. The header is 64 bytes on current firmware, 68 on some: ``header_size`` says, and the
extra bytes are skipped. `PaveStreamParser` cuts a TCP byte stream into frames and resynchronises
on the next "PaVE" signature after garbage or a corrupt header (each counted). `H264Decoder`
(PyAV) starts at an intra frame (IDR, or I with its SPS/PPS), after any decode error waits
for the next one, and returns images
cropped from the encoded size (640x368) to the displayed size (640x360) in **grayscale** (the
luma plane; the simulator renders grayscale too) or BGR on request.

`H264Encoder` and `build_pave` are the drone's side, for the emulator and the tests.
"""

from __future__ import annotations

import struct
from fractions import Fraction
from dataclasses import dataclass, replace

import av
import numpy as np
from numpy.typing import NDArray

from .errors import ProtocolError

__all__ = [
    "PAVE_SIGNATURE",
    "PAVE_HEADER_SIZE",
    "CODEC_H264",
    "FRAME_IDR",
    "FRAME_I",
    "FRAME_P",
    "FRAME_HEADERS",
    "MAX_PAYLOAD_BYTES",
    "PaveHeader",
    "PaveFrame",
    "parse_pave_header",
    "build_pave",
    "PaveStreamParser",
    "H264Decoder",
    "H264Encoder",
]

PAVE_SIGNATURE = b"PaVE"
PAVE_HEADER_SIZE = 64
CODEC_H264 = 4
FRAME_IDR, FRAME_I, FRAME_P, FRAME_HEADERS = 1, 2, 3, 4
MAX_PAYLOAD_BYTES = 1 << 20  # a 640x368 Baseline frame is tens of kB; beyond this the header lies
_MAX_HEADER_SIZE = 128
_MAX_SIDE = 4096
_PAVE = struct.Struct("<4sBBHIHHHHIIBBBBIIHBBBB2sI12s")  # 64 bytes


@dataclass(frozen=True)
class PaveHeader:
    """The fields of a PaVE header that matter here (sizes in px, timestamp in ms)."""

    version: int
    codec: int
    header_size: int
    payload_size: int
    encoded_width: int
    encoded_height: int
    display_width: int
    display_height: int
    frame_number: int
    timestamp_ms: int
    frame_type: int
    stream_id: int = 0


@dataclass(frozen=True, eq=False)
class PaveFrame:
    """A header and its payload (Annex-B H.264)."""

    header: PaveHeader
    payload: bytes


def parse_pave_header(data: bytes) -> PaveHeader:
    """Parse and check a PaVE header from the first 64 bytes of ``data``.

    Raises
    ------
    ProtocolError
        Fewer than 64 bytes, no "PaVE" signature, a codec other than H.264, a header size outside
        64..128, a payload size of 0 or above `MAX_PAYLOAD_BYTES`, a zero or absurd frame size,
        a display size larger than the encoded one.
    """
    if len(data) < PAVE_HEADER_SIZE:
        raise ProtocolError(f"PaVE header: expected {PAVE_HEADER_SIZE} bytes; got {len(data)}")
    f = _PAVE.unpack_from(data, 0)
    if f[0] != PAVE_SIGNATURE:
        raise ProtocolError(f"PaVE header: signature expected b'PaVE'; got {f[0]!r}")
    h = PaveHeader(version=f[1], codec=f[2], header_size=f[3], payload_size=f[4], encoded_width=f[5],
                   encoded_height=f[6], display_width=f[7], display_height=f[8], frame_number=f[9],
                   timestamp_ms=f[10], frame_type=f[13], stream_id=f[17])
    if h.codec != CODEC_H264:
        raise ProtocolError(f"PaVE frame {h.frame_number}: codec expected {CODEC_H264} (H.264); got {h.codec}")
    if not PAVE_HEADER_SIZE <= h.header_size <= _MAX_HEADER_SIZE:
        raise ProtocolError(f"PaVE frame {h.frame_number}: header_size expected 64..{_MAX_HEADER_SIZE}; got {h.header_size}")
    if not 0 < h.payload_size <= MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"PaVE frame {h.frame_number}: payload_size expected 1..{MAX_PAYLOAD_BYTES}; got {h.payload_size}")
    if not (0 < h.encoded_width <= _MAX_SIDE and 0 < h.encoded_height <= _MAX_SIDE):
        raise ProtocolError(f"PaVE frame {h.frame_number}: encoded size {h.encoded_width}x{h.encoded_height}")
    if not (0 < h.display_width <= h.encoded_width and 0 < h.display_height <= h.encoded_height):
        raise ProtocolError(f"PaVE frame {h.frame_number}: display size {h.display_width}x{h.display_height} "
                            f"expected within the encoded {h.encoded_width}x{h.encoded_height}")
    return h


def build_pave(header: PaveHeader, payload: bytes) -> bytes:
    """Header (``header.header_size`` bytes: 64, or more with zero padding) + payload."""
    if header.header_size < PAVE_HEADER_SIZE:
        raise ValueError(f"build_pave: header_size must be >= {PAVE_HEADER_SIZE}; got {header.header_size}")
    h = replace(header, payload_size=len(payload))
    raw = _PAVE.pack(PAVE_SIGNATURE, h.version, h.codec, h.header_size, h.payload_size, h.encoded_width,
                     h.encoded_height, h.display_width, h.display_height, h.frame_number, h.timestamp_ms,
                     1, 0, h.frame_type, 0, 0, 0, h.stream_id, 1, 0, 0, 0, b"\0\0", h.payload_size, bytes(12))
    return raw + bytes(h.header_size - PAVE_HEADER_SIZE) + payload


class PaveStreamParser:
    """Cuts a TCP byte stream into PaVE frames.

    Attributes
    ----------
    frames : int
        Frames delivered.
    dropped_headers : int
        Corrupt headers (bad fields, oversized payloads) dropped; parsing resumes at the next
        signature.
    garbage_bytes : int
        Bytes skipped while looking for a signature.
    """

    def __init__(self, *, max_buffer_bytes: int = 4 * MAX_PAYLOAD_BYTES) -> None:
        self._buf = bytearray()
        self._max_buffer = max_buffer_bytes
        self.frames = 0
        self.dropped_headers = 0
        self.garbage_bytes = 0

    def feed(self, data: bytes) -> list[PaveFrame]:
        """Append ``data`` and return every frame it completes, in order."""
        self._buf += data
        out: list[PaveFrame] = []
        while True:
            start = self._buf.find(PAVE_SIGNATURE)
            if start < 0:
                keep = len(PAVE_SIGNATURE) - 1  # a signature may straddle two reads
                skipped = max(len(self._buf) - keep, 0)
                self.garbage_bytes += skipped
                del self._buf[:skipped]
                return out
            if start > 0:
                self.garbage_bytes += start
                del self._buf[:start]
            if len(self._buf) < PAVE_HEADER_SIZE:
                return out
            try:
                header = parse_pave_header(bytes(self._buf[:PAVE_HEADER_SIZE]))
            except ProtocolError:
                self.dropped_headers += 1
                del self._buf[:len(PAVE_SIGNATURE)]  # resynchronise on the next signature
                continue
            end = header.header_size + header.payload_size
            if len(self._buf) < end:
                if len(self._buf) > self._max_buffer:  # cannot happen with a valid header; be safe
                    self.dropped_headers += 1
                    del self._buf[:len(PAVE_SIGNATURE)]
                    continue
                return out
            payload = bytes(self._buf[header.header_size:end])
            del self._buf[:end]
            self.frames += 1
            out.append(PaveFrame(header, payload))


class H264Decoder:
    """H.264 decoder for PaVE payloads (PyAV / FFmpeg).

    Parameters
    ----------
    color : bool
        False (default): (H, W) uint8 grayscale images; True: (H, W, 3) uint8 BGR.

    Attributes
    ----------
    decoded, skipped_waiting_idr, errors : int
        Images produced; frames discarded before an IDR; payloads the decoder rejected.
    """

    def __init__(self, *, color: bool = False) -> None:
        self._color = color
        self._ctx: av.CodecContext | None = None
        self._size: tuple[int, int] | None = None
        self._synced = False
        self.decoded = 0
        self.skipped_waiting_idr = 0
        self.errors = 0

    def _restart(self) -> None:
        self._ctx = av.CodecContext.create("h264", "r")
        self._synced = False

    def decode(self, frame: PaveFrame) -> NDArray[np.uint8] | None:
        """The image of ``frame``, or None (waiting for an IDR, decoder delay, or an error)."""
        h = frame.header
        size = (h.encoded_width, h.encoded_height)
        if self._ctx is None or size != self._size:  # a new stream (camera switch): new SPS
            self._size = size
            self._restart()
        if not self._synced:
            # a headers-only frame (SPS/PPS) is fed whatever the state; pictures wait for an intra
            # frame (the 2.0 sends SPS/PPS in front of its IDR and I frames)
            if h.frame_type not in (FRAME_IDR, FRAME_I, FRAME_HEADERS):
                self.skipped_waiting_idr += 1
                return None
            self._synced = h.frame_type != FRAME_HEADERS
        try:
            pictures = self._ctx.decode(av.Packet(frame.payload))  # type: ignore[union-attr]
        except (av.FFmpegError, ValueError):
            self.errors += 1
            self._restart()
            return None
        if not pictures:
            return None
        pic = pictures[-1]
        image = pic.to_ndarray(format="bgr24" if self._color else "gray")
        self.decoded += 1
        return np.ascontiguousarray(image[:h.display_height, :h.display_width])


class H264Encoder:
    """H.264 Baseline encoder (libx264 through PyAV) making PaVE frames, the drone's side.

    Images are padded to a multiple of 16 rows/columns for encoding (640x360 -> 640x368, as the
    drone does); the PaVE header carries both sizes. A size change starts a new stream with an IDR.

    Parameters
    ----------
    rate_hz : float
        Nominal frame rate (for the encoder's rate control).
    gop : int
        Frames between IDRs.
    header_size : int
        PaVE header size to write (64, or 68 as some firmware does).
    first_frame_number : int
        PaVE frame number of the first frame (the drone's counter runs on across reconnections).
    """

    def __init__(self, *, rate_hz: float = 30.0, gop: int = 15, header_size: int = PAVE_HEADER_SIZE,
                 first_frame_number: int = 1) -> None:
        self._rate = max(int(round(rate_hz)), 1)
        self._gop = int(gop)
        self._header_size = header_size
        self._ctx: av.CodecContext | None = None
        self._size: tuple[int, int] | None = None
        self._frame_number = first_frame_number - 1
        self._pts = 0

    def _open(self, width: int, height: int) -> None:
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height = width, height
        ctx.pix_fmt = "yuv420p"
        ctx.time_base = Fraction(1, self._rate)
        ctx.framerate = self._rate
        ctx.gop_size = self._gop
        ctx.max_b_frames = 0
        ctx.options = {"preset": "ultrafast", "tune": "zerolatency", "profile": "baseline",
                       "x264-params": f"keyint={self._gop}:min-keyint={self._gop}:scenecut=0:repeat-headers=1"}
        ctx.open()
        self._ctx, self._size, self._pts = ctx, (width, height), 0

    @property
    def frame_number(self) -> int:
        """PaVE frame number of the last frame made (first_frame_number - 1 before the first)."""
        return self._frame_number

    def encode(self, image: NDArray[np.uint8], *, timestamp_ms: int) -> list[bytes]:
        """PaVE frames (header + payload, ready for the TCP stream) for one image.

        ``image`` is (H, W) uint8 grayscale or (H, W, 3) BGR.
        """
        if image.dtype != np.uint8 or image.ndim not in (2, 3):
            raise ValueError(f"H264Encoder.encode: expected (H, W) or (H, W, 3) uint8; got {image.shape} {image.dtype}")
        h, w = image.shape[:2]
        ew, eh = -(-w // 16) * 16, -(-h // 16) * 16
        if self._size != (ew, eh):
            self._open(ew, eh)
        pad = ((0, eh - h), (0, ew - w)) + (((0, 0),) if image.ndim == 3 else ())
        padded = np.pad(image, pad, mode="edge")
        if image.ndim == 2:
            yuv = np.full((eh * 3 // 2, ew), 128, dtype=np.uint8)  # grey chroma
            yuv[:eh] = padded
            picture = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        else:
            picture = av.VideoFrame.from_ndarray(padded, format="bgr24").reformat(format="yuv420p")
        picture.pts = self._pts
        self._pts += 1
        out = []
        for packet in self._ctx.encode(picture):  # type: ignore[union-attr]
            self._frame_number += 1
            header = PaveHeader(version=3, codec=CODEC_H264, header_size=self._header_size, payload_size=0,
                                encoded_width=ew, encoded_height=eh, display_width=w, display_height=h,
                                frame_number=self._frame_number, timestamp_ms=timestamp_ms & 0xFFFFFFFF,
                                frame_type=FRAME_IDR if packet.is_keyframe else FRAME_P)
            out.append(build_pave(header, bytes(packet)))
        return out
