"""AR.Drone 2.0 protocol costs: navdata parse + conversion, AT encoding, H.264 encode/decode.

    python benchmarks/bench_ardrone2.py            # readable medians
    python benchmarks/bench_ardrone2.py --json     # one JSON object: figure -> value
    python benchmarks/bench_ardrone2.py --profile  # cProfile of the navdata parse, then the figures

The link needs 200 navdata packets/s (full mode), 33 AT packets/s and 30 frames/s; the figures
say how much of one core each takes. The navdata packet is a full one: all 28 options the 2.0
sends in full mode (tags 0..27, real sizes) and the checksum, 2152 bytes. Navdata and AT rates
are medians of 5 runs in CPU time of this (single-threaded) process, so other load on the
machine does not count; the H.264 figures are wall-clock (the codecs may use threads).

- navdata_full_parse_per_s: `NavdataParser.parse` with the layout remembered (every packet after
  the first of a stream): all 29 options located and checked, checksum, demo/time/phys decoded;
- navdata_full_parse_walk_per_s: `parse_packet` (walks the options one by one: the first packet);
- navdata_full_parse_convert_per_s: parse + `to_sample` (what the client does per packet);
- navdata_full_decode_all_options_per_s: parse + every option's values (what ``labdrone navdata``
  does per packet).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import statistics
import time

import cv2
import numpy as np

from labdrone.drone.ardrone2 import at, navdata, navdata_options, video
from labdrone.drone.types import Command

cv2.setNumThreads(1)


def _median_rate(fn, n: int, repeats: int = 5) -> float:
    """Median over ``repeats`` runs of n calls: calls per CPU second of this process."""
    rates = []
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(n):
            fn()
        rates.append(n / (time.process_time() - t))
    return statistics.median(rates)


def full_navdata_packet() -> bytes:
    """A full-mode packet: every option of tags 0..27 at its real size, then the checksum."""
    demo = navdata.DemoOption(ctrl_state=4 << 16, battery_percent=80, theta_mdeg=1500.0, phi_mdeg=-800.0,
                              psi_mdeg=45000.0, altitude_mm=1000, vx_mm_s=120.0, vy_mm_s=-30.0, vz_mm_s=5.0,
                              num_frames=10)
    options = []
    for tag in range(28):
        if tag == navdata.TAG_DEMO:
            options.append(navdata.demo_option(demo))
        elif tag == navdata.TAG_TIME:
            options.append(navdata.time_option(12.5))
        elif tag == navdata.TAG_PHYS_MEASURES:
            options.append(navdata.phys_measures_option(ax=0.1, ay=0.0, az=9.8))
        else:
            options.append(navdata_options.encode_option(tag))
    return navdata.build_packet(state=1, seq=5, options=tuple(options))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--profile", action="store_true", help="print a cProfile of the navdata parse first")
    args = parser.parse_args()

    full = full_navdata_packet()
    nav = navdata.NavdataParser()
    nav.parse(full)  # the first packet of a stream: its layout is walked and remembered

    def parse() -> None:
        nav.parse(full)

    def parse_walk() -> None:
        navdata.parse_packet(full)

    def parse_and_convert() -> None:
        navdata.to_sample(nav.parse(full), t_capture=0.0, t_received=0.0)

    def decode_all() -> None:
        p = nav.parse(full)
        for tag, offset, size in p.spans:
            navdata_options.decode_option(tag, p.raw, offset, size)

    if args.profile:
        profile = cProfile.Profile()
        profile.runcall(lambda: [parse_and_convert() for _ in range(20000)])
        pstats.Stats(profile).sort_stats("tottime").print_stats(10)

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
        "navdata_full_parse_per_s": round(_median_rate(parse, 10000)),
        "navdata_full_parse_walk_per_s": round(_median_rate(parse_walk, 5000)),
        "navdata_full_parse_convert_per_s": round(_median_rate(parse_and_convert, 10000)),
        "navdata_full_decode_all_options_per_s": round(_median_rate(decode_all, 5000)),
        "navdata_full_packet_bytes": len(full),
        "navdata_full_packet_options": len(nav.parse(full).tags),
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
    print(f"  navdata full packet ({figures['navdata_full_packet_bytes']} B, "
          f"{figures['navdata_full_packet_options']} options), per CPU second:")
    print(f"    parse, layout remembered: {figures['navdata_full_parse_per_s']:,} /s; "
          f"walking the options: {figures['navdata_full_parse_walk_per_s']:,} /s")
    print(f"    parse + SI conversion: {figures['navdata_full_parse_convert_per_s']:,} /s "
          f"({100 * figures['navdata_core_fraction_at_200hz']:.2f} % of a core at 200 Hz); "
          f"parse + every option decoded: {figures['navdata_full_decode_all_options_per_s']:,} /s")
    print(f"  AT packet (REF + PCMD) encode + pack: {figures['at_ref_pcmd_packets_per_s']:,} /s")
    print(f"  H.264 640x360 encode (libx264 ultrafast, mean of 60): {figures['h264_encode_640x360_ms']} ms/frame, "
          f"{figures['h264_bytes_per_frame']} B/frame")
    print(f"  PaVE reassembly + H.264 decode: {figures['h264_parse_decode_640x360_ms']} ms/frame")


if __name__ == "__main__":
    main()
