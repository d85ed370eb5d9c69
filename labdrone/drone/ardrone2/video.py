"""Video of the AR.Drone 2.0 (TCP 5555): PaVE framing, stream reassembly, H.264 decode and encode.

Each frame on the stream is a PaVE header (reference/ardrone2-protocol.md, ARDroneLib
``video_encapsulation.h``) followed by ``payload_size`` bytes of H.264 Baseline in Annex-B NAL
units. The header is 64 bytes on current firmware, 68 on some: ``header_size`` says, and the
extra bytes are skipped. `PaveStreamParser` cuts a TCP byte stream into frames and resynchronises
on the next "PaVE" signature after garbage or a corrupt header (each counted). PaVE has no
checksum, so a header is checked against itself (`parse_pave_header`: the two size fields agree,
sizes fit the macroblock grid, ...) and against its payload (`check_payload`: Annex-B from the
first byte, a first slice of the header's frame type, no other frame's header inside): a single
flipped header bit loses at most that frame and never hands a mis-cut frame on. `H264Decoder`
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

from . import annexb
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
    "check_payload",
    "build_pave",
    "PaveStreamParser",
    "H264Decoder",
    "H264Encoder",
]

PAVE_SIGNATURE = b"PaVE"
PAVE_HEADER_SIZE = 64
CODEC_H264 = 4
FRAME_IDR, FRAME_I, FRAME_P, FRAME_HEADERS = 1, 2, 3, 4
_TYPE_NAMES = {FRAME_IDR: "IDR", FRAME_I: "I", FRAME_P: "P", FRAME_HEADERS: "headers"}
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
    """A header and its payload (Annex-B H.264); ``stream_offset``: where its header starts in the
    bytes fed to the parser (-1 if not from a parser)."""

    header: PaveHeader
    payload: bytes
    stream_offset: int = -1


def _ceil16(n: int) -> int:
    return -(-n // 16) * 16


def parse_pave_header(data: bytes, *, max_payload_bytes: int = MAX_PAYLOAD_BYTES) -> PaveHeader:
    """Parse and check a PaVE header from the first 64 bytes of ``data``.

    PaVE has no header checksum, so the fields are checked against each other: the two size
    fields (offsets 8 and 48) must agree; the encoded size must be the display size rounded up to
    whole macroblocks (16 px; 640x360 -> 640x368) with display sides a multiple of 8 (the 2.0's
    640x360 and 1280x720, the bottom camera's 320x240); the header size a multiple of 4; chunk and slice
    indices below their totals. A single flipped bit in any of these fields breaks one of the
    rules (tests/ardrone2/test_video_fuzz.py).

    Raises
    ------
    ProtocolError
        Fewer than 64 bytes, no "PaVE" signature, a codec other than H.264, a header size outside
        64..128 or not a multiple of 4, size fields that disagree, a payload size of 0 or above
        ``max_payload_bytes``, an unknown frame type, a chunk or slice index past its total, an
        encoded or display size breaking the rules above.
    """
    if len(data) < PAVE_HEADER_SIZE:
        raise ProtocolError(f"PaVE header: expected {PAVE_HEADER_SIZE} bytes; got {len(data)}")
    f = _PAVE.unpack_from(data, 0)
    if f[0] != PAVE_SIGNATURE:
        raise ProtocolError(f"PaVE header: signature expected b'PaVE'; got {f[0]!r}")
    h = PaveHeader(version=f[1], codec=f[2], header_size=f[3], payload_size=f[4], encoded_width=f[5],
                   encoded_height=f[6], display_width=f[7], display_height=f[8], frame_number=f[9],
                   timestamp_ms=f[10], frame_type=f[13], stream_id=f[17])
    where = f"PaVE frame {h.frame_number}"
    if h.codec != CODEC_H264:
        raise ProtocolError(f"{where}: codec (offset 5) expected {CODEC_H264} (H.264); got {h.codec}")
    if not (PAVE_HEADER_SIZE <= h.header_size <= _MAX_HEADER_SIZE and h.header_size % 4 == 0):
        raise ProtocolError(f"{where}: header_size (offset 6) expected a multiple of 4 in 64..{_MAX_HEADER_SIZE}; "
                            f"got {h.header_size}")
    advertised = f[23]
    if h.payload_size != advertised:
        raise ProtocolError(f"{where}: payload_size (offset 8) {h.payload_size} disagrees with the advertised "
                            f"size (offset 48) {advertised}")
    if not 0 < h.payload_size <= max_payload_bytes:
        raise ProtocolError(f"{where}: payload_size (offset 8) expected 1..{max_payload_bytes}; got {h.payload_size}")
    if h.frame_type not in (FRAME_IDR, FRAME_I, FRAME_P, FRAME_HEADERS):
        raise ProtocolError(f"{where}: frame_type (offset 30) expected 1 (IDR), 2 (I), 3 (P) or 4 (headers); "
                            f"got {h.frame_type}")
    total_chunks, chunk_index, total_slices, slice_index = f[11], f[12], f[18], f[19]
    if chunk_index >= max(total_chunks, 1) or slice_index >= max(total_slices, 1):
        raise ProtocolError(f"{where}: chunk {chunk_index} of {total_chunks} (offsets 28-29), slice {slice_index} "
                            f"of {total_slices} (offsets 42-43): an index expected below its total")
    ew, eh, dw, dh = h.encoded_width, h.encoded_height, h.display_width, h.display_height
    if not (0 < ew <= _MAX_SIDE and 0 < eh <= _MAX_SIDE and ew % 16 == 0 and eh % 16 == 0):
        raise ProtocolError(f"{where}: encoded size (offsets 12-15) {ew}x{eh}; expected multiples of 16 "
                            f"up to {_MAX_SIDE}")
    if not (0 < dw <= ew and 0 < dh <= eh):
        raise ProtocolError(f"{where}: display size (offsets 16-19) {dw}x{dh} expected within the encoded {ew}x{eh}")
    if dw % 8 or dh % 8 or (_ceil16(dw), _ceil16(dh)) != (ew, eh):
        raise ProtocolError(f"{where}: display size (offsets 16-19) {dw}x{dh}; expected multiples of 8 that "
                            f"round up to the encoded {ew}x{eh} by whole macroblocks")
    return h


def check_payload(header: PaveHeader, payload: bytes) -> None:
    """Check that ``payload`` is what ``header`` says: Annex-B from its first byte, and a first
    slice of the header's frame type (IDR: an IDR slice; I: an intra slice; P: a non-intra slice
    of a non-IDR picture; headers: no slice).

    A header whose ``header_size`` is off by a few bytes cuts the payload elsewhere, a frame type
    flipped (P marked IDR) would start the decoder on a P frame, and a frame cut short is filled up
    by the frames behind it (its payload then holds their valid PaVE headers): all fail here.

    Raises
    ------
    ProtocolError
        Naming the frame, what was expected and what the payload holds.
    """
    where = f"PaVE frame {header.frame_number}"
    if not annexb.starts_with_start_code(payload):
        raise ProtocolError(f"{where}: payload expected to start with an Annex-B start code (00 00 01); "
                            f"got {payload[:4].hex(' ')} (header_size {header.header_size} wrong?)")
    first = annexb.first_slice(payload)
    t = header.frame_type
    if t == FRAME_HEADERS:
        ok = first is None
    elif first is None:
        ok = False
    elif t == FRAME_IDR:
        ok = first[0] == annexb.NAL_IDR
    elif t == FRAME_I:
        ok = first[1] in (annexb.SLICE_I, annexb.SLICE_SI)
    else:
        ok = first[0] == annexb.NAL_SLICE and first[1] not in (annexb.SLICE_I, annexb.SLICE_SI)
    if not ok:
        found = "no slice" if first is None else f"a first slice of NAL type {first[0]}, slice type {first[1]}"
        raise ProtocolError(f"{where}: frame_type {t} ({_TYPE_NAMES[t]}) but the payload holds {found}")
    at = payload.find(PAVE_SIGNATURE)
    while at >= 0:
        try:
            inner = parse_pave_header(payload[at:at + PAVE_HEADER_SIZE])
        except ProtocolError:
            at = payload.find(PAVE_SIGNATURE, at + 1)
            continue
        raise ProtocolError(f"{where}: payload holds the PaVE header of frame {inner.frame_number} at its byte "
                            f"{at}: the frame was cut short and the next one filled it")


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

    A frame is handed out when its header passes `parse_pave_header` and its payload
    `check_payload`; anything else is dropped and counted and parsing resumes at the next "PaVE"
    signature after the one that failed, so a damaged header loses its own frame and no other.
    A frame is delivered as soon as its last byte arrives (no look-ahead, no added latency).

    Parameters
    ----------
    max_payload_bytes : int
        Largest payload accepted. A header claiming more is dropped at once instead of buffering
        that many bytes (which would swallow every frame behind it): this bounds the buffer to one
        header and one payload.

    Attributes
    ----------
    frames : int
        Frames delivered.
    dropped_headers : int
        Frames dropped: a corrupt header, or a payload that is not what its header says.
    oversized : int
        Of `dropped_headers`, those claiming a payload above ``max_payload_bytes``.
    garbage_bytes : int
        Bytes skipped while looking for a signature.
    last_error : str
        Why the last frame was dropped ("" if none was).
    """

    def __init__(self, *, max_payload_bytes: int = MAX_PAYLOAD_BYTES) -> None:
        if not (isinstance(max_payload_bytes, int) and max_payload_bytes > 0):
            raise ValueError(f"PaveStreamParser: max_payload_bytes must be an integer > 0; got {max_payload_bytes!r}")
        self._buf = bytearray()
        self._max_payload = max_payload_bytes
        self._offset = 0  # stream offset of self._buf[0]
        self.frames = 0
        self.dropped_headers = 0
        self.oversized = 0
        self.garbage_bytes = 0
        self.last_error = ""

    @property
    def buffered_bytes(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def _consume(self, n: int) -> None:
        del self._buf[:n]
        self._offset += n

    def _drop(self, exc: ProtocolError) -> None:
        self.dropped_headers += 1
        self.last_error = f"byte {self._offset}: {exc}"
        self._consume(len(PAVE_SIGNATURE))  # resynchronise on the next signature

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
                self._consume(skipped)
                return out
            if start > 0:
                self.garbage_bytes += start
                self._consume(start)
            if len(self._buf) < PAVE_HEADER_SIZE:
                return out
            head = bytes(self._buf[:PAVE_HEADER_SIZE])
            try:
                header = parse_pave_header(head, max_payload_bytes=self._max_payload)
            except ProtocolError as exc:
                if _PAVE.unpack_from(head, 0)[4] > self._max_payload:
                    self.oversized += 1
                self._drop(exc)
                continue
            end = header.header_size + header.payload_size
            if len(self._buf) < end:
                return out
            payload = bytes(self._buf[header.header_size:end])
            try:
                check_payload(header, payload)
            except ProtocolError as exc:
                self._drop(exc)
                continue
            out.append(PaveFrame(header, payload, self._offset))
            self._consume(end)
            self.frames += 1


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
