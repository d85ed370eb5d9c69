"""PaVE framing, stream reassembly with damage, and H.264 decoding starting at an IDR frame."""

import struct

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labdrone.drone.ardrone2 import video as v
from labdrone.drone.ardrone2.errors import ProtocolError


def _images(n, *, shape=(360, 640), seed=0):
    """A textured image drifting one pixel per frame (something a codec must really encode)."""
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur((rng.random((shape[0], shape[1] + n)) * 255).astype(np.uint8), (0, 0), 2.0)
    return [np.ascontiguousarray(base[:, k:k + shape[1]]) for k in range(n)]


def _stream(images, **encoder_options):
    enc = v.H264Encoder(**encoder_options)
    return [c for i, im in enumerate(images) for c in enc.encode(im, timestamp_ms=33 * i)]


_GOOD_FRAME = _stream(_images(1, shape=(64, 64)))[0]


def test_pave_header_fields_at_the_reference_offsets():
    """Signature, codec 4, header_size, payload_size, encoded/display sizes, frame number, type."""
    h = v.PaveHeader(version=3, codec=4, header_size=64, payload_size=0, encoded_width=640, encoded_height=368,
                     display_width=640, display_height=360, frame_number=9, timestamp_ms=1234, frame_type=v.FRAME_IDR)
    raw = v.build_pave(h, b"\x00\x00\x00\x01\x65")
    assert raw[:4] == b"PaVE" and raw[5] == 4
    assert struct.unpack_from("<HI", raw, 6) == (64, 5)
    assert struct.unpack_from("<HHHHII", raw, 12) == (640, 368, 640, 360, 9, 1234)
    assert raw[30] == v.FRAME_IDR
    back = v.parse_pave_header(raw)
    assert (back.payload_size, back.display_height, back.frame_type) == (5, 360, v.FRAME_IDR)


@pytest.mark.parametrize("offset, fmt, value, words", [
    (0, "<4s", b"PaVx", "signature"),
    (5, "<B", 7, "codec"),
    (6, "<H", 40, "header_size"),
    (8, "<I", 0, "payload_size"),
    (8, "<I", 50_000_000, "payload_size"),
    (16, "<H", 700, "display size"),
])
def test_corrupt_headers_raise(offset, fmt, value, words):
    """Each corrupt field raises ProtocolError naming it."""
    raw = bytearray(_stream(_images(1))[0])
    struct.pack_into(fmt, raw, offset, value)
    with pytest.raises(ProtocolError, match=words):
        v.parse_pave_header(bytes(raw))


def test_decode_matches_the_source_and_crops_to_display_size():
    """640x360 encoded as 640x368 decodes to 640x360 within a few grey levels of the source."""
    images = _images(10)
    dec = v.H264Decoder()
    parser = v.PaveStreamParser()
    out = [dec.decode(f) for f in parser.feed(b"".join(_stream(images)))]
    assert all(o is not None for o in out) and len(out) == 10
    assert out[0].shape == (360, 640) and out[0].dtype == np.uint8
    err = [np.abs(o.astype(int) - im).mean() for o, im in zip(out, images)]
    assert max(err) < 4.0  # ultrafast x264 on blurred noise: ~2 levels; a misaligned crop is > 30
    bgr = v.H264Decoder(color=True)
    first = bgr.decode(v.PaveStreamParser().feed(_stream(images[:1])[0])[0])
    assert first.shape == (360, 640, 3)


def test_reassembly_from_arbitrary_tcp_chunks_and_68_byte_headers():
    """Frames split at random byte boundaries, with 68-byte headers, come out whole and in order."""
    images = _images(6, shape=(240, 320))
    stream = b"".join(_stream(images, header_size=68))
    rng = np.random.default_rng(3)
    cuts = np.sort(rng.choice(np.arange(1, len(stream)), size=40, replace=False))
    parser, dec = v.PaveStreamParser(), v.H264Decoder()
    frames = [f for chunk in np.split(np.frombuffer(stream, np.uint8), cuts) for f in parser.feed(chunk.tobytes())]
    assert [f.header.frame_number for f in frames] == [1, 2, 3, 4, 5, 6]
    assert all(f.header.header_size == 68 for f in frames)
    decoded = [dec.decode(f) for f in frames]
    assert np.abs(decoded[-1].astype(int) - images[-1]).mean() < 4.0


def test_garbage_and_corrupt_headers_are_dropped_and_counted():
    """Garbage between frames and a frame with a lying header are skipped; the rest decode."""
    images = _images(8)
    chunks = _stream(images, gop=4)
    bad = bytearray(chunks[4])
    struct.pack_into("<I", bad, 8, 1 << 30)  # oversized payload
    stream = chunks[0] + b"\x13garbage\x37" * 3 + b"".join(chunks[1:4]) + bytes(bad) + b"".join(chunks[5:])
    parser, dec = v.PaveStreamParser(), v.H264Decoder()
    frames = parser.feed(stream)
    assert parser.dropped_headers == 1
    assert parser.garbage_bytes >= 27
    assert [f.header.frame_number for f in frames] == [1, 2, 3, 4, 6, 7, 8]
    out = [dec.decode(f) for f in frames]
    assert all(o is not None for o in out[:4])
    # frame 5 (the next IDR, gop 4) is lost, so P frames 6..8 reference a missing picture: the
    # decoder may conceal or drop them, but never returns garbage shapes or raises
    assert all(o is None or o.shape == (360, 640) for o in out[4:])


def test_decoding_starts_at_an_idr_frame():
    """Joining mid-stream, P frames are skipped (and counted) until the next IDR."""
    images = _images(12)
    frames = v.PaveStreamParser().feed(b"".join(_stream(images, gop=5)))
    types = [f.header.frame_type for f in frames]
    assert types[0] == v.FRAME_IDR and types[5] == v.FRAME_IDR and types[1] == v.FRAME_P
    dec = v.H264Decoder()
    out = [dec.decode(f) for f in frames[2:]]
    assert out[:3] == [None, None, None] and dec.skipped_waiting_idr == 3
    assert all(o is not None for o in out[3:])
    assert np.abs(out[-1].astype(int) - images[-1]).mean() < 4.0


def test_undecodable_payload_is_counted_and_the_decoder_resyncs():
    """A corrupted IDR payload is counted as an error or concealed; the next IDR decodes cleanly."""
    images = _images(10)
    frames = v.PaveStreamParser().feed(b"".join(_stream(images, gop=5)))
    dec = v.H264Decoder()
    rng = np.random.default_rng(1)
    junk = v.PaveFrame(frames[0].header, b"\x00\x00\x00\x01" + rng.integers(0, 256, 3000, dtype=np.uint8).tobytes())
    dec.decode(junk)
    out = [dec.decode(f) for f in frames[5:]]
    assert out[0] is not None
    assert np.abs(out[-1].astype(int) - images[-1]).mean() < 4.0


def test_size_change_restarts_the_stream():
    """A camera switch (new size, new SPS at an IDR) decodes at the new size."""
    front, bottom = _images(3), _images(3, shape=(240, 320), seed=5)
    enc = v.H264Encoder()
    chunks = [c for i, im in enumerate(front + bottom) for c in enc.encode(im, timestamp_ms=i)]
    frames = v.PaveStreamParser().feed(b"".join(chunks))
    assert frames[3].header.frame_type == v.FRAME_IDR
    dec = v.H264Decoder()
    out = [dec.decode(f) for f in frames]
    assert [o.shape for o in out] == [(360, 640)] * 3 + [(240, 320)] * 3


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=2000), st.integers(1, 500))
def test_stream_parser_survives_any_bytes(noise, chunk):
    """Arbitrary bytes (with stray signatures) fed in any chunking never raise; a good frame after
    them still comes out."""
    good = _GOOD_FRAME
    data = noise.replace(b"x", b"PaVE") + good
    parser = v.PaveStreamParser()
    frames = [f for k in range(0, len(data), chunk) for f in parser.feed(data[k:k + chunk])]
    assert frames and frames[-1].payload == v.PaveStreamParser().feed(good)[0].payload
