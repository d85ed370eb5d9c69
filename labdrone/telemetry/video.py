"""The camera video the student watches: one H.264 encoder feeding a live stream and a recording.

The executive hands `VideoOut.write` the newest camera frame each tick; with ``overlay`` the
tracked outline and a caption line (stage, time) are drawn on a BGR copy. Every frame is
scaled and letterboxed to the stream's fixed size (a camera switch changes the source size, not
the stream's) and encoded once by libx264 (``preset=ultrafast``, ``tune=zerolatency``: no
B-frames, no look-ahead, so a frame leaves as soon as it is encoded; yuv420p, Constrained
Baseline, an IDR with SPS/PPS at least every ``keyframe_interval_s`` so a viewer that joins late
starts within that time). The packets go to both outputs.

Live stream (``url``), sent from a UDP socket `VideoOut` owns, non-blocking:

- ``udp://HOST:PORT``: MPEG-TS over UDP, seven 188-byte TS packets per datagram.
  ``ffplay udp://0.0.0.0:5600`` or VLC "Open Network Stream" ``udp://@:5600`` on the receiving
  machine; in QGroundControl, Video Source "MPEG-TS Video Stream" with UDP URL ``0.0.0.0:5600``.
- ``rtp://HOST:PORT``: RTP H.264 (RFC 6184, packetization-mode 1: single NAL units and FU-A
  fragments, dynamic payload type 96, 90 kHz clock, no RTCP). This is what QGroundControl
  expects with Application Settings > General > Video > Source "UDP h.264 Video Stream" and
  "UDP URL" ``0.0.0.0:5600`` (the default); send to the QGC machine's address, port 5600.
  Players that need a session description read `VideoOut.sdp` saved to a file
  (``ffplay -protocol_whitelist file,udp,rtp stream.sdp``).

A network error while streaming never raises into the flight loop: the frame's remaining
datagrams are discarded and the frame counted as dropped (`VideoCounts`); the recording goes on.
The viewer's picture then shows errors until the next IDR (at most ``keyframe_interval_s``).
A receiver that is not listening makes every other send fail with ECONNREFUSED on a connected
UDP socket: those frames are counted, not fatal, and the stream resumes when a viewer starts.

Recording (``path``): ``.mp4`` (fragmented at every keyframe: a crash loses at most the last
fragment, ~``keyframe_interval_s``), ``.mkv`` or ``.ts``.

The stream's socket and packetisation, the recording file and the URL/path checks live in
``labdrone.telemetry.video_outputs``; this module re-exports its public names.

Presentation timestamps come from ``t`` (the executive clock, s) on the 90 kHz clock of MPEG-TS
and RTP, relative to the first frame; a frame less than 3/4 of a frame period (1/``fps``) after
the last accepted one is skipped, so timestamps are strictly increasing and the rate never
exceeds ``fps``.

By default (``threaded``) `write` only validates and copies the image into a short queue, and a
worker thread composes, encodes and sends (OpenCV and libx264 release the GIL); when the worker
falls behind, the oldest queued frame is discarded (an overrun). ``threaded=False`` does all of
it inside `write`: deterministic, for tests and benchmarks.

Costs (``benchmarks/bench_video.py``, 640x360 at 1 Mbit/s, one thread, 2 shared vCPUs under
load): 2.8-3.3 ms of CPU per frame, ~2.2 of them libx264, ~0.5 the letterbox, overlay and
BT.601 conversion; 9-12 % of one core at 30 fps (half at ``fps=15``). Threaded, `write` costs
the tick thread ~0.05 ms (validation and a copy).
"""

from __future__ import annotations

import math
import os
import threading
from collections import deque
from dataclasses import dataclass, replace
from fractions import Fraction

import av
import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.telemetry.video_outputs import (
    CLOCK_HZ,
    RECORDING_FORMATS,
    STREAM_SCHEMES,
    TIME_BASE,
    TS_PACKET_BYTES,
    LiveStream,
    Recording,
    VideoEndpoint,
    check_recording_path,
    check_recording_suffix,
    mux_into,
    parse_video_url,
)

__all__ = [
    "STREAM_SCHEMES",
    "RECORDING_FORMATS",
    "TS_PACKET_BYTES",
    "VideoEndpoint",
    "VideoOptions",
    "VideoCounts",
    "VideoOut",
    "parse_video_url",
    "check_recording_path",
    "check_frame_image",
    "check_corners",
]

_MIN_PERIOD_FRACTION = 0.75  # of 1/fps: closer frames are skipped (duplicates, faster than fps)
_OUTLINE_BGR = (0, 255, 0)
_TEXT_BGR = (255, 255, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
# full-range luma (0..255) -> BT.601 limited range (16..235), what OpenCV's BGR->I420 also makes
_LIMITED_LUMA = np.round(16.0 + np.arange(256) * (219.0 / 255.0)).astype(np.uint8)


def _check_range(name: str, value: float, lo: float, hi: float, *, integer: bool = False) -> None:
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi) or (integer and v != int(v)):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"VideoOptions.{name} must be {kind} in [{lo:g}, {hi:g}]; got {value!r}")


def check_frame_image(image: NDArray[np.uint8], *, where: str = "VideoOut.write") -> NDArray[np.uint8]:
    """A camera image as given by the drones: uint8 (H, W) grayscale or (H, W, 3) BGR, H, W >= 2."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3) \
            or min(image.shape[:2]) < 2:
        raise ValueError(f"{where}: image must be uint8 (H, W) or (H, W, 3) with H, W >= 2; "
                         f"got {image.dtype} {image.shape}")
    return image


def check_corners(corners: NDArray[np.float64] | None, *, where: str = "VideoOut.write") -> NDArray[np.float64] | None:
    """A (4, 2) outline in px as float64, or None when None or not finite (a lost track)."""
    if corners is None:
        return None
    c = np.asarray(corners, dtype=np.float64)
    if c.shape != (4, 2):
        raise ValueError(f"{where}: corners must be (4, 2) px (TrackResult.corners_px); got shape {c.shape}")
    return c if np.all(np.isfinite(c)) else None


@dataclass(frozen=True)
class VideoOptions:
    """What `VideoOut` makes.

    Parameters
    ----------
    url : str or None
        Live stream, ``udp://HOST:PORT`` (MPEG-TS) or ``rtp://HOST:PORT`` (RTP H.264; QGC's "UDP
        h.264 Video Stream" listens on port 5600); None for no stream.
    path : str, Path or None
        Recording file (``.mp4``, ``.mkv``, ``.ts``); None for no recording.
    fps : float
        Frame rate (Hz): the encoder's rate control and the highest rate written.
    bitrate : int
        Target bit rate (bit/s); also the VBV peak rate, with a one-second buffer.
    overlay : bool
        Draw the tracked outline and the caption line.
    keyframe_interval_s : float
        Longest time between IDR frames (s): how long a late viewer waits for a picture.
    threaded : bool
        Encode and send on a worker thread (`write` only queues), or inside `write`.
    queue_frames : int
        Frames the worker may have queued before the oldest is discarded (threaded only).
    encoder_threads : int
        libx264 threads (1: one core's share, the rest is for the flight).
    datagram_bytes : int
        Largest UDP payload (B): 1316 = 7 TS packets, under a 1500-byte Ethernet MTU; RTP packets
        (12-byte header included) are no longer either.
    payload_type : int
        RTP dynamic payload type (96..127).
    """

    url: str | None = None
    path: str | os.PathLike | None = None
    fps: float = 30.0
    bitrate: int = 1_000_000
    overlay: bool = True
    keyframe_interval_s: float = 1.0
    threaded: bool = True
    queue_frames: int = 3
    encoder_threads: int = 1
    datagram_bytes: int = 7 * TS_PACKET_BYTES
    payload_type: int = 96

    def __post_init__(self) -> None:
        if self.url is not None:
            parse_video_url(self.url)
        if self.path is not None:
            check_recording_suffix(self.path)
        _check_range("fps", self.fps, 1.0, 120.0)
        _check_range("bitrate", self.bitrate, 50_000, 50_000_000)
        _check_range("keyframe_interval_s", self.keyframe_interval_s, 0.1, 10.0)
        _check_range("queue_frames", self.queue_frames, 1, 120, integer=True)
        _check_range("encoder_threads", self.encoder_threads, 1, 16, integer=True)
        _check_range("datagram_bytes", self.datagram_bytes, TS_PACKET_BYTES, 65_000, integer=True)
        _check_range("payload_type", self.payload_type, 96, 127, integer=True)


@dataclass(frozen=True)
class VideoCounts:
    """What happened to the frames given to `VideoOut.write`.

    Attributes
    ----------
    written : int
        Frames encoded (each is in the recording, when one is set and working).
    dropped : int
        Encoded frames that did not (fully) reach the live stream: a send failed.
    errors : int
        Failures met: a failed send (at most one per frame), encode or recording write.
    skipped : int
        Frames not encoded by design: less than 3/4 of a frame period after the last accepted
        one (a repeated frame, faster than ``fps``), or given after `VideoOut.close`.
    overruns : int
        Accepted frames discarded unencoded because the worker thread was behind.
    """

    written: int = 0
    dropped: int = 0
    errors: int = 0
    skipped: int = 0
    overruns: int = 0


@dataclass(frozen=True)
class _Fit:
    """Letterbox of a (w, h) source in the stream: scaled to (nw, nh) at offset (x0, y0) px."""

    nw: int
    nh: int
    x0: int
    y0: int
    same: bool


def _fit(w: int, h: int, width: int, height: int) -> _Fit:
    s = min(width / w, height / h)
    nw, nh = min(width, max(1, round(w * s))), min(height, max(1, round(h * s)))
    return _Fit(nw, nh, (width - nw) // 2, (height - nh) // 2, (nw, nh) == (w, h) == (width, height))


@dataclass(frozen=True)
class _Job:
    t: float
    image: NDArray[np.uint8]
    corners: NDArray[np.float64] | None
    caption: str



class VideoOut:
    """The camera video: letterbox, overlay, H.264 encode, live stream and/or recording.

    Parameters
    ----------
    options : VideoOptions
        At least one of ``url`` and ``path``.
    width, height : int
        The stream's fixed size (px), even (yuv420p); 640x360 is the AR.Drone 2.0 front camera.

    Raises
    ------
    ValueError
        Neither output set, an odd or out-of-range size, an unresolvable stream host, or a
        recording path that cannot be written (`check_recording_path`).

    Examples
    --------
    In the tick loop, on each new frame (``frame.seq`` changed), with the tick time:

    >>> video = VideoOut(VideoOptions(url="rtp://192.168.1.20:5600", path="record/camera.mp4"),
    ...                  width=640, height=360)  # doctest: +SKIP
    >>> video.write(now, frame.image, corners=track.corners_px, caption=stage)  # doctest: +SKIP
    >>> video.close()  # at the end of the flight; video.sdp for players that need it  # doctest: +SKIP
    """

    def __init__(self, options: VideoOptions, *, width: int, height: int) -> None:
        if not isinstance(options, VideoOptions):
            raise ValueError(f"VideoOut: expected VideoOptions; got {type(options).__name__}")
        if options.url is None and options.path is None:
            raise ValueError("VideoOut: expected VideoOptions.url or VideoOptions.path (or both); got neither")
        w, h = int(width), int(height)
        if not (16 <= w <= 4096 and 16 <= h <= 4096 and w % 2 == 0 and h % 2 == 0):
            raise ValueError(f"VideoOut: width and height must be even, in 16..4096 px; got {width}x{height}")
        self.options = options
        self.width, self.height = w, h
        self.endpoint = parse_video_url(options.url) if options.url is not None else None
        self.path = check_recording_path(options.path) if options.path is not None else None
        self._min_dt = _MIN_PERIOD_FRACTION / options.fps
        self._counts = VideoCounts()
        self._last_error = ""
        self._lock = threading.Condition()
        self._queue: deque[_Job] = deque()
        self._closed = False
        self._t_last: float | None = None
        # encode side (the worker thread's, or write's when not threaded)
        self._t0: float | None = None
        self._t_key: float | None = None
        self._fits: dict[tuple[int, int], _Fit] = {}
        self._bgr = np.zeros((h, w, 3), np.uint8)
        self._yuv = np.full((h * 3 // 2, w), 128, np.uint8)
        self._text_scale = h / 720.0
        self._text_thickness = 1 if h < 540 else 2
        self._encoder = self._open_encoder()
        self._recording = Recording(self.path, w, h) if self.path is not None else None
        self._live: LiveStream | None = None
        if self.endpoint is not None:
            try:
                self._live = LiveStream(self.endpoint, options, w, h)
            except BaseException:
                self._close_recording()
                raise
        self._worker: threading.Thread | None = None
        if options.threaded:
            self._worker = threading.Thread(target=self._run, name="labdrone-video", daemon=True)
            self._worker.start()

    # ---------------------------------------------------------------- caller side

    @property
    def counts(self) -> VideoCounts:
        """Snapshot of the frame counts."""
        with self._lock:
            return self._counts

    @property
    def last_error(self) -> str:
        """The latest failure met (send, encode, recording), "" when none."""
        with self._lock:
            return self._last_error

    @property
    def sdp(self) -> str | None:
        """Session description of the RTP stream (RFC 4566; H.264 payload format RFC 6184 §8.2),
        to save as ``.sdp`` for ffplay/VLC; None when the stream is not RTP."""
        e, pt = self.endpoint, self.options.payload_type
        if e is None or e.scheme != "rtp":
            return None
        ip = "IP6" if ":" in e.host else "IP4"
        return (f"v=0\r\no=- 0 0 IN {ip} {e.host}\r\ns=LabDrone camera\r\nc=IN {ip} {e.host}\r\nt=0 0\r\n"
                f"m=video {e.port} RTP/AVP {pt}\r\na=rtpmap:{pt} H264/{CLOCK_HZ}\r\n"
                f"a=fmtp:{pt} packetization-mode=1\r\n")

    def write(self, t: float, image: NDArray[np.uint8], *, corners: NDArray[np.float64] | None = None,
              caption: str = "") -> bool:
        """Give one camera frame; True when it was accepted (queued or encoded).

        Parameters
        ----------
        t : float
            Presentation time on the executive clock (s); frames closer than 3/4 of a frame
            period to the last accepted one are skipped.
        image : ndarray
            uint8, (H, W) grayscale or (H, W, 3) BGR, any size (letterboxed to the stream's).
        corners : ndarray (4, 2) or None
            Tracked outline in ``image`` pixels (`TrackResult.corners_px`); not drawn when None
            or not finite.
        caption : str
            The caption line's text (e.g. the stage); the time ``t`` is appended.

        Raises
        ------
        ValueError
            A non-finite ``t``, an image of another type or shape, corners not (4, 2). Failures
            of encoding or sending never raise: they are counted (`counts`, `last_error`).
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"VideoOut.write: t must be a finite time in s; got {t!r}")
        image = check_frame_image(image)
        corners = check_corners(corners)
        with self._lock:
            if self._closed or (self._t_last is not None and t < self._t_last + self._min_dt):
                self._count(skipped=1)
                return False
            self._t_last = t
            if self._worker is not None:
                job = _Job(t, image.copy(), None if corners is None else corners.copy(), str(caption))
                if len(self._queue) >= self.options.queue_frames:
                    self._queue.popleft()
                    self._count(overruns=1)
                self._queue.append(job)
                self._lock.notify()
                return True
        self._encode(_Job(t, image, corners, str(caption)))
        return True

    def close(self) -> None:
        """Encode what is queued, flush the encoder, finish both outputs. Later writes are skipped."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._lock.notify()
        if self._worker is not None:
            self._worker.join()
        else:
            self._finish()

    def __enter__(self) -> VideoOut:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------- encode side

    def _count(self, *, error: str = "", **increments: int) -> None:
        """Add to the counts; the caller holds ``self._lock``."""
        if error:
            self._last_error = error
        self._counts = replace(self._counts, **{k: getattr(self._counts, k) + v for k, v in increments.items()})

    def _record(self, error: str = "", **increments: int) -> None:
        with self._lock:
            self._count(error=error, **increments)

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._closed:
                    self._lock.wait()
                if not self._queue:
                    break
                job = self._queue.popleft()
            self._encode(job)
        self._finish()

    def _open_encoder(self) -> av.CodecContext:
        o = self.options
        keyint = max(1, round(o.keyframe_interval_s * o.fps))
        kbps = max(1, round(o.bitrate / 1000))
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height = self.width, self.height
        ctx.pix_fmt = "yuv420p"
        ctx.time_base = TIME_BASE
        ctx.framerate = Fraction(o.fps).limit_denominator(1001)
        ctx.bit_rate = int(o.bitrate)
        ctx.gop_size = keyint
        ctx.max_b_frames = 0
        ctx.thread_count = int(o.encoder_threads)
        # BT.601 limited range: what the luma table and OpenCV's BGR->I420 produce (written to the VUI)
        ctx.color_range, ctx.colorspace, ctx.color_primaries, ctx.color_trc = 1, 6, 6, 6
        ctx.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "forced-idr": "1",  # a keyframe forced by time is an IDR a late viewer can start from
            "x264-params": f"keyint={keyint}:min-keyint={keyint}:repeat-headers=1:"
                           f"vbv-maxrate={kbps}:vbv-bufsize={kbps}",
        }
        ctx.open()
        return ctx

    def _compose(self, job: _Job) -> NDArray[np.uint8]:
        """The (H*3/2, W) yuv420p picture of a job: letterboxed, overlay drawn (BT.601 limited)."""
        image, w_out, h_out = job.image, self.width, self.height
        h, w = image.shape[:2]
        fit = self._fits.get((w, h))
        if fit is None:
            fit = self._fits[(w, h)] = _fit(w, h, w_out, h_out)
        own = False  # image is a buffer of ours (may be drawn on), not the caller's
        if not fit.same:
            interp = cv2.INTER_AREA if fit.nw < w else cv2.INTER_LINEAR
            scaled = cv2.resize(image, (fit.nw, fit.nh), interpolation=interp)
            bottom, right = h_out - fit.nh - fit.y0, w_out - fit.nw - fit.x0
            image = cv2.copyMakeBorder(scaled, fit.y0, bottom, fit.x0, right, cv2.BORDER_CONSTANT, value=0)
            own = True
        if not (self.options.overlay or image.ndim == 3):  # grey as it is: luma only
            cv2.LUT(image, _LIMITED_LUMA, dst=self._yuv[:h_out])
            self._yuv[h_out:] = 128
            return self._yuv
        if image.ndim == 2:
            canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR, dst=self._bgr)
        elif own:
            canvas = image
        else:
            canvas = self._bgr
            np.copyto(canvas, image)
        if self.options.overlay:
            self._draw(canvas, job, fit, w, h)
        return cv2.cvtColor(canvas, cv2.COLOR_BGR2YUV_I420)

    def _draw(self, canvas: NDArray[np.uint8], job: _Job, fit: _Fit, w: int, h: int) -> None:
        if job.corners is not None:
            # pixel centres at integers: x' = (x + 1/2) nw/w - 1/2 + x0
            sx, sy = fit.nw / w, fit.nh / h
            p = (job.corners + 0.5) * (sx, sy) - 0.5 + (fit.x0, fit.y0)
            if np.all(np.abs(p) < 1e5):  # cv2's fixed-point drawing needs int32 room
                q = np.round(p * 16).astype(np.int32)  # 4 fractional bits (shift=4)
                cv2.polylines(canvas, [q.reshape(-1, 1, 2)], True, _OUTLINE_BGR, 2, cv2.LINE_AA, shift=4)
                cv2.circle(canvas, (int(q[0, 0]), int(q[0, 1])), 4 * 16, _OUTLINE_BGR, 2, cv2.LINE_AA, shift=4)
        text = f"{job.caption}  t {job.t:.1f} s" if job.caption else f"t {job.t:.1f} s"
        text = text.encode("ascii", "replace").decode("ascii")  # Hershey fonts are ASCII only
        (tw, th), base = cv2.getTextSize(text, _FONT, self._text_scale, self._text_thickness)
        pad = max(2, round(th / 3))
        cv2.rectangle(canvas, (0, 0), (min(tw + 2 * pad, self.width - 1), th + base + 2 * pad), (0, 0, 0), -1)
        cv2.putText(canvas, text, (pad, pad + th), _FONT, self._text_scale, _TEXT_BGR, self._text_thickness,
                    cv2.LINE_AA)

    def _encode(self, job: _Job) -> None:
        """Compose, encode and send one frame; every failure is counted, none raised."""
        try:
            yuv = self._compose(job)
            picture = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
            if self._t0 is None:
                self._t0 = job.t
            picture.pts = round((job.t - self._t0) * CLOCK_HZ)
            # an IDR by time, whatever the frame count (frames may come irregularly)
            if self._t_key is None or job.t - self._t_key >= self.options.keyframe_interval_s - 0.5 / self.options.fps:
                picture.pict_type = av.video.frame.PictureType.I
            packets = self._encoder.encode(picture)
        except Exception as exc:
            self._record(f"encode: {type(exc).__name__}: {exc}", errors=1)
            return
        if any(p.is_keyframe for p in packets):  # forced, or x264's own (keyint, scene cut)
            self._t_key = job.t
        errors, stream_lost = self._mux(packets)
        self._record("\n".join(errors), written=1, dropped=int(stream_lost), errors=len(errors))

    def _mux(self, packets: list[av.Packet]) -> tuple[list[str], bool]:
        """Mux packets into both outputs: (the failures met, whether the live stream lost them)."""
        errors: list[str] = []
        stream_lost = False
        for packet in packets:
            pts, dts = packet.pts, packet.dts
            if self._live is not None:
                try:
                    mux_into(self._live, packet, pts, dts)
                except Exception as exc:
                    errors.append(f"stream {self._live.endpoint.url}: mux: {type(exc).__name__}: {exc}")
                    stream_lost = True
            if self._recording is not None:
                try:
                    mux_into(self._recording, packet, pts, dts)
                except Exception as exc:  # disk full, I/O error: the stream goes on without it
                    errors.append(f"recording {self.path}: {type(exc).__name__}: {exc}; recording stopped")
                    self._close_recording()
        if self._live is not None:
            sent = self._live.send_pending()
            if sent:
                errors.append(sent)
                stream_lost = True
        return errors, stream_lost

    def _close_recording(self) -> str:
        recording, self._recording = self._recording, None
        return "" if recording is None else recording.close()

    def _finish(self) -> None:
        try:
            errors, _ = self._mux(self._encoder.encode(None))
        except Exception as exc:
            errors = [f"encode: flushing: {type(exc).__name__}: {exc}"]
        closed = self._close_recording()
        if closed:
            errors.append(closed)
        if self._live is not None:
            live, self._live = self._live, None
            closed = live.close()
            if closed:
                errors.append(closed)
        if errors:
            self._record("\n".join(errors), errors=len(errors))
