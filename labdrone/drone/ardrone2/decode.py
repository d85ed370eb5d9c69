"""Captured navdata and video decoded into plain, JSON-ready reports (``labdrone navdata`` and
``labdrone video`` print them).

A navdata report holds the header (state flags by name), the checksum verdict, every option by
name with each field's raw value in its wire unit and, where the unit is known, in SI
(`navdata_options`), and the `NavdataSample` LabDrone makes of it (SI, z-up frames). A video
report holds each PaVE frame's header fields and whether PyAV decoded it. Malformed packets and
damaged frames are reported and counted, never raised. Non-finite floats become the strings
"NaN", "Infinity", "-Infinity" (JSON has no such numbers).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import ControlState, StateBit

from . import navdata, navdata_options, video
from .capture import Datagram, VideoCapture
from .errors import ProtocolError

__all__ = ["CONTROL_MINOR_NAMES", "NavdataTally", "navdata_report", "VideoTally", "video_reports", "json_safe"]

# Minor control states while flying (reference/ardrone2-protocol.md, ARDroneLib control_states.h)
CONTROL_MINOR_NAMES = ("ok", "lost altitude", "lost altitude going down", "altitude out of zone",
                       "combined yaw", "brake", "no vision")
FRAME_TYPE_NAMES = {video.FRAME_IDR: "IDR", video.FRAME_I: "I", video.FRAME_P: "P", video.FRAME_HEADERS: "headers"}


def json_safe(value: object) -> object:
    """``value`` with non-finite floats as strings, tuples as lists (recursively)."""
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    return value


def _state_flags(state: int) -> list[str]:
    return [b.name for b in StateBit if state & b and b.name is not None]


def _control_names(ctrl_state: int) -> dict[str, object]:
    major, minor = ctrl_state >> 16, ctrl_state & 0xFFFF
    try:
        major_name: str | None = ControlState(major).name
    except ValueError:
        major_name = None
    minor_name = CONTROL_MINOR_NAMES[minor] if minor < len(CONTROL_MINOR_NAMES) else None
    return {"major": major, "major_name": major_name, "minor": minor, "minor_name": minor_name}


def _option_report(packet: navdata.NavdataPacket, tag: int, offset: int, size: int) -> dict[str, object]:
    name = navdata_options.OPTION_NAMES.get(tag)
    rep: dict[str, object] = {"tag": tag, "name": name or f"unknown_{tag}", "offset": offset, "size": size}
    if tag == navdata.TAG_CHECKSUM:
        return rep
    values = navdata_options.decode_option(tag, packet.raw, offset, size)
    if values is None:
        rep["known"] = False
        return rep
    lay = navdata_options.layout_for(tag, size)
    if lay is not None and lay.name != name:
        rep["name"] = lay.name  # tag 27 before firmware 2.4.8
    fields, extra = navdata_options.describe_option(tag, size, values)
    out: dict[str, object] = {}
    for f in fields:
        entry: dict[str, object] = {"raw": f.raw}
        if f.unit is not None:
            entry["unit"] = f.unit
        if f.si_unit is not None:
            entry["si"], entry["si_unit"] = f.si, f.si_unit
        out[f.name] = entry
    if tag == navdata.TAG_DEMO and "ctrl_state" in out:
        out["ctrl_state"]["names"] = _control_names(int(values[0]))  # type: ignore[index]
    rep["fields"] = out
    if extra:
        rep["extra_bytes"] = extra
    if len(fields) < len(lay.fields):  # type: ignore[union-attr]
        rep["missing_fields"] = [f.name for f in lay.fields[len(fields):]]  # type: ignore[union-attr]
    return rep


@dataclass
class NavdataTally:
    """Counts over the packets of a capture (`navdata_report` updates it)."""

    packets: int = 0
    decoded: int = 0
    malformed: int = 0
    bad_checksums: int = 0
    no_checksum: int = 0
    bootstrap: int = 0
    sequence_not_increasing: int = 0
    unknown_options: collections.Counter = field(default_factory=collections.Counter)
    options: collections.Counter = field(default_factory=collections.Counter)
    last_seq: int | None = None
    first_t: float | None = None

    def as_dict(self) -> dict[str, object]:
        return {"packets": self.packets, "decoded": self.decoded, "malformed": self.malformed,
                "bad_checksums": self.bad_checksums, "no_checksum": self.no_checksum, "bootstrap": self.bootstrap,
                "sequence_not_increasing": self.sequence_not_increasing,
                "unknown_options": {str(k): v for k, v in sorted(self.unknown_options.items())},
                "options": dict(sorted(self.options.items()))}


def navdata_report(dg: Datagram, index: int, tally: NavdataTally, parser: navdata.NavdataParser) -> dict[str, object]:
    """The report of one datagram (``"error"`` set if it is malformed); counts it in ``tally``."""
    tally.packets += 1
    if dg.t is not None and tally.first_t is None:
        tally.first_t = dg.t
    rep: dict[str, object] = {"type": "packet", "index": index, "source": dg.source, "bytes": len(dg.data)}
    if dg.t is not None:
        rep["t"] = dg.t
        rep["t_rel"] = dg.t - (tally.first_t or 0.0)
    try:
        packet = parser.parse(dg.data, require_checksum=False, check_checksum=False)
    except ProtocolError as exc:
        tally.malformed += 1
        rep["error"] = str(exc)
        return rep
    tally.decoded += 1
    rep["header"] = {"magic": f"0x{navdata.NAVDATA_MAGIC:08x}", "state": int(packet.state),
                     "state_hex": f"0x{int(packet.state):08x}", "state_flags": _state_flags(int(packet.state)),
                     "seq": packet.seq, "vision": packet.vision}
    cks = [s for s in packet.spans if s[0] == navdata.TAG_CHECKSUM]
    if cks:
        offset = cks[0][1]
        value = int.from_bytes(packet.raw[offset + 4:offset + 8], "little")
        rep["checksum"] = {"ok": bool(packet.checksum_ok), "value": value,
                           "expected": navdata.checksum(packet.raw[:offset])}
        tally.bad_checksums += not packet.checksum_ok
    else:
        rep["checksum"] = {"ok": None}
        tally.no_checksum += 1
    if packet.bootstrap:
        tally.bootstrap += 1
    if tally.last_seq is not None and packet.seq <= tally.last_seq:
        tally.sequence_not_increasing += 1
    tally.last_seq = packet.seq
    opts = []
    for tag, offset, size in packet.spans:
        o = _option_report(packet, tag, offset, size)
        opts.append(o)
        tally.options[str(o["name"])] += 1
        if o.get("known") is False:
            tally.unknown_options[tag] += 1
    rep["options"] = opts
    if packet.demo is not None:
        try:
            s = navdata.to_sample(packet, t_capture=0.0, t_received=0.0)
            rep["sample"] = {"control_state": s.control_state.name, "battery": s.battery, "roll": s.roll,
                             "pitch": s.pitch, "yaw": s.yaw, "altitude": s.altitude, "vx": s.vx, "vy": s.vy,
                             "vz": s.vz, "ax": s.ax, "ay": s.ay, "az": s.az}
        except ProtocolError as exc:
            rep["sample_error"] = str(exc)
    return rep


@dataclass
class VideoTally:
    """Counts over the frames of a capture (`video_reports` updates it)."""

    frames: int = 0
    by_type: collections.Counter = field(default_factory=collections.Counter)
    dropped_headers: int = 0
    oversized: int = 0
    garbage_bytes: int = 0
    unfinished_bytes: int = 0
    decoded: int = 0
    decode_errors: int = 0
    waiting_for_idr: int = 0
    last_drop: str = ""
    streams: list[dict[str, object]] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        return {"frames": self.frames, "by_type": dict(self.by_type), "dropped_headers": self.dropped_headers,
                "oversized": self.oversized, "garbage_bytes": self.garbage_bytes,
                "unfinished_bytes": self.unfinished_bytes, "decoded": self.decoded,
                "decode_errors": self.decode_errors, "waiting_for_idr": self.waiting_for_idr,
                "last_drop": self.last_drop, "streams": self.streams}


def video_reports(capture: VideoCapture, tally: VideoTally, *, decode: bool = True,
                  color: bool = True) -> Iterator[tuple[dict[str, object], NDArray[np.uint8] | None]]:
    """(report, decoded image or None) of every PaVE frame of ``capture``, in stream order.

    Each TCP connection gets its own decoder; each piece between two holes of a stream its own
    PaVE parser (no frame is assembled across a hole) and the decoder waits for the next IDR.
    """
    index = 0
    for s_index, stream in enumerate(capture.streams):
        tally.streams.append({"stream": s_index, "name": stream.name, "bytes": stream.total_bytes,
                              "pieces": len(stream.pieces), "retransmitted_bytes": stream.retransmitted_bytes,
                              "gap_bytes": stream.gap_bytes, "out_of_order_segments": stream.out_of_order_segments})
        decoder = video.H264Decoder(color=color) if decode else None
        for p_index, piece in enumerate(stream.pieces):
            if p_index and decoder is not None:
                decoder = video.H264Decoder(color=color)  # after a hole: wait for the next IDR
            parser = video.PaveStreamParser()
            for frame in parser.feed(piece.data):
                h = frame.header
                offset = piece.offset + frame.stream_offset
                index += 1
                tally.frames += 1
                tally.by_type[FRAME_TYPE_NAMES.get(h.frame_type, str(h.frame_type))] += 1
                rep: dict[str, object] = {
                    "type": "frame", "index": index, "stream": s_index, "offset": offset,
                    "frame_number": h.frame_number, "frame_type": FRAME_TYPE_NAMES.get(h.frame_type, "?"),
                    "frame_type_code": h.frame_type, "version": h.version, "header_size": h.header_size,
                    "payload_size": h.payload_size, "encoded": [h.encoded_width, h.encoded_height],
                    "display": [h.display_width, h.display_height], "stream_id": h.stream_id,
                    "timestamp_ms": h.timestamp_ms}
                t = piece.time_at(offset + h.header_size + h.payload_size - 1)
                if t is not None:
                    rep["t"] = t
                image = None
                if decoder is not None:
                    errors, waiting = decoder.errors, decoder.skipped_waiting_idr
                    image = decoder.decode(frame)
                    tally.decode_errors += decoder.errors - errors
                    tally.waiting_for_idr += decoder.skipped_waiting_idr - waiting
                    rep["decoded"] = image is not None
                    tally.decoded += image is not None
                yield rep, image
            tally.dropped_headers += parser.dropped_headers
            tally.oversized += parser.oversized
            tally.garbage_bytes += parser.garbage_bytes
            tally.unfinished_bytes += parser.buffered_bytes  # a frame cut off by the end of the piece
            if parser.last_error:
                tally.last_drop = parser.last_error
