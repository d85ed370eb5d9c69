"""The camera video: H.264 recording and live streams (MPEG-TS/UDP, RTP) decoded back on loopback."""

from __future__ import annotations

import io
import os
import socket
import threading
import time
from fractions import Fraction

import av
import cv2
import numpy as np
import pytest

from labdrone.telemetry import VideoCounts, VideoOptions, VideoOut, parse_video_url

W, H, FPS = 640, 360, 30.0
N_FRAMES = 60


def moving_pattern(n: int, *, width: int = W, height: int = H, seed: int = 0) -> list[np.ndarray]:
    """Grayscale frames of a textured scene panning at (1.7, 0.6) px/frame (sub-pixel steps).

    Blurred noise (sigma 4 px, std 30 levels) over a 48-px checkerboard (+-20 levels) with a
    dozen flat rectangles: edges, texture and flat areas, like a lab bench in front of the
    camera. Sub-pixel motion makes the encoder's prediction imperfect (integer motion is easy).
    """
    rng = np.random.default_rng(seed)
    big_h, big_w = height + 200, width + 300
    scene = cv2.GaussianBlur(rng.normal(0.0, 1.0, (big_h, big_w)), (0, 0), 4.0)
    scene = 128.0 + 30.0 * scene / scene.std()
    yy, xx = np.mgrid[0:big_h, 0:big_w]
    scene += 40.0 * (((xx // 48) + (yy // 48)) % 2 - 0.5)
    for _ in range(12):
        x0, y0 = int(rng.integers(0, big_w - 80)), int(rng.integers(0, big_h - 60))
        x1, y1 = x0 + int(rng.integers(20, 80)), y0 + int(rng.integers(15, 60))
        cv2.rectangle(scene, (x0, y0), (x1, y1), float(rng.integers(0, 256)), -1)
    scene = np.clip(scene, 0, 255).astype(np.float32)
    frames = []
    for i in range(n):
        shift = np.float32([[1, 0, -1.7 * i - 20], [0, 1, -0.6 * i - 20]])
        moved = cv2.warpAffine(scene, shift, (width, height), flags=cv2.INTER_LINEAR)
        frames.append(np.clip(moved + 0.5, 0, 255).astype(np.uint8))
    return frames


def luma_full_range(frame: av.VideoFrame) -> np.ndarray:
    """The decoded luma (H, W) back in full range 0..255 (the stream is BT.601 limited range)."""
    y = frame.to_ndarray(format="yuv420p")[: frame.height].astype(np.float64)
    return (y - 16.0) * (255.0 / 219.0)


def chroma_deviation(frame: av.VideoFrame) -> np.ndarray:
    """max(|U - 128|, |V - 128|) on the (H/2, W/2) chroma grid: 0 for grey, large for colour."""
    planes = frame.to_ndarray(format="yuv420p").astype(np.int32)
    h, w = frame.height, frame.width
    u = planes[h:h + h // 4].reshape(h // 2, w // 2)
    v = planes[h + h // 4:].reshape(h // 2, w // 2)
    return np.maximum(np.abs(u - 128), np.abs(v - 128))


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2))
    return 10.0 * np.log10(255.0**2 / max(mse, 1e-12))


def decode_file(path) -> tuple[list[av.VideoFrame], Fraction]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return list(container.decode(stream)), stream.time_base


def receiver() -> socket.socket:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    return rx


def drain(rx: socket.socket, into: list[bytes]) -> None:
    while True:
        try:
            into.append(rx.recv(65536))
        except BlockingIOError:
            return


def free_udp_port() -> int:
    """A loopback port nobody listens on (bound, then released)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def inline(**kw) -> VideoOptions:
    return VideoOptions(threaded=False, **kw)


def test_mp4_round_trip_frames_size_psnr_pts(tmp_path):
    """60 frames recorded to .mp4 decode back: count, size, per-frame PSNR > 30 dB, pts = t, 1 Mbit/s."""
    frames = moving_pattern(N_FRAMES)
    path = tmp_path / "flight.mp4"
    with VideoOut(inline(path=path, overlay=False), width=W, height=H) as video:
        for i, image in enumerate(frames):
            assert video.write(100.0 + i / FPS, image)
    assert video.counts == VideoCounts(written=N_FRAMES)
    decoded, time_base = decode_file(path)
    assert len(decoded) == N_FRAMES
    assert all((f.width, f.height) == (W, H) for f in decoded)
    # pts from t relative to the first frame: i/30 s (to one tick of the container's time base)
    times = np.array([float(f.pts * time_base) for f in decoded])
    np.testing.assert_allclose(times, np.arange(N_FRAMES) / FPS, atol=float(time_base) + 1e-9)
    assert np.all(np.diff(times) > 0)
    own = [psnr(luma_full_range(f), s) for f, s in zip(decoded, frames)]
    # Measured (x264 ultrafast, 0.145 bit/px): min 33.6 dB, median 34.5 dB. 30 dB leaves 3.6 dB
    # for other x264 builds; a lost BT.601 range mapping or a 1-px misregistration falls below it.
    assert min(own) > 30.0, f"PSNR per frame (dB): min {min(own):.1f}"
    # each decoded frame is its own source, not a neighbour (order, no duplicated or lost frame)
    previous = [psnr(luma_full_range(f), s) for f, s in zip(decoded[1:], frames[:-1])]
    assert max(previous) < min(own) - 3.0
    # ABR over 2 s with a 1 s VBV buffer: measured 1.12 Mbit/s; a unit slip would be x1000 off
    rate = os.path.getsize(path) * 8 / (N_FRAMES / FPS)
    assert 0.6e6 < rate < 1.4e6, f"{rate / 1e6:.2f} Mbit/s"
    # an IDR every keyframe_interval_s = 1 s: frames 0 and 30
    assert [i for i, f in enumerate(decoded) if f.key_frame] == [0, 30]


@pytest.mark.parametrize("suffix", [".mkv", ".ts"])
def test_other_recording_containers(tmp_path, suffix):
    """.mkv and .ts recordings decode to every frame, pts strictly increasing."""
    frames = moving_pattern(20)
    path = tmp_path / f"flight{suffix}"
    with VideoOut(inline(path=path), width=W, height=H) as video:
        for i, image in enumerate(frames):
            video.write(i / FPS, image, caption="inspect")
    decoded, _ = decode_file(path)
    assert len(decoded) == 20
    assert np.all(np.diff([f.pts for f in decoded]) > 0)


@pytest.mark.network
def test_mpegts_over_udp_packets_and_decoding():
    """udp:// sends 188-byte TS packets (0x47 sync, continuity +1) in <= 1316 B datagrams; they decode, a late join from the next IDR."""
    rx = receiver()
    port = rx.getsockname()[1]
    datagrams: list[bytes] = []
    sent_after: list[int] = []  # datagrams received once frame i was written
    with VideoOut(inline(url=f"udp://127.0.0.1:{port}"), width=W, height=H) as video:
        for i, image in enumerate(moving_pattern(N_FRAMES)):
            video.write(i / FPS, image, caption="inspect")
            drain(rx, datagrams)
            sent_after.append(len(datagrams))
    drain(rx, datagrams)
    rx.close()
    assert video.counts == VideoCounts(written=N_FRAMES)
    assert datagrams and all(0 < len(d) <= 1316 and len(d) % 188 == 0 for d in datagrams)
    data = b"".join(datagrams)
    packets = [data[i:i + 188] for i in range(0, len(data), 188)]
    assert all(p[0] == 0x47 for p in packets)
    last_cc: dict[int, int] = {}
    for p in packets:
        pid, has_payload, cc = ((p[1] & 0x1F) << 8) | p[2], bool(p[3] & 0x10), p[3] & 0x0F
        if has_payload:
            if pid in last_cc:
                assert cc == (last_cc[pid] + 1) % 16, f"PID {pid:#x}: continuity {last_cc[pid]} -> {cc}"
            last_cc[pid] = cc
    with av.open(io.BytesIO(data), format="mpegts") as container:
        decoded = list(container.decode(video=0))
    assert len(decoded) == N_FRAMES
    assert all((f.width, f.height) == (W, H) for f in decoded)
    assert np.all(np.diff([f.pts for f in decoded]) == 3000)  # 90 kHz / 30 fps
    # a viewer joining after frame 10 sees a picture from the next IDR on: frame 30, t = 1 s
    late = b"".join(datagrams[sent_after[10]:])
    with av.open(io.BytesIO(late), format="mpegts") as container:
        joined = list(container.decode(video=0))
    assert len(joined) == N_FRAMES - 30 and joined[0].key_frame
    assert joined[0].pts - decoded[0].pts == 30 * 3000


def depacketize_h264(payloads: list[bytes]) -> bytes:
    """RFC 6184 payloads (single NAL 1-23, STAP-A 24, FU-A 28) to an Annex-B byte stream."""
    out, start = bytearray(), b"\x00\x00\x00\x01"
    for p in payloads:
        kind = p[0] & 0x1F
        if 1 <= kind <= 23:
            out += start + p
        elif kind == 24:
            i = 1
            while i + 2 <= len(p):
                n = int.from_bytes(p[i:i + 2], "big")
                out += start + p[i + 2:i + 2 + n]
                i += 2 + n
        elif kind == 28:
            fu_header = p[1]
            if fu_header & 0x80:  # start bit: rebuild the NAL header from the FU indicator and type
                out += start + bytes([(p[0] & 0xE0) | (fu_header & 0x1F)])
            out += p[2:]
        else:
            raise AssertionError(f"unexpected RTP H.264 payload NAL type {kind}")
    return bytes(out)


@pytest.mark.network
def test_rtp_packets_follow_sdp_and_decode():
    """rtp:// sends RTP v2 with the SDP's payload type, consecutive seq, 3000-tick steps, one marker per frame; it decodes."""
    rx = receiver()
    port = rx.getsockname()[1]
    datagrams: list[bytes] = []
    with VideoOut(inline(url=f"rtp://127.0.0.1:{port}"), width=W, height=H) as video:
        for i, image in enumerate(moving_pattern(N_FRAMES)):
            video.write(i / FPS, image)
            drain(rx, datagrams)
    drain(rx, datagrams)
    rx.close()
    sdp = video.sdp
    media = next(line for line in sdp.splitlines() if line.startswith("m=video"))
    assert media.split()[1] == str(port)
    sdp_pt = int(media.split()[3])
    assert f"a=rtpmap:{sdp_pt} H264/90000" in sdp
    assert all(12 < len(d) <= 1316 for d in datagrams)
    versions = {d[0] >> 6 for d in datagrams}
    types = {d[1] & 0x7F for d in datagrams}
    assert versions == {2} and types == {sdp_pt}
    seq = np.array([int.from_bytes(d[2:4], "big") for d in datagrams])
    assert np.all(np.diff(seq) % 65536 == 1)
    stamps = np.array([int.from_bytes(d[4:8], "big") for d in datagrams], dtype=np.int64)
    markers = np.array([bool(d[1] & 0x80) for d in datagrams])
    assert markers.sum() == N_FRAMES and markers[-1]  # the last packet of each access unit
    frame_stamps = stamps[markers]
    assert np.all(np.diff(frame_stamps) % (1 << 32) == 3000)
    annexb = depacketize_h264([d[12:] for d in datagrams])  # no CSRC, no extension: 12-byte header
    assert all(d[0] & 0x3F == 0 for d in datagrams)
    decoder = av.CodecContext.create("h264", "r")
    packets = decoder.parse(annexb) + decoder.parse(None)  # None: the parser's last access unit
    decoded = [f for packet in packets for f in decoder.decode(packet)]
    decoded += decoder.decode(None)
    assert len(decoded) == N_FRAMES and (decoded[0].width, decoded[0].height) == (W, H)


@pytest.mark.network
@pytest.mark.slow
def test_ffmpeg_rtp_receiver_reads_the_sdp(tmp_path):
    """FFmpeg's own RTP demuxer, given VideoOut.sdp, decodes the stream (what ffplay/VLC would do)."""
    port = free_udp_port()
    video = VideoOut(VideoOptions(url=f"rtp://127.0.0.1:{port}", threaded=False), width=W, height=H)
    sdp_path = tmp_path / "stream.sdp"
    sdp_path.write_text(video.sdp)
    got: list[tuple[int, int]] = []
    enough = threading.Event()

    def receive() -> None:
        with av.open(str(sdp_path), options={"protocol_whitelist": "file,udp,rtp"}, timeout=5.0) as c:
            for f in c.decode(video=0):
                got.append((f.width, f.height))
                if len(got) >= 10:
                    break
        enough.set()

    thread = threading.Thread(target=receive, daemon=True)
    thread.start()
    frames = moving_pattern(30)
    deadline = time.monotonic() + 10.0  # a bound on failure, not a pace: loopback takes < 1 s
    i = 0
    while not enough.is_set() and time.monotonic() < deadline:
        video.write(i / FPS, frames[i % 30])  # FFmpeg binds the port inside av.open: keep sending
        i += 1
        enough.wait(1.0 / FPS)
    video.close()
    thread.join(5.0)
    assert len(got) >= 10 and set(got) == {(W, H)}


def test_overlay_draws_outline_and_caption(tmp_path):
    """With overlay, the outline and caption pixels differ from the source; elsewhere it is unchanged."""
    flat = np.full((H, W), 100, np.uint8)
    corners = np.array([[200.0, 100.0], [440.0, 100.0], [440.0, 260.0], [200.0, 260.0]])
    decoded = {}
    for overlay in (True, False):
        path = tmp_path / f"overlay_{overlay}.mp4"
        with VideoOut(inline(path=path, overlay=overlay), width=W, height=H) as video:
            for i in range(5):
                video.write(i / FPS, flat, corners=corners, caption="inspect oscilloscope")
        frames, _ = decode_file(path)
        decoded[overlay] = luma_full_range(frames[-1])
    with_overlay, plain = decoded[True], decoded[False]
    np.testing.assert_allclose(plain, 100.0, atol=3.0)  # a flat picture survives (quantisation)
    # green (0, 255, 0) has luma 0.587*255 = 150 > 100: the edges' midpoints (2 px lines)
    for x, y in [(320, 100), (440, 180), (320, 260), (200, 180)]:
        assert with_overlay[y - 1:y + 2, x - 1:x + 2].max() > 130, (x, y)
    assert with_overlay[0:12, 0:100].min() < 40 and with_overlay[0:12, 0:100].max() > 160  # caption box, text
    # far from outline and caption (16 px margin): the source
    np.testing.assert_allclose(with_overlay[120:240, 220:420], 100.0, atol=3.0)
    np.testing.assert_allclose(with_overlay[300:, 460:], 100.0, atol=3.0)


def test_camera_switch_is_letterboxed_and_corners_follow(tmp_path):
    """A 320x240 frame after 640x360 ones is pillarboxed into 640x360; the outline maps with the scale."""
    front = moving_pattern(10)
    bottom = cv2.resize(moving_pattern(1)[0][:, 80:560], (320, 240), interpolation=cv2.INTER_AREA)
    # a square on the bottom frame: (40..280, 30..210) px -> x 80 + 1.5 x, y 1.5 y in the stream
    corners = np.array([[40.0, 30.0], [280.0, 30.0], [280.0, 210.0], [40.0, 210.0]])
    path = tmp_path / "switch.mp4"
    with VideoOut(inline(path=path, overlay=True), width=W, height=H) as video:
        for i in range(10):
            video.write(i / FPS, front[i])
        for i in range(10, 20):
            video.write(i / FPS, bottom, corners=corners if i == 19 else None)
    frames, _ = decode_file(path)
    assert len(frames) == 20 and all((f.width, f.height) == (W, H) for f in frames)
    still = luma_full_range(frames[18])  # no outline on this one
    # black bars, 80 px either side (below the caption box's 24 rows; 2 px off the edge's ringing)
    np.testing.assert_allclose(still[24:, :78], 0.0, atol=4.0)
    np.testing.assert_allclose(still[24:, 562:], 0.0, atol=4.0)
    expected = cv2.resize(bottom, (480, 360), interpolation=cv2.INTER_LINEAR)
    assert psnr(still[24:, 82:558], expected[24:, 2:478]) > 30.0
    # the scene is grey, the outline green: look for colour. Top edge midpoint (160, 30) in the
    # bottom frame -> (80 + 1.5 * 160, 1.5 * 30) = (320, 45) in the stream, (160, 22) in chroma
    colour = chroma_deviation(frames[19])
    assert colour[21:24, 159:162].max() > 20
    assert chroma_deviation(frames[18]).max() < 6  # no outline, no colour (caption is white)
    # unscaled coordinates would have drawn at (160, 30) in the stream, (80, 15) in chroma: nothing
    assert colour[13:18, 78:83].max() < 6


@pytest.mark.parametrize(("width", "height", "overlay"), [(W, H, False), (320, 240, True)])
def test_bgr_frames_keep_colour(tmp_path, width, height, overlay):
    """A BGR frame (full size, or letterboxed with overlay) keeps its colour: red and blue halves decode to red and blue."""
    image = np.zeros((height, width, 3), np.uint8)
    image[:, : width // 2] = (0, 0, 255)  # red
    image[:, width // 2:] = (255, 0, 0)  # blue
    path = tmp_path / "colour.mp4"
    with VideoOut(inline(path=path, overlay=overlay), width=W, height=H) as video:
        for i in range(3):
            video.write(i / FPS, image)
    frames, _ = decode_file(path)
    bgr = frames[-1].to_ndarray(format="bgr24").astype(float)
    # inside both halves (320x240 spans x 80..560), away from the edge's 4:2:0 chroma bleed;
    # +-12 levels: quantisation and the BT.601 range round trip
    np.testing.assert_allclose(bgr[100:260, 120:280].mean(axis=(0, 1)), (0, 0, 255), atol=12)
    np.testing.assert_allclose(bgr[100:260, 360:520].mean(axis=(0, 1)), (255, 0, 0), atol=12)
    if width != W:
        np.testing.assert_allclose(bgr[40:, :76].mean(axis=(0, 1)), (0, 0, 0), atol=4)  # the bar


def test_timestamps_monotonic_repeats_and_bursts_skipped(tmp_path):
    """A repeated or earlier t, or one closer than 3/4 of a frame period, is skipped; pts strictly increase."""
    image = moving_pattern(1)[0]
    ts = [0.0, 0.0, 1 / 30, 0.02, 2 / 30, 2 / 30 + 0.02, 3 / 30, 3 / 30 + 0.026, 4 / 30]
    # the bound is 0.75/30 = 0.025 s after the last accepted t: 0.02 s and a repeat are skipped,
    # 3/30 + 0.026 is accepted, and then 4/30 (0.0073 s after it) is skipped
    path = tmp_path / "t.mp4"
    with VideoOut(inline(path=path), width=W, height=H) as video:
        accepted = [video.write(t, image) for t in ts]
    assert accepted == [True, False, True, False, True, False, True, True, False]
    assert video.counts == VideoCounts(written=5, skipped=4)
    frames, time_base = decode_file(path)
    times = [float(f.pts * time_base) for f in frames]
    np.testing.assert_allclose(times, [0, 1 / 30, 2 / 30, 3 / 30, 3 / 30 + 0.026], atol=float(time_base) + 1e-9)


def test_keyframes_by_time_when_frames_are_irregular(tmp_path):
    """At 5 frames/s (executive busy) the IDRs still come every 1 s, not every 30 frames."""
    image = moving_pattern(1)[0]
    path = tmp_path / "k.mp4"
    with VideoOut(inline(path=path), width=W, height=H) as video:
        for i in range(20):
            video.write(i * 0.2, image)
    frames, time_base = decode_file(path)
    key_times = [round(float(f.pts * time_base), 3) for f in frames if f.key_frame]
    assert key_times == [0.0, 1.0, 2.0, 3.0]


@pytest.mark.network
def test_no_listener_only_counts_drops(tmp_path):
    """Streaming to a port nobody listens on never raises: frames are counted dropped, the recording has all."""
    port = free_udp_port()
    path = tmp_path / "rec.mp4"
    with VideoOut(inline(url=f"udp://127.0.0.1:{port}", path=path), width=W, height=H) as video:
        for i, image in enumerate(moving_pattern(30)):
            assert video.write(i / FPS, image)
    counts = video.counts
    # a connected UDP socket gets ECONNREFUSED on the send after each ICMP port-unreachable
    assert counts.written == 30 and 0 < counts.dropped <= 30 and counts.errors == counts.dropped
    assert "ConnectionRefusedError" in video.last_error and f"udp://127.0.0.1:{port}" in video.last_error
    frames, _ = decode_file(path)
    assert len(frames) == 30


@pytest.mark.network
@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs Linux /dev/full (every write: ENOSPC)")
def test_full_disk_stops_the_recording_not_the_stream(tmp_path):
    """A recording that cannot be written (disk full) stops with one error; the stream keeps every frame."""
    path = tmp_path / "rec.mp4"
    path.symlink_to("/dev/full")
    rx = receiver()
    datagrams: list[bytes] = []
    with VideoOut(inline(url=f"udp://127.0.0.1:{rx.getsockname()[1]}", path=path), width=W, height=H) as video:
        for i, image in enumerate(moving_pattern(40)):
            assert video.write(i / FPS, image)
            drain(rx, datagrams)
    rx.close()
    assert video.counts == VideoCounts(written=40, errors=1)
    assert "recording" in video.last_error and "No space left" in video.last_error
    with av.open(io.BytesIO(b"".join(datagrams)), format="mpegts") as container:
        assert len(list(container.decode(video=0))) == 40


def test_threaded_counts_add_up(tmp_path):
    """Threaded: every accepted frame is written or counted as an overrun, and the file holds the written ones."""
    frames = moving_pattern(40)
    for queue_frames, path in [(64, tmp_path / "deep.mp4"), (1, tmp_path / "shallow.mp4")]:
        with VideoOut(VideoOptions(path=path, queue_frames=queue_frames), width=W, height=H) as video:
            for i, image in enumerate(frames):
                assert video.write(i / FPS, image)
        counts = video.counts
        assert counts.written + counts.overruns == 40 and counts.errors == 0 and counts.written >= 1
        if queue_frames == 64:
            assert counts.overruns == 0  # a queue deeper than the clip never discards
        decoded, _ = decode_file(path)
        assert len(decoded) == counts.written


def test_write_after_close_is_skipped(tmp_path):
    """close() is idempotent and later writes are skipped, not raised."""
    video = VideoOut(inline(path=tmp_path / "c.mp4"), width=W, height=H)
    video.write(0.0, moving_pattern(1)[0])
    video.close()
    video.close()
    assert not video.write(1.0, moving_pattern(1)[0])
    assert video.counts == VideoCounts(written=1, skipped=1)


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("tcp://127.0.0.1:5600", "scheme 'tcp' is not supported"),
        ("rtsp://127.0.0.1:8554/live", "scheme 'rtsp' is not supported"),
        ("127.0.0.1:5600", "is not supported"),
        ("udp://127.0.0.1", "needs a host and a port"),
        ("udp://:5600", "needs a host and a port"),
        ("udp://127.0.0.1:70000", "port must be an integer in 1..65535"),
        ("udp://127.0.0.1:5600?pkt_size=1316", "no path, query or user part"),
    ],
)
def test_bad_url_refused(url, match):
    """A bad stream URL is refused naming it and the expected form."""
    with pytest.raises(ValueError, match=match) as info:
        VideoOptions(url=url)
    assert repr(url) in str(info.value) and "udp://HOST:PORT" in str(info.value)


def test_url_forms_parsed():
    """udp/rtp URLs give scheme, host and port; IPv6 in brackets."""
    assert parse_video_url("rtp://192.168.1.10:5600").url == "rtp://192.168.1.10:5600"
    e = parse_video_url("udp://[::1]:5600")
    assert (e.scheme, e.host, e.port) == ("udp", "::1", 5600)


def test_unresolvable_host_refused():
    """A host that does not resolve is refused when the stream opens."""
    with pytest.raises(ValueError, match="cannot resolve host 'no-such-host.invalid'"):
        VideoOut(inline(url="udp://no-such-host.invalid:5600"), width=W, height=H)


def test_bad_recording_path_refused(tmp_path):
    """A recording path that cannot be written is refused naming it and what was expected."""
    cases = [
        (tmp_path / "missing" / "rec.mp4", "does not exist"),
        (tmp_path, "unknown suffix"),  # no suffix: caught by VideoOptions
        (tmp_path / "rec.avi", "unknown suffix"),
        ("/proc/labdrone_video.mp4", "cannot open for writing|not writable"),  # even root cannot
    ]
    for path, match in cases:
        with pytest.raises(ValueError, match=match) as info:
            VideoOut(inline(path=path), width=W, height=H)
        assert str(path) in str(info.value)
    folder = tmp_path / "folder.mp4"
    folder.mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        VideoOut(inline(path=folder), width=W, height=H)


def test_bad_arguments_refused(tmp_path):
    """Options, sizes and write arguments out of range are refused with the expected form."""
    with pytest.raises(ValueError, match=r"VideoOptions.fps must be a number in \[1, 120\]; got 0"):
        VideoOptions(path="a.mp4", fps=0)
    with pytest.raises(ValueError, match="VideoOptions.bitrate must be a number in"):
        VideoOptions(path="a.mp4", bitrate=1e9)
    with pytest.raises(ValueError, match="VideoOptions.queue_frames must be an integer"):
        VideoOptions(path="a.mp4", queue_frames=2.5)
    with pytest.raises(ValueError, match="expected VideoOptions.url or VideoOptions.path"):
        VideoOut(VideoOptions(), width=W, height=H)
    with pytest.raises(ValueError, match="must be even"):
        VideoOut(inline(path=tmp_path / "a.mp4"), width=641, height=360)
    with VideoOut(inline(path=tmp_path / "b.mp4"), width=W, height=H) as video:
        with pytest.raises(ValueError, match="image must be uint8"):
            video.write(0.0, np.zeros((H, W), np.float32))
        with pytest.raises(ValueError, match="image must be uint8"):
            video.write(0.0, np.zeros((H, W, 4), np.uint8))
        with pytest.raises(ValueError, match=r"corners must be \(4, 2\)"):
            video.write(0.0, np.zeros((H, W), np.uint8), corners=np.zeros((3, 2)))
        with pytest.raises(ValueError, match="t must be a finite time"):
            video.write(float("nan"), np.zeros((H, W), np.uint8))
        # lost track (corners None or NaN) draws no outline and is no error
        assert video.write(0.0, np.zeros((H, W), np.uint8), corners=np.full((4, 2), np.nan))
    assert video.counts == VideoCounts(written=1)
