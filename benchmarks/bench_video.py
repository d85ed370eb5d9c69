"""CPU cost of the camera video (`labdrone.telemetry.VideoOut`) at the stream's 640x360, 30 fps.

Measurements (one thread: ``cv2.setNumThreads(1)``, libx264 ``threads=1``):

- ``inline``: ``threaded=False``, so each `write` letterboxes, draws the overlay, converts to
  yuv420p, encodes (x264 ultrafast/zerolatency, 1 Mbit/s) and muxes, and its thread CPU time is
  the whole per-frame cost. Frames: a textured scene panning at sub-pixel steps (like the tests),
  written back to back on simulated time; median over the frames after a warm-up. Variants:
  grayscale with and without overlay, BGR, a 320x240 bottom-camera frame letterboxed, and
  recording plus an MPEG-TS stream to a loopback socket (both outputs); with ``--sim``, the
  simulator's front-camera frames (a hold in front of the oscilloscope, yaw swinging 12 deg).
- ``threaded``: the default mode; what `write` costs the caller (the 30 Hz tick thread): a
  validation and a copy into the queue.
- ``realtime``: the default mode paced at 30 Hz on the wall clock for a few seconds, recording
  and streaming: process CPU time / wall time is the share of one core the video takes while
  flying (cold caches between frames included).

Usage: ``python benchmarks/bench_video.py [--json] [--frames N] [--realtime-s S] [--sim]``

Figures (18:33 UTC, 2 shared vCPUs, load average 3.6 from other work; ms of CPU per frame):

==========================================  ==========
grayscale + overlay                         3.15
grayscale, no overlay                       2.93
BGR + overlay                               3.28
320x240 letterboxed + overlay               3.44
recording + MPEG-TS stream                  3.36
simulator front camera + overlay (--sim)    2.84
threaded: write() on the caller's thread    0.046
real time 30 Hz threaded, % of one core     12.2
==========================================  ==========

Of the ~3 ms, libx264 takes ~2.2 ms and the letterbox/overlay/BT.601 conversion ~0.5 ms (the
gray path without overlay ~0.2 ms): the encoder is the cost, and it scales with the frame rate.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from labdrone.telemetry import VideoOptions, VideoOut

W, H, FPS = 640, 360, 30.0


def moving_pattern(n: int, *, width: int = W, height: int = H, seed: int = 0) -> list[np.ndarray]:
    """Grayscale frames: blurred noise and a checkerboard panning at (1.7, 0.6) px/frame."""
    rng = np.random.default_rng(seed)
    big_h, big_w = height + 200, width + 300
    scene = cv2.GaussianBlur(rng.normal(0.0, 1.0, (big_h, big_w)), (0, 0), 4.0)
    scene = 128.0 + 30.0 * scene / scene.std()
    yy, xx = np.mgrid[0:big_h, 0:big_w]
    scene = np.clip(scene + 40.0 * (((xx // 48) + (yy // 48)) % 2 - 0.5), 0, 255).astype(np.float32)
    out = []
    for i in range(n):
        shift = np.float32([[1, 0, -1.7 * (i % 100) - 20], [0, 1, -0.6 * (i % 100) - 20]])
        out.append(np.clip(cv2.warpAffine(scene, shift, (width, height)) + 0.5, 0, 255).astype(np.uint8))
    return out


CORNERS = np.array([[200.0, 100.0], [440.0, 110.0], [430.0, 260.0], [210.0, 250.0]])


def per_frame_ms(video: VideoOut, frames: list[np.ndarray], *, warmup: int = 10) -> float:
    """Median thread CPU time of one `write` (ms)."""
    costs = []
    for i, image in enumerate(frames):
        t0 = time.thread_time()
        video.write(i / FPS, image, corners=CORNERS, caption="inspect oscilloscope")
        costs.append(time.thread_time() - t0)
    return 1000.0 * statistics.median(costs[warmup:])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object figure -> value")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--realtime-s", type=float, default=4.0)
    parser.add_argument("--sim", action="store_true", help="also encode 90 simulator front-camera frames (~6 s to fly)")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    gray = moving_pattern(args.frames)
    bgr = [cv2.applyColorMap(g, cv2.COLORMAP_BONE) for g in gray]
    bottom = [cv2.resize(g[:, 80:560], (320, 240), interpolation=cv2.INTER_AREA) for g in gray]
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a viewer that never reads: the kernel drops
    sink.bind(("127.0.0.1", 0))
    url = f"udp://127.0.0.1:{sink.getsockname()[1]}"
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        def inline(name: str, frames, **kw) -> None:
            options = VideoOptions(path=Path(tmp) / f"{name}.mp4", threaded=False, encoder_threads=1, **kw)
            with VideoOut(options, width=W, height=H) as video:
                figures[name] = per_frame_ms(video, frames)

        inline("inline_gray_overlay_ms", gray)
        inline("inline_gray_plain_ms", gray, overlay=False)
        inline("inline_bgr_overlay_ms", bgr)
        inline("inline_letterbox_320x240_ms", bottom)
        inline("inline_record_and_stream_ms", gray, url=url)
        if args.sim:
            from labdrone.drone.sim.capture import hold_in_front
            from labdrone.lab import default_lab_path, load_lab

            flight = hold_in_front(load_lab(default_lab_path()), "oscilloscope", seed=0, distance=1.2, n_frames=90,
                                   yaw_amplitude_deg=12.0)
            inline("inline_sim_front_camera_ms", [c.frame.image for c in flight.frames])

        options = VideoOptions(path=Path(tmp) / "threaded.mp4", url=url)
        with VideoOut(options, width=W, height=H) as video:
            figures["threaded_write_caller_ms"] = per_frame_ms(video, gray)

        n = max(1, round(args.realtime_s * FPS))
        options = VideoOptions(path=Path(tmp) / "realtime.mp4", url=url)
        video = VideoOut(options, width=W, height=H)
        cpu0, wall0 = time.process_time(), time.monotonic()
        for i in range(n):
            video.write(i / FPS, gray[i % len(gray)], corners=CORNERS, caption="inspect oscilloscope")
            time.sleep(max(0.0, wall0 + (i + 1) / FPS - time.monotonic()))
        video.close()
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        counts = video.counts
        figures["realtime_cpu_percent_of_core"] = 100.0 * cpu / wall
        figures["realtime_frames_written"] = counts.written
        figures["realtime_overruns"] = counts.overruns
        size = (Path(tmp) / "realtime.mp4").stat().st_size
        figures["realtime_bitrate_mbit_s"] = size * 8 / (n / FPS) / 1e6
    sink.close()
    figures["inline_cpu_percent_at_30fps"] = figures["inline_gray_overlay_ms"] * FPS / 10.0
    figures = {k: round(float(v), 3) for k, v in figures.items()}
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"VideoOut at {W}x{H}, {FPS:g} fps, 1 Mbit/s, one thread (medians over {args.frames} frames)")
    labels = {
        "inline_gray_overlay_ms": "write, grayscale + overlay (ms/frame)",
        "inline_gray_plain_ms": "write, grayscale, no overlay (ms/frame)",
        "inline_bgr_overlay_ms": "write, BGR + overlay (ms/frame)",
        "inline_letterbox_320x240_ms": "write, 320x240 letterboxed + overlay (ms/frame)",
        "inline_record_and_stream_ms": "write, recording + MPEG-TS stream (ms/frame)",
        "inline_sim_front_camera_ms": "write, simulator front-camera frames + overlay (ms/frame)",
        "inline_cpu_percent_at_30fps": "inline grayscale + overlay at 30 fps (% of a core)",
        "threaded_write_caller_ms": "threaded: write() on the caller's thread (ms)",
        "realtime_cpu_percent_of_core": f"real time, {args.realtime_s:g} s at 30 Hz, threaded (% of a core)",
        "realtime_frames_written": "real time: frames written",
        "realtime_overruns": "real time: overruns",
        "realtime_bitrate_mbit_s": "real time: recording bit rate (Mbit/s)",
    }
    for key, label in labels.items():
        if key in figures:
            print(f"  {label:<62} {figures[key]:>8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
