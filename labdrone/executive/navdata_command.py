"""``labdrone navdata FILE``: decode captured AR.Drone 2.0 navdata.

FILE is a pcap/pcapng capture (tcpdump, Wireshark: the UDP datagrams from or to port 5554, IPv4
fragments reassembled), one raw navdata packet (a UDP payload) or a directory of them. For every
packet: header, sequence, vision flag, the state flags by name, each option by name with its
fields raw (wire unit) and in SI, the checksum verdict and the sample LabDrone makes of it; then
a summary (packets, malformed, bad checksums, unknown options).

``--json`` prints JSON Lines: one object per packet (``"type": "packet"``), then one summary
object (``"type": "summary"``), so a long capture streams and ``jq`` reads it line by line.

Exit status: 0 decoded (malformed packets are reported, not fatal); 2 the file cannot be read, is
not a navdata capture, or holds no navdata.
"""

from __future__ import annotations

import argparse

from labdrone.drone.ardrone2.capture import NAVDATA_PORT, read_navdata_capture
from labdrone.drone.ardrone2.decode import NavdataTally, navdata_report
from labdrone.drone.ardrone2.navdata import NavdataParser

from .capture_cli import print_json, print_report, read_capture, refuse

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``labdrone navdata``."""
    parser.add_argument("file", metavar="FILE",
                        help="pcap/pcapng capture, a raw navdata packet, or a directory of raw packets")
    parser.add_argument("--json", action="store_true",
                        help="JSON Lines: one object per packet, then a summary object")
    parser.add_argument("--port", type=int, default=NAVDATA_PORT,
                        help=f"navdata UDP port in pcap/pcapng captures (default {NAVDATA_PORT})")
    parser.add_argument("--summary", action="store_true", help="print only the summary")


def _number(v: object) -> str:
    return f"{v:.7g}" if isinstance(v, float) else str(v)


def _value(v: object) -> str:
    if isinstance(v, list):
        if len(v) > 3 and all(x == v[0] for x in v):
            return f"[{_number(v[0])} x {len(v)}]"
        return "[" + ", ".join(_number(x) for x in v) + "]"
    return _number(v)


def _field_text(name: str, f: dict) -> str:
    text = f"{name}={_value(f['raw'])}"
    if "unit" in f:
        text += f" {f['unit']}"
    if "si" in f and f.get("unit") != f.get("si_unit"):
        text += f" ({_value(f['si'])} {f['si_unit']})"
    names = f.get("names")
    if names:
        text += f" ({names['major_name'] or names['major']}, {names['minor_name'] or names['minor']})"
    return text


def _print_packet(rep: dict) -> None:
    when = f"  t {rep['t_rel']:+.3f} s" if "t_rel" in rep else ""
    if "error" in rep:
        print(f"#{rep['index']} {rep['source']}{when}  {rep['bytes']} B  malformed: {rep['error']}")
        return
    h, c = rep["header"], rep["checksum"]
    verdict = "none" if c["ok"] is None else ("ok" if c["ok"] else f"BAD (got {c['value']}, expected {c['expected']})")
    print(f"#{rep['index']} {rep['source']}{when}  seq {h['seq']}  vision {h['vision']}  {rep['bytes']} B  "
          f"checksum {verdict}")
    print(f"   state {h['state_hex']}: {' '.join(h['state_flags']) or '-'}")
    for o in rep["options"]:
        head = f"   {o['name']} [{o['tag']}] {o['size']} B"
        if o["name"] == "checksum":
            continue
        if o.get("known") is False:
            print(f"{head}: unknown option, skipped by its size")
            continue
        extra = f" (+{o['extra_bytes']} bytes not in the layout)" if o.get("extra_bytes") else ""
        missing = f" (short: no {', '.join(o['missing_fields'])})" if o.get("missing_fields") else ""
        print(f"{head}{extra}{missing}: " + " ".join(_field_text(k, f) for k, f in o["fields"].items()))
    s = rep.get("sample")
    if s:
        print(f"   sample (SI, z-up): {s['control_state']} battery {s['battery']:.2f} roll {s['roll']:.5f} "
              f"pitch {s['pitch']:.5f} yaw {s['yaw']:.5f} rad altitude {s['altitude']:.3f} m "
              f"v ({s['vx']:.3f}, {s['vy']:.3f}, {s['vz']:.3f}) m/s a ({s['ax']:.3f}, {s['ay']:.3f}, {s['az']:.3f}) m/s^2")
    elif "sample_error" in rep:
        print(f"   no sample: {rep['sample_error']}")


def run(args: argparse.Namespace) -> int:
    """Decode FILE; exit status 0, or 2 if it cannot be read or holds no navdata."""
    capture = read_capture("navdata", read_navdata_capture, args)
    if capture is None:
        return 2
    if not capture.datagrams:
        return refuse("navdata", f"{args.file}: no navdata datagrams (UDP port {args.port}) in this {capture.kind} "
                      f"capture ({capture.other_packets} other packets, {capture.triggers} start requests)")
    tally, parser = NavdataTally(), NavdataParser()
    for i, dg in enumerate(capture.datagrams, start=1):
        print_report(navdata_report(dg, i, tally, parser), args, _print_packet)
    summary = {"type": "summary", "file": args.file, "kind": capture.kind, "triggers": capture.triggers,
               "other_packets": capture.other_packets, **tally.as_dict()}
    if args.json:
        print_json(summary)
    else:
        unknown = ", ".join(f"tag {k} x{v}" for k, v in summary["unknown_options"].items()) or "none"
        print(f"summary: {args.file} ({capture.kind}): {tally.packets} packets, {tally.decoded} decoded, "
              f"{tally.malformed} malformed, {tally.bad_checksums} bad checksums, {tally.no_checksum} without checksum, "
              f"{tally.bootstrap} bootstrap, {tally.sequence_not_increasing} out of sequence; unknown options: {unknown}"
              + (f"; {capture.triggers} start requests and {capture.other_packets} other packets skipped"
                 if capture.kind in ("pcap", "pcapng") else ""))
    return 0
