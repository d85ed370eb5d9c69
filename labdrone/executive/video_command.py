"""``labdrone video FILE``: decode captured AR.Drone 2.0 video.

FILE is a pcap/pcapng capture (the TCP stream from port 5555, reassembled in sequence order, one
stream per connection, retransmissions used once, holes splitting the stream) or a raw dump of
the TCP 5555 stream. For every PaVE frame: its type (IDR, I, P, headers), header and payload
sizes, encoded and display size, stream id, frame number, timestamp, capture time, and whether
PyAV decoded it; then a summary (frames by type, dropped headers, garbage bytes, decoded frames,
decode errors, TCP retransmissions and holes). ``--frames DIR`` writes each decoded image as
``DIR/frame_<index>_<frame number>.png``.

``--json`` prints JSON Lines: one object per frame (``"type": "frame"``), then one summary object
(``"type": "summary"``).

Exit status: 0 decoded; 2 the file cannot be read, is not a video capture, holds no video, or
DIR cannot be written.
"""

from __future__ import annotations

import argparse
import os

from labdrone.drone.ardrone2.capture import VIDEO_PORT, read_video_capture
from labdrone.drone.ardrone2.decode import VideoTally, video_reports

from .capture_cli import print_json, print_report, read_capture, refuse

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone video``."""
    parser.add_argument("file", metavar="FILE", help="pcap/pcapng capture or a raw dump of the TCP 5555 stream")
    parser.add_argument("--json", action="store_true", help="JSON Lines: one object per frame, then a summary object")
    parser.add_argument("--port", type=int, default=VIDEO_PORT,
                        help=f"video TCP port in pcap/pcapng captures (default {VIDEO_PORT})")
    parser.add_argument("--frames", metavar="DIR", help="write every decoded image to DIR as PNG")
    parser.add_argument("--no-decode", action="store_true", help="list the PaVE frames without decoding them")
    parser.add_argument("--summary", action="store_true", help="print only the summary")


def _print_frame(rep: dict) -> None:
    when = f"  t {rep['t']:.3f} s" if "t" in rep else ""
    decoded = "" if "decoded" not in rep else ("  decoded" if rep["decoded"] else "  not decoded")
    image = f" -> {rep['image']}" if "image" in rep else ""
    (ew, eh), (dw, dh) = rep["encoded"], rep["display"]
    print(f"#{rep['index']} stream {rep['stream']} @{rep['offset']}  frame {rep['frame_number']}  "
          f"{rep['frame_type']:<7} {rep['header_size']}+{rep['payload_size']} B  {ew}x{eh} -> {dw}x{dh}  "
          f"stream_id {rep['stream_id']}  timestamp {rep['timestamp_ms']} ms{when}{decoded}{image}")


def run(args: argparse.Namespace) -> int:
    """Decode FILE; exit status 0, or 2 if it cannot be read, holds no video, or DIR is unwritable."""
    if args.frames and args.no_decode:
        return refuse("video", "--frames needs decoding; drop --no-decode")
    capture = read_capture("video", read_video_capture, args)
    if capture is None:
        return 2
    if not capture.streams:
        return refuse("video", f"{args.file}: no video (TCP from port {args.port}) in this {capture.kind} capture "
                      f"({capture.other_packets} other packets)")
    if args.frames:
        try:
            os.makedirs(args.frames, exist_ok=True)
        except OSError as exc:
            return refuse("video", f"cannot create {args.frames}: {exc.strerror or exc}")
    tally = VideoTally()
    for rep, image in video_reports(capture, tally, decode=not args.no_decode):
        if args.frames and image is not None:
            import cv2  # only when images are written

            path = os.path.join(args.frames, f"frame_{rep['index']:05d}_{rep['frame_number']}.png")
            if not cv2.imwrite(path, image):
                return refuse("video", f"cannot write {path}")
            rep["image"] = path
        print_report(rep, args, _print_frame)
    summary = {"type": "summary", "file": args.file, "kind": capture.kind, "other_packets": capture.other_packets,
               **tally.as_dict()}
    if args.json:
        print_json(summary)
        return 0
    types = ", ".join(f"{v} {k}" for k, v in sorted(tally.by_type.items())) or "none"
    decoded = "not decoded" if args.no_decode else (f"{tally.decoded} decoded, {tally.decode_errors} decode errors, "
                                                     f"{tally.waiting_for_idr} skipped waiting for an IDR")
    print(f"summary: {args.file} ({capture.kind}): {tally.frames} frames ({types}); {decoded}; "
          f"{tally.dropped_headers} dropped headers ({tally.oversized} oversized), {tally.garbage_bytes} garbage bytes, "
          f"{tally.unfinished_bytes} bytes of an unfinished frame")
    for s in tally.streams:
        print(f"  stream {s['stream']} {s['name']}: {s['bytes']} bytes in {s['pieces']} piece(s), "
              f"{s['retransmitted_bytes']} retransmitted, {s['gap_bytes']} missing, "
              f"{s['out_of_order_segments']} segments out of order")
    if tally.last_drop:
        print(f"  last dropped frame: {tally.last_drop}")
    return 0
