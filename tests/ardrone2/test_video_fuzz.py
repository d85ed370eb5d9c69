"""PaVE stream parser under single-bit header damage: a flip loses at most its own frame, and
every frame handed to the decoder is an original frame.

What `flip_trials` measures, per trial (one bit flipped in the header of one frame of a stream of
frames from the emulator's encoder, the stream fed in random TCP-sized chunks):

- lost: original frames the parser did not deliver; "other" excludes the corrupted frame;
- bogus: delivered frames whose payload is not byte-identical to an original frame's, or whose
  decoding fields (codec, header_size, payload_size, encoded and display size, frame_type)
  differ from that original's, or that come out of order;
- metadata: the corrupted frame delivered with its true payload and decoding fields but a flipped
  field the decoder never reads and no rule can check (version, frame_number, timestamp,
  stream_id, stream position, control, reserved bytes): PaVE has no header checksum.

A flip in a byte of the signature or of a decoding field (offsets 0-19, 30, 48-51: signature,
version excepted, codec, header_size, the two payload sizes, encoded and display sizes,
frame_type) always loses the corrupted frame.
"""

import collections

import cv2
import numpy as np
import pytest

from labdrone.drone.ardrone2 import video as v

CHECKED_BYTES = frozenset(range(0, 4)) | frozenset(range(5, 20)) | {30} | frozenset(range(48, 52))
DECODING_FIELDS = ("codec", "header_size", "payload_size", "encoded_width", "encoded_height",
                   "display_width", "display_height", "frame_type")
METADATA_FIELDS = ("version", "frame_number", "timestamp_ms", "stream_id")


def emulator_frames(n=20, *, gop=5, header_size=64, shape=(360, 640), seed=0):
    """PaVE frames as the emulator makes them (its H264Encoder), of a drifting textured image."""
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur((rng.random((shape[0], shape[1] + n)) * 255).astype(np.uint8), (0, 0), 2.0)
    enc = v.H264Encoder(gop=gop, header_size=header_size)
    return [c for k in range(n) for c in enc.encode(np.ascontiguousarray(base[:, k:k + shape[1]]),
                                                    timestamp_ms=33 * k)]


def flip_trials(frames, *, trials, seed, module=v):
    """Run ``trials`` single-bit header flips through ``module.PaveStreamParser``; counts (above)."""
    rng = np.random.default_rng(seed)
    refs = [module.PaveStreamParser().feed(f)[0] for f in frames]
    index = {r.payload: i for i, r in enumerate(refs)}
    starts = np.cumsum([0] + [len(f) for f in frames])
    stream = b"".join(frames)
    c = collections.Counter(trials=trials)
    for _ in range(trials):
        k = int(rng.integers(len(frames)))
        bit = int(rng.integers(8 * refs[k].header.header_size))
        damaged = bytearray(stream)
        damaged[starts[k] + bit // 8] ^= 1 << (bit % 8)
        cuts = np.sort(rng.choice(np.arange(1, len(damaged)), size=len(frames) * 3, replace=False))
        parser = module.PaveStreamParser()
        out = [f for part in np.split(np.frombuffer(bytes(damaged), np.uint8), cuts) for f in parser.feed(part.tobytes())]
        seen, last, bogus = set(), -1, 0
        for f in out:
            i = index.get(f.payload)
            if (i is None or i <= last
                    or any(getattr(f.header, a) != getattr(refs[i].header, a) for a in DECODING_FIELDS)):
                bogus += 1
                continue
            if i == k and any(getattr(f.header, a) != getattr(refs[i].header, a) for a in METADATA_FIELDS):
                c["corrupted_delivered_with_flipped_metadata"] += 1
            elif i == k:
                c["corrupted_delivered_intact"] += 1
            seen.add(i)
            last = i
        lost_other = len(set(range(len(frames))) - seen - {k})
        c["corrupted_frame_lost"] += k not in seen
        c["checked_byte_flips"] += bit // 8 in CHECKED_BYTES
        c["checked_byte_flips_delivered"] += bit // 8 in CHECKED_BYTES and k in seen
        c["other_frames_lost"] += lost_other
        c["trials_losing_other_frames"] += lost_other > 0
        c["bogus_frames_delivered"] += bogus
        c["trials_delivering_bogus"] += bogus > 0
    return dict(c)


@pytest.mark.parametrize("header_size, trials, seed", [(64, 1000, 14), (68, 300, 15)])
def test_a_flipped_header_bit_loses_at_most_its_frame_and_delivers_nothing_bogus(header_size, trials, seed):
    """1000 seeded single-bit flips in 64-byte headers (300 in 68-byte ones): no other frame is
    lost, no bogus frame is delivered; most flips drop the corrupted frame."""
    frames = emulator_frames(header_size=header_size)
    assert len(frames) == 20 and [f[30] for f in frames[:6]] == [1, 3, 3, 3, 3, 1]  # IDR every 5
    c = flip_trials(frames, trials=trials, seed=seed)
    assert c["other_frames_lost"] == 0, c
    assert c["bogus_frames_delivered"] == 0, c
    assert c["checked_byte_flips_delivered"] == 0, c
    assert c["checked_byte_flips"] > trials // 4  # 24 of the 64 header bytes are checked
    assert c["corrupted_frame_lost"] + c.get("corrupted_delivered_intact", 0) \
        + c.get("corrupted_delivered_with_flipped_metadata", 0) == trials


def test_oversized_claim_is_dropped_at_once_not_buffered():
    """Both size fields claiming 2 MiB: the header is dropped (counted as oversized) without waiting
    for 2 MiB, and the next frame comes out; a parser with a 5000-byte limit drops a larger frame."""
    frames = emulator_frames(4, gop=2)
    bad = bytearray(frames[1])
    for offset in (8, 48):
        bad[offset:offset + 4] = (2 << 20).to_bytes(4, "little")
    parser = v.PaveStreamParser()
    out = parser.feed(frames[0] + bytes(bad) + frames[2])
    assert [f.header.frame_number for f in out] == [1, 3]
    assert (parser.oversized, parser.dropped_headers) == (1, 1)
    assert parser.buffered_bytes < 4
    assert "payload_size" in parser.last_error
    big = max(frames, key=len)
    small = v.PaveStreamParser(max_payload_bytes=len(big) - 65)
    assert small.feed(big) == [] and small.oversized == 1


def test_a_header_size_off_by_four_or_a_lying_frame_type_is_caught_by_the_payload():
    """header_size 64 -> 68 (one bit) cuts the payload 4 bytes late; a P frame marked IDR: both
    are dropped, and the frames around them come out."""
    frames = emulator_frames(6, gop=5)
    shifted = bytearray(frames[1])
    shifted[6] ^= 0x04  # 64 -> 68
    lying = bytearray(frames[2])
    lying[30] = v.FRAME_IDR  # a P frame claiming to be an IDR
    parser = v.PaveStreamParser()
    out = parser.feed(frames[0] + bytes(shifted) + bytes(lying) + b"".join(frames[3:]))
    assert [f.header.frame_number for f in out] == [1, 4, 5, 6]
    assert parser.dropped_headers == 2 and "frame_type 1" in parser.last_error


def test_a_frame_cut_short_is_dropped_not_filled_up_by_the_next_ones():
    """An IDR frame cut after 40 payload bytes and followed by another IDR: the parser would
    complete it with the next frames' bytes; it holds their PaVE headers, so it is dropped and the
    frames behind it come out whole."""
    frames = emulator_frames(12, gop=5)
    assert frames[5][30] == v.FRAME_IDR
    parser = v.PaveStreamParser()
    out = parser.feed(b"".join(frames[:4]) + frames[0][:64 + 40] + b"".join(frames[5:]))
    assert [f.header.frame_number for f in out] == [1, 2, 3, 4] + list(range(6, 13))
    assert parser.dropped_headers == 1 and "cut short" in parser.last_error
