"""A recorded AR.Drone 2.0 flight flown again offline: `load_record`, `ReplayClock`, `ReplayDrone`.

`load_record` reads a raw record (`labdrone.drone.ardrone2.recording`: ``drone.pcapng``,
``drone_ticks.jsonl``, ``drone_manifest.json``) and checks it; a last pcapng block or ticks line
cut short (a flight killed abruptly) is tolerated and counted, anything else wrong raises
`RecordError` naming the file and what was expected.

`ReplayDrone` implements `labdrone.drone.interface.Drone` on it: the navdata datagrams go through
the client's own decoding (`client.decode_navdata`, one layout-remembering parser over every
datagram in arrival order), the video bytes through the client's PaVE parser and H.264 decoder
(one pair per connection, fed ``recv`` by ``recv``); ``poll_navdata`` and ``latest_frame`` hand
over exactly the samples and the frame the flight's executive got at that call; commands are
accepted, counted and discarded.

`ReplayClock` is a simulated clock that gives the executive's thread the readings it made in
flight, wait by wait: ``now()`` returns the next reading recorded after the same wait, so every
timer of the tree, the runner's overrun test and the stage log see the flight's times. Readings
from other threads (the telemetry reader) get the current time without consuming one. When the
replay asks for more readings in a wait than the flight made (or fewer, or waits for another
time) the difference is counted (`ReplayClock.mismatches`): zero means the replay took the
flight's path call for call. After the record's last wait the clock is a plain simulated clock.
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import dpkt

from labdrone.drone.types import CameraId, Command, Frame, NavdataSample, StateBit

from . import navdata, video
from .client import decode_navdata
from .errors import ProtocolError
from .recording import (
    CAPTURE_NAME,
    MANIFEST_NAME,
    RECORD_FORMAT,
    RECORD_VERSION,
    TICKS_NAME,
)

__all__ = ["Chunk", "DroneRecord", "RecordError", "ReplayClock", "ReplayDrone", "Segment", "load_record"]

_PCAPNG_SHB = 0x0A0D0D0A
_BYTE_ORDER_MAGIC = 0x1A2B3C4D
_EPB = 6
_NAVDATA_PORT = 5554
_VIDEO_PORT = 5555


_KIND_NAMES = {int: "an integer", str: "a string", dict: "a JSON object", list: "a list", bool: "true or false"}


class RecordError(ValueError):
    """A raw record that cannot be replayed; the message names the file and what was expected."""


@dataclass(frozen=True)
class Chunk:
    """One ``recv`` of the video stream: receive time (s, flight clock), bytes, connection (1, 2, ...)."""

    t: float
    data: bytes
    connection: int


@dataclass(frozen=True)
class Segment:
    """What the executive's thread did between two waits (see `recording`): the time it waited
    for (None before the first wait), its clock readings, per ``poll_navdata`` the datagram
    indices of the samples it got, per ``latest_frame`` ``(chunk, frame number, camera)`` or None."""

    sleep: float | None
    now: tuple[float, ...]
    nav: tuple[tuple[int, ...], ...]
    frame: tuple[tuple[int, int, str] | None, ...]


@dataclass(frozen=True)
class DroneRecord:
    """A loaded raw record.

    Attributes
    ----------
    directory : str
    manifest : dict
        ``drone_manifest.json`` as read (``run``: the run's arguments, ``drone``: the client's
        configuration).
    datagrams : list of (float, bytes)
        Navdata datagrams: receive time (s, flight clock), payload, in arrival order.
    chunks : list of Chunk
    segments : list of Segment
    truncated : dict
        Cut-short items tolerated: ``pcapng_blocks``, ``ticks_lines`` (0 or 1 each).
    """

    directory: str
    manifest: dict[str, Any]
    datagrams: list[tuple[float, bytes]]
    chunks: list[Chunk]
    segments: list[Segment]
    truncated: dict[str, int] = field(default_factory=dict)

    @property
    def run(self) -> dict[str, Any]:
        return self.manifest["run"]

    @property
    def drone(self) -> dict[str, Any]:
        return self.manifest["drone"]


def _field(obj: Mapping[str, Any], key: str, where: str, kinds: tuple[type, ...], *, optional: bool = False) -> Any:
    if key not in obj:
        if optional:
            return None
        raise RecordError(f"{where}: missing field {key!r}")
    value = obj[key]
    if value is None and optional:
        return None
    if not isinstance(value, kinds) or isinstance(value, bool) and bool not in kinds:
        names = "a number" if float in kinds else " or ".join(_KIND_NAMES[k] for k in kinds)
        raise RecordError(f"{where}: field {key!r} must be {names}{' or null' if optional else ''}; got {value!r}")
    return value


def _delay(drone: Mapping[str, Any], key: str, where: str) -> float:
    v = _field(drone, key, where, (int, float))
    if not (math.isfinite(v) and 0.0 <= v < 5.0):
        raise RecordError(f"{where}: field {key!r} must be a delay in [0, 5) s; got {v!r}")
    return float(v)


def _check_manifest(m: Any, path: str) -> dict[str, Any]:
    if not isinstance(m, dict):
        raise RecordError(f"{path}: expected a JSON object; got {type(m).__name__}")
    if m.get("format") != RECORD_FORMAT:
        raise RecordError(f"{path}: field 'format' must be {RECORD_FORMAT!r}; got {m.get('format')!r}")
    if m.get("version") != RECORD_VERSION:
        raise RecordError(f"{path}: field 'version' must be {RECORD_VERSION}; got {m.get('version')!r}")
    clock = _field(m, "clock", path, (dict,))
    _field(clock, "origin_unix_ns", f"{path} clock", (int,))
    run = _field(m, "run", path, (dict,))
    where = f"{path} run"
    _field(run, "tree", where, (str,))
    _field(run, "tree_id", where, (str,), optional=True)
    _field(run, "lab", where, (str,), optional=True)
    _field(run, "instrument", where, (str,), optional=True)
    for key in ("inspect_s", "max_time"):
        v = _field(run, key, where, (int, float), optional=True)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise RecordError(f"{where}: field {key!r} must be a finite number > 0 or null; got {v!r}")
    rate = _field(run, "rate_hz", where, (int, float))
    if not (math.isfinite(rate) and rate > 0):
        raise RecordError(f"{where}: field 'rate_hz' must be a finite number > 0; got {rate!r}")
    _field(run, "seed", where, (int,))
    entries = _field(run, "entries", where, (list,))
    if not all(isinstance(e, list) and len(e) == 2 and all(isinstance(x, str) for x in e) for e in entries):
        raise RecordError(f"{where}: field 'entries' must be a list of [key, value] string pairs; got {entries!r}")
    drone = _field(m, "drone", path, (dict,))
    where = f"{path} drone"
    _delay(drone, "navdata_delay_s", where)
    _delay(drone, "video_delay_s", where)
    _field(drone, "color", where, (bool,))
    return m


def _read_manifest(directory: str) -> dict[str, Any]:
    path = os.path.join(directory, MANIFEST_NAME)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise RecordError(f"{path}: missing; a raw record (labdrone run --drone ardrone --record DIR) has "
                          f"{MANIFEST_NAME}, {CAPTURE_NAME} and {TICKS_NAME}") from None
    except OSError as exc:
        raise RecordError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    try:
        m = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordError(f"{path}: not valid JSON ({exc})") from None
    return _check_manifest(m, path)


def _comment_fields(epb: Any) -> dict[str, str]:
    for opt in epb.opts:
        if opt.code == dpkt.pcapng.PCAPNG_OPT_COMMENT:
            return dict(part.split("=", 1) for part in str(opt.text).split() if "=" in part)
    return {}


def _read_capture(path: str) -> tuple[list[tuple[float, bytes]], list[Chunk], int]:
    """Navdata datagrams, video chunks and the count of a cut-short last block (0 or 1)."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise RecordError(f"{path}: missing; the raw record's capture (navdata and video as received)") from None
    except OSError as exc:
        raise RecordError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if len(raw) < 12 or struct.unpack_from("<I", raw, 0)[0] != _PCAPNG_SHB or \
            struct.unpack_from("<I", raw, 8)[0] != _BYTE_ORDER_MAGIC:
        raise RecordError(f"{path}: not a little-endian pcapng file (expected the section header "
                          f"0a 0d 0d 0a ... 4d 3c 2b 1a); got bytes {raw[:12].hex(' ') or 'none'}")
    datagrams: list[tuple[float, bytes]] = []
    chunks: dict[int, Chunk] = {}
    parts: dict[int, list[bytes]] = {}
    connection = 0
    pos, n = 0, 0
    truncated = 0
    while pos < len(raw):
        if len(raw) - pos < 12:
            truncated = 1
            break
        block_type, length = struct.unpack_from("<II", raw, pos)
        if length < 12 or length % 4:
            raise RecordError(f"{path}: block at byte {pos} has an invalid length {length} (a multiple of 4, >= 12)")
        if pos + length > len(raw):
            truncated = 1  # the writer was stopped mid-block: keep what came before
            break
        block = raw[pos:pos + length]
        pos += length
        if block_type != _EPB:
            continue
        n += 1
        where = f"{path}: packet {n}"
        try:
            epb = dpkt.pcapng.EnhancedPacketBlockLE(block)
            ip = dpkt.ip.IP(epb.pkt_data)
        except (dpkt.UnpackError, struct.error, ValueError) as exc:
            raise RecordError(f"{where} cannot be decoded as an IPv4 packet ({exc})") from None
        fields = _comment_fields(epb)
        try:
            t = float(fields["t"])
        except (KeyError, ValueError):
            raise RecordError(f"{where} has no flight-clock time (a comment 't=<seconds>' was expected)") from None
        if not math.isfinite(t):
            raise RecordError(f"{where}: its time t={fields['t']} is not finite")
        tp = ip.data
        if isinstance(tp, dpkt.udp.UDP) and tp.sport == _NAVDATA_PORT:
            datagrams.append((t, bytes(tp.data)))
        elif isinstance(tp, dpkt.tcp.TCP) and tp.sport == _VIDEO_PORT:
            if tp.flags & dpkt.tcp.TH_SYN:
                connection += 1
                continue
            try:
                index = int(fields["chunk"])
            except (KeyError, ValueError):
                raise RecordError(f"{where}: a video segment without its 'chunk=<n>' comment") from None
            parts.setdefault(index, []).append(bytes(tp.data))
            chunks.setdefault(index, Chunk(t, b"", max(connection, 1)))
    ordered = []
    for index in sorted(chunks):
        c = chunks[index]
        ordered.append(Chunk(c.t, b"".join(parts[index]), c.connection))
    return datagrams, ordered, truncated


def _segment(obj: Any, where: str) -> Segment:
    if not isinstance(obj, dict):
        raise RecordError(f"{where}: expected a JSON object; got {type(obj).__name__}")
    sleep = obj.get("sleep")
    now, nav, frame = obj.get("now"), obj.get("nav"), obj.get("frame")
    ok = (sleep is None or isinstance(sleep, (int, float))) and isinstance(now, list) and isinstance(nav, list) \
        and isinstance(frame, list) and all(isinstance(v, (int, float)) for v in now) \
        and all(isinstance(p, list) and all(isinstance(i, int) for i in p) for p in nav) \
        and all(f is None or (isinstance(f, list) and len(f) == 3) for f in frame)
    if not ok:
        raise RecordError(f"{where}: expected {{'sleep': number or null, 'now': [numbers], 'nav': [[ints]], "
                          f"'frame': [[chunk, frame number, camera] or null]}}")
    frames = tuple(None if f is None else (int(f[0]), int(f[1]), str(f[2])) for f in frame)
    return Segment(None if sleep is None else float(sleep), tuple(float(v) for v in now),
                   tuple(tuple(p) for p in nav), frames)


def _read_ticks(path: str) -> tuple[list[Segment], int]:
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().split("\n")
    except FileNotFoundError:
        raise RecordError(f"{path}: missing; the raw record's tick log (what the executive drained)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordError(f"{path}: cannot read it ({exc})") from None
    segments: list[Segment] = []
    truncated = 0
    last = len(lines) - 1
    for k, line in enumerate(lines):
        if not line:
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            if k == last:  # the last line, cut short by an abrupt end
                truncated = 1
                break
            raise RecordError(f"{path}: line {k + 1} is not valid JSON ({exc})") from None
        segments.append(_segment(obj, f"{path}: line {k + 1}"))
    if not segments:
        raise RecordError(f"{path}: no line; expected one JSON object per wait of the tick loop")
    return segments, truncated


def load_record(directory: str) -> DroneRecord:
    """The raw record in ``directory``, checked (raises `RecordError`)."""
    if not os.path.isdir(directory):
        raise RecordError(f"{directory}: not a directory; expected a raw record (labdrone run --drone ardrone "
                          f"--record DIR)")
    manifest = _read_manifest(directory)
    datagrams, chunks, cut_blocks = _read_capture(os.path.join(directory, CAPTURE_NAME))
    segments, cut_lines = _read_ticks(os.path.join(directory, TICKS_NAME))
    n_datagrams, n_chunks = len(datagrams), len(chunks)
    for k, seg in enumerate(segments):
        for poll in seg.nav:
            for i in poll:
                if not 0 <= i < n_datagrams:
                    raise RecordError(f"{os.path.join(directory, TICKS_NAME)}: line {k + 1} hands over navdata "
                                      f"datagram {i}; the capture holds {n_datagrams}")
        for f in seg.frame:
            if f is not None and not 0 <= f[0] < n_chunks:
                raise RecordError(f"{os.path.join(directory, TICKS_NAME)}: line {k + 1} hands over a frame of "
                                  f"video chunk {f[0]}; the capture holds {n_chunks}")
            if f is not None and f[2] not in {c.value for c in CameraId}:
                raise RecordError(f"{os.path.join(directory, TICKS_NAME)}: line {k + 1}: camera {f[2]!r} is not "
                                  f"one of {[c.value for c in CameraId]}")
    return DroneRecord(directory, manifest, datagrams, chunks, segments,
                       {"pcapng_blocks": cut_blocks, "ticks_lines": cut_lines})


class ReplayClock:
    """The flight's clock readings handed back wait by wait (see the module docstring).

    Parameters
    ----------
    segments : list of Segment
    """

    simulated = True

    def __init__(self, segments: list[Segment]) -> None:
        if not segments:
            raise ValueError("ReplayClock: no segments")
        self._segments = segments
        self._k = 0
        self._i = 0
        self._nav = 0
        self._frame = 0
        self._owner = threading.get_ident()
        first = segments[0]
        self._t = first.now[0] if first.now else (first.sleep or 0.0)
        self.mismatches = 0
        self.readings = 0
        self.first_mismatch: float | None = None
        """The flight time (s) of the wait in which the replay first left the flight's path."""

    def _mismatch(self, n: int = 1) -> None:
        if n <= 0:
            return
        self.mismatches += n
        if self.first_mismatch is None:
            seg = self._segments[min(self._k, len(self._segments) - 1)]
            self.first_mismatch = self._t if seg.sleep is None else seg.sleep

    @property
    def ended(self) -> bool:
        """Past the record's last wait."""
        return self._k >= len(self._segments)

    @property
    def segment_index(self) -> int:
        return self._k

    def now(self) -> float:
        if threading.get_ident() != self._owner or self.ended:
            return self._t
        seg = self._segments[self._k]
        if self._i < len(seg.now):
            self._t = max(self._t, seg.now[self._i])
            self._i += 1
            self.readings += 1
        else:
            self._mismatch()  # a reading the flight did not make here
        return self._t

    def sleep_until(self, t: float) -> None:
        if not math.isfinite(t):
            raise ValueError(f"ReplayClock.sleep_until: time must be finite; got {t!r}")
        if self.ended:
            self._t = max(self._t, t)
            return
        seg = self._segments[self._k]
        self._mismatch((len(seg.now) - self._i) + (len(seg.nav) - self._nav) + (len(seg.frame) - self._frame))
        self._k += 1
        self._i = self._nav = self._frame = 0
        if self.ended:
            self._t = max(self._t, t)
            return
        nxt = self._segments[self._k]
        if nxt.sleep != t:
            self._mismatch()
        self._t = max(self._t, t if nxt.sleep is None else nxt.sleep)

    def take_navdata(self) -> tuple[int, ...] | None:
        """The datagram indices the flight's next ``poll_navdata`` in this wait got (None: none recorded)."""
        if self.ended:
            return None
        seg = self._segments[self._k]
        if self._nav >= len(seg.nav):
            self._mismatch()
            return None
        self._nav += 1
        return seg.nav[self._nav - 1]

    def take_frame(self) -> tuple[tuple[int, int, str] | None, bool]:
        """(the frame the flight's next ``latest_frame`` in this wait got, whether one was recorded)."""
        if self.ended:
            return None, False
        seg = self._segments[self._k]
        if self._frame >= len(seg.frame):
            self._mismatch()
            return None, False
        self._frame += 1
        return seg.frame[self._frame - 1], True


class ReplayDrone:
    """`labdrone.drone.interface.Drone` on a raw record (see the module docstring).

    Parameters
    ----------
    record : DroneRecord
    clock : ReplayClock
        The clock of the replay (built on ``record.segments``).

    Attributes
    ----------
    commands : collections-like dict
        Calls received and discarded: send, takeoff, land, emergency, select_camera.
    samples_handed, frames_handed : int
    malformed : int
        Datagrams the client's decoding rejects (as in flight: dropped).
    """

    def __init__(self, record: DroneRecord, clock: ReplayClock) -> None:
        self.record = record
        self.clock = clock
        drone = record.drone
        self._navdata_delay = float(drone["navdata_delay_s"])
        self._video_delay = float(drone["video_delay_s"])
        self._color = bool(drone["color"])
        self._camera = CameraId.FRONT
        self.commands = {"send": 0, "takeoff": 0, "land": 0, "emergency": 0, "select_camera": 0}
        self.samples_handed = 0
        self.frames_handed = 0
        self.missing = 0  # recorded hand-overs the raw data cannot reproduce
        parser = navdata.NavdataParser()
        self._samples: list[NavdataSample | None] = []
        self.malformed = 0
        for t, data in record.datagrams:
            try:
                _, sample = decode_navdata(parser, data, t_received=t, delay_s=self._navdata_delay)
            except ProtocolError:
                self.malformed += 1
                sample = None
            self._samples.append(sample)
        self._state = StateBit(0)
        self._next_chunk = 0
        self._connection = 0
        self._parser: video.PaveStreamParser | None = None
        self._decoder: video.H264Decoder | None = None
        self._chunk_frames: list[tuple[int, Any]] = []  # (frame number, image) of the last chunk decoded
        self.decoded = 0

    # -- the Drone interface ---------------------------------------------------------------------------

    @property
    def camera(self) -> CameraId:
        return self._camera

    def takeoff(self) -> None:
        self.commands["takeoff"] += 1

    def land(self) -> None:
        self.commands["land"] += 1

    def emergency(self) -> None:
        """Counted; reads the clock as the client does (it dates the REF pulse) unless the
        newest sample handed out already shows EMERGENCY."""
        self.commands["emergency"] += 1
        if not self._state & StateBit.EMERGENCY:
            self.clock.now()

    def send(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"ReplayDrone.send: expected a labdrone.drone.types.Command; got {type(command).__name__}")
        self.commands["send"] += 1

    def select_camera(self, camera: CameraId) -> None:
        if not isinstance(camera, CameraId):
            raise TypeError(f"ReplayDrone.select_camera: expected a CameraId; got {camera!r}")
        self.commands["select_camera"] += 1
        self._camera = camera

    def poll_navdata(self) -> list[NavdataSample]:
        indices = self.clock.take_navdata()
        if not indices:
            return []
        out = []
        for i in indices:
            sample = self._samples[i]
            if sample is None:
                self.missing += 1
                continue
            out.append(sample)
        self.samples_handed += len(out)
        if out:
            self._state = out[-1].state
        return out

    def latest_frame(self) -> Frame | None:
        entry, _ = self.clock.take_frame()
        if entry is None:
            return None
        chunk, seq, camera = entry
        image = self._image(chunk, seq)
        if image is None:
            self.missing += 1
            return None
        t = self.record.chunks[chunk].t
        self.frames_handed += 1
        return Frame(t_capture=t - self._video_delay, t_received=t, camera=CameraId(camera), seq=seq, image=image)

    def close(self) -> None:
        """Nothing to release (the record stays on disk)."""

    # -- video ------------------------------------------------------------------------------------------

    def _image(self, chunk: int, seq: int) -> Any:
        """The image of frame ``seq`` completed by ``recv`` number ``chunk``, decoding the stream
        up to it as the client did (a new parser and decoder for each connection)."""
        while self._next_chunk <= chunk:
            c = self.record.chunks[self._next_chunk]
            self._next_chunk += 1
            if self._parser is None or c.connection != self._connection:
                self._connection = c.connection
                self._parser = video.PaveStreamParser()
                self._decoder = video.H264Decoder(color=self._color)
            frames = []
            for pave in self._parser.feed(c.data):
                image = self._decoder.decode(pave)  # type: ignore[union-attr]
                if image is not None:
                    frames.append((pave.header.frame_number, image))
                    self.decoded += 1
            self._chunk_frames = frames
        if self._next_chunk - 1 != chunk:
            return None  # an earlier chunk than one already decoded: the record is out of order
        for number, image in reversed(self._chunk_frames):
            if number == seq:
                return image
        return None

    # -- observability ------------------------------------------------------------------------------------

    @property
    def navdata_delay_s(self) -> float:
        return self._navdata_delay

    @property
    def video_delay_s(self) -> float:
        return self._video_delay
