"""AR.Drone 2.0 protocol costs: navdata parse + conversion, AT encoding, H.264 encode/decode.

    python benchmarks/bench_ardrone2.py          # readable medians
    python benchmarks/bench_ardrone2.py --json   # one JSON object: figure -> value

The link needs 200 navdata packets/s (full mode), 33 AT packets/s and 30 frames/s; the figures
say how much of one core each takes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import cv2
import numpy as np

from labdrone.drone.ardrone2 import at, navdata, video
from labdrone.drone.types import Command

cv2.setNumThreads(1)


def _median_rate(fn, n: int, repeats: int = 5) -> float:
    """Median over ``repeats`` runs of n calls: calls per second."""
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        rates.append(n / (time.perf_counter() - t))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    demo = navdata.DemoOption(ctrl_state=4 << 16, battery_percent=80, theta_mdeg=1500.0, phi_mdeg=-800.0,
                              psi_mdeg=45000.0, altitude_mm=1000, vx_mm_s=120.0, vy_mm_s=-30.0, vz_mm_s=5.0,
                              num_frames=10)
    full = navdata.build_packet(state=1, seq=5, options=(navdata.demo_option(demo), navdata.time_option(12.5),
                                                         navdata.phys_measures_option(ax=0.1, ay=0.0, az=9.8)))

    def parse_and_convert() -> None:
        navdata.to_sample(navdata.parse_packet(full), t_capture=0.0, t_received=0.0)

    enc = at.AtEncoder()
    cmd = Command(roll=0.1, pitch=0.2, gaz=0.0, yaw=-0.3)

    def at_packet() -> None:
        at.pack_commands([enc.ref(takeoff=True), enc.pcmd(cmd)])

    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur((rng.random((360, 700)) * 255).astype(np.uint8), (0, 0), 2.0)
    images = [np.ascontiguousarray(base[:, k:k + 640]) for k in range(60)]
    encoder = video.H264Encoder(gop=15)
    t = time.perf_counter()
    chunks = [c for i, im in enumerate(images) for c in encoder.encode(im, timestamp_ms=33 * i)]
    encode_ms = (time.perf_counter() - t) / len(images) * 1e3
    stream = b"".join(chunks)
    decode_runs = []
    for _ in range(3):
        pave, decoder = video.PaveStreamParser(), video.H264Decoder()
        t = time.perf_counter()
        n = sum(decoder.decode(f) is not None for f in pave.feed(stream))
        decode_runs.append((time.perf_counter() - t) / n * 1e3)

    figures = {
        "navdata_full_parse_convert_per_s": round(_median_rate(parse_and_convert, 5000)),
        "navdata_full_packet_bytes": len(full),
        "at_ref_pcmd_packets_per_s": round(_median_rate(at_packet, 5000)),
        "h264_encode_640x360_ms": round(encode_ms, 2),
        "h264_parse_decode_640x360_ms": round(statistics.median(decode_runs), 2),
        "h264_bytes_per_frame": round(len(stream) / len(images)),
    }
    figures["navdata_core_fraction_at_200hz"] = round(200.0 / figures["navdata_full_parse_convert_per_s"], 4)
    if args.json:
        print(json.dumps(figures))
        return
    print("AR.Drone 2.0 protocol (medians, one core)")
    print(f"  navdata full packet ({figures['navdata_full_packet_bytes']} B) parse + SI conversion: "
          f"{figures['navdata_full_parse_convert_per_s']:,} /s "
          f"({100 * figures['navdata_core_fraction_at_200hz']:.2f} % of a core at 200 Hz)")
    print(f"  AT packet (REF + PCMD) encode + pack: {figures['at_ref_pcmd_packets_per_s']:,} /s")
    print(f"  H.264 640x360 encode (libx264 ultrafast, mean of 60): {figures['h264_encode_640x360_ms']} ms/frame, "
          f"{figures['h264_bytes_per_frame']} B/frame")
    print(f"  PaVE reassembly + H.264 decode: {figures['h264_parse_decode_640x360_ms']} ms/frame")


if __name__ == "__main__":
    main()
