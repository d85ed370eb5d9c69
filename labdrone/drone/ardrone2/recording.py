"""Raw recording of a flight on the AR.Drone 2.0: what the drone sent, as it arrived, and the run's clock.

``labdrone run ... --drone ardrone --record DIR`` keeps, beside the decoded flight record:

- ``DIR/drone.pcapng``: every navdata UDP datagram and the video TCP 5555 byte stream exactly as
  the client's sockets returned them (before any parsing), in a pcapng file that ``labdrone
  navdata``, ``labdrone video`` and Wireshark read. The IPv4/UDP/TCP headers are synthetic (the
  sockets do not see them): the drone is 192.168.1.1, the client 192.168.1.2, navdata goes
  5554 -> 5554, each video connection is its own TCP stream 5555 -> 50000 + n opened by a SYN-ACK
  with consecutive sequence numbers (one segment per ``recv``, split at the IPv4 size limit).
  Packet times are nanoseconds (``if_tsresol`` 9) of UNIX time; the receive time on the flight's
  own clock, bit-exact, is each packet's comment (``t=12.345678901234567``; video segments also
  carry ``chunk=N``, the index of the ``recv`` that brought them);
- ``DIR/drone_ticks.jsonl``: what the executive's thread did with that data, one line per wait of
  the tick loop (``sleep``: the time it waited for, ``now``: every clock reading that thread made
  until the next wait, ``nav``: per ``poll_navdata`` the indices of the datagrams whose samples it
  got, ``frame``: per ``latest_frame`` the frame it got, ``[chunk, frame number, camera]`` or
  null). A replay (`labdrone.drone.ardrone2.replay`) hands the estimator exactly these samples
  and frames and the behaviours exactly these clock readings: a timer that compares ``now()``
  with its start decides on the same tick as in flight;
- ``DIR/drone_manifest.json``: the format, the clock origin (UNIX ns at flight time 0), the run's
  arguments (tree, lab, mission setup, blackboard entries) and the client's configuration (link,
  delays, the configuration keys it sends); rewritten at the end with the counts and the link's
  counters (``complete``: true).

The reader threads only put bytes on a queue; a writer thread builds the headers and writes, and
flushes every ``flush_s`` (0.5 s): a flight killed abruptly loses at most that much, and the
reader (`labdrone.drone.ardrone2.replay.load_record`) tolerates and counts a cut last block or line.
"""

from __future__ import annotations

import collections
import json
import os
import queue
import struct
import threading
import time
from collections.abc import Mapping
from typing import Any, BinaryIO, Protocol

import dpkt
import numpy as np

from labdrone.drone.types import Frame, NavdataSample

__all__ = [
    "CAPTURE_NAME",
    "CLIENT_ADDRESS",
    "CLIENT_VIDEO_PORT_BASE",
    "DRONE_ADDRESS",
    "LINKTYPE_RAW",
    "MANIFEST_NAME",
    "RECORD_FORMAT",
    "RECORD_VERSION",
    "TICKS_NAME",
    "RawRecorder",
    "RecordingClock",
    "ipv4_tcp",
    "ipv4_udp",
    "write_manifest",
]

RECORD_FORMAT = "labdrone-ardrone2-raw"
RECORD_VERSION = 1
CAPTURE_NAME = "drone.pcapng"
TICKS_NAME = "drone_ticks.jsonl"
MANIFEST_NAME = "drone_manifest.json"
DRONE_ADDRESS = "192.168.1.1"  # the drone's own network (reference/ardrone2-protocol.md)
CLIENT_ADDRESS = "192.168.1.2"
NAVDATA_PORT = 5554
VIDEO_PORT = 5555
CLIENT_VIDEO_PORT_BASE = 50000
LINKTYPE_RAW = 101  # pcapng link type: raw IPv4/IPv6, no link layer
_IP_HEADER = 20
_TCP_HEADER = 20
_MAX_TCP_PAYLOAD = 65535 - _IP_HEADER - _TCP_HEADER  # an IPv4 datagram's total length is 16 bits
_TCP_SYN, _TCP_ACK, _TCP_PSH = 0x02, 0x10, 0x08
_ISN = 1_000_000  # initial sequence number of every synthetic video connection


class _Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


def _ones_complement_sum(data: bytes) -> int:
    if len(data) % 2:
        data += b"\0"
    total = int(np.frombuffer(data, dtype=">u2").sum(dtype=np.uint64))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return total


def _checksum(data: bytes) -> int:
    """RFC 1071 Internet checksum."""
    return ~_ones_complement_sum(data) & 0xFFFF


def _ipv4(payload: bytes, proto: int, src: str, dst: str, ident: int) -> bytes:
    head = struct.pack("!BBHHHBBH4s4s", 0x45, 0, _IP_HEADER + len(payload), ident & 0xFFFF, 0x4000, 64, proto, 0,
                       bytes(map(int, src.split("."))), bytes(map(int, dst.split("."))))
    return head[:10] + struct.pack("!H", _checksum(head)) + head[12:] + payload


def _pseudo_header(src: str, dst: str, proto: int, length: int) -> bytes:
    return struct.pack("!4s4sBBH", bytes(map(int, src.split("."))), bytes(map(int, dst.split("."))), 0, proto, length)


def ipv4_udp(payload: bytes, *, sport: int, dport: int, ident: int, src: str = DRONE_ADDRESS,
             dst: str = CLIENT_ADDRESS) -> bytes:
    """An IPv4 packet carrying ``payload`` in a UDP datagram (checksums computed)."""
    udp = struct.pack("!HHHH", sport, dport, 8 + len(payload), 0) + payload
    csum = _checksum(_pseudo_header(src, dst, dpkt.ip.IP_PROTO_UDP, len(udp)) + udp) or 0xFFFF
    return _ipv4(udp[:6] + struct.pack("!H", csum) + udp[8:], dpkt.ip.IP_PROTO_UDP, src, dst, ident)


def ipv4_tcp(payload: bytes, *, sport: int, dport: int, seq: int, flags: int, ident: int,
             src: str = DRONE_ADDRESS, dst: str = CLIENT_ADDRESS) -> bytes:
    """An IPv4 packet carrying ``payload`` in a TCP segment (no options, checksums computed)."""
    tcp = struct.pack("!HHIIBBHHH", sport, dport, seq & 0xFFFFFFFF, 1 if flags & _TCP_ACK else 0, 5 << 4, flags,
                      65535, 0, 0) + payload
    csum = _checksum(_pseudo_header(src, dst, dpkt.ip.IP_PROTO_TCP, len(tcp)) + tcp)
    return _ipv4(tcp[:16] + struct.pack("!H", csum) + tcp[18:], dpkt.ip.IP_PROTO_TCP, src, dst, ident)


def write_manifest(path: str, manifest: Mapping[str, Any]) -> None:
    """Write ``manifest`` as JSON atomically (a reader never sees half a file)."""
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(manifest, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, path)


class RecordingClock:
    """The run's clock, forwarded, with the readings and waits of one thread (the one that built
    it: the executive's) handed to the recorder; other threads' readings (the drone link's reader
    threads, the telemetry reader) pass through unrecorded."""

    simulated = False

    def __init__(self, inner: _Clock, recorder: RawRecorder) -> None:
        self.inner = inner
        self._recorder = recorder
        self._owner = threading.get_ident()

    def now(self) -> float:
        t = self.inner.now()
        if threading.get_ident() == self._owner:
            self._recorder.clock_read(t)
        return t

    def sleep_until(self, t: float) -> None:
        if threading.get_ident() == self._owner:
            self._recorder.tick(t)
        self.inner.sleep_until(t)


class _Segment:
    __slots__ = ("frame", "nav", "now", "sleep")

    def __init__(self, sleep: float | None) -> None:
        self.sleep = sleep
        self.now: list[float] = []
        self.nav: list[list[int]] = []
        self.frame: list[list[Any] | None] = []

    def as_dict(self) -> dict[str, Any]:
        return {"sleep": self.sleep, "now": self.now, "nav": self.nav, "frame": self.frame}


class RawRecorder:
    """Writes the raw record of one AR.Drone flight into ``directory`` (see the module docstring).

    The client (`ArDroneClient`, ``recorder=``) calls `navdata`, `video_connect` and `video` from
    its reader threads, `drained_navdata` and `took_frame` from its ``poll_navdata`` /
    ``latest_frame``, `describe_drone` once and `close` when it closes; the executive's clock is
    wrapped by `wrap_clock`.

    Parameters
    ----------
    directory : str
        Created if needed; ``drone.pcapng``, ``drone_ticks.jsonl`` and ``drone_manifest.json`` go there.
    run : mapping
        The run's arguments (JSON-ready): tree, tree_id, lab, instrument, inspect_s, entries, ...
    flush_s : float
        Longest time (s) written data stays in this process's buffers.

    Raises
    ------
    OSError
        The directory or the files cannot be written.
    """

    def __init__(self, directory: str, *, run: Mapping[str, Any], flush_s: float = 0.5) -> None:
        os.makedirs(directory, exist_ok=True)
        self.directory = directory
        self.flush_s = float(flush_s)
        self._manifest: dict[str, Any] = {
            "format": RECORD_FORMAT, "version": RECORD_VERSION, "complete": False,
            "clock": {"origin_unix_ns": None},
            "files": {"capture": CAPTURE_NAME, "ticks": TICKS_NAME},
            "run": dict(run), "drone": None, "counts": None}
        # open for the whole flight, closed by `close`
        self._pcap: BinaryIO = open(os.path.join(directory, CAPTURE_NAME), "wb", buffering=1 << 20)  # noqa: SIM115
        self._ticks = open(os.path.join(directory, TICKS_NAME), "w", encoding="utf-8", buffering=1 << 16)  # noqa: SIM115
        self._write_headers()
        self._queue: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._closed = False
        self._origin_ns = 0
        self._nav_count = 0  # touched by the navdata reader thread only
        self._chunk_count = 0  # touched by the video reader thread only
        self._connections = 0
        self._nav_pending: collections.deque[tuple[float, int]] = collections.deque()
        self._chunk_pending: collections.deque[tuple[float, int]] = collections.deque()
        self._segment = _Segment(None)
        self._segments = 0
        self.unmatched = 0
        self.write_error = ""
        self._counts = collections.Counter[str]()
        self._writer = threading.Thread(target=self._write_loop, name="ardrone-recorder", daemon=True)
        self._writer.start()
        self._save_manifest()

    # -- set-up ------------------------------------------------------------------------------------

    def _write_headers(self) -> None:
        le = dpkt.pcapng.PcapngOptionLE
        shb = dpkt.pcapng.SectionHeaderBlockLE(opts=[
            le(code=dpkt.pcapng.PCAPNG_OPT_SHB_USERAPPL, data=b"labdrone ardrone2 recorder"),
            le(code=dpkt.pcapng.PCAPNG_OPT_COMMENT, text="AR.Drone 2.0 navdata and video as received; "
                                                        "synthetic IPv4 headers; t= comments are flight-clock times"),
            le(code=dpkt.pcapng.PCAPNG_OPT_ENDOFOPT)])
        idb = dpkt.pcapng.InterfaceDescriptionBlockLE(snaplen=65535, linktype=LINKTYPE_RAW, opts=[
            le(code=dpkt.pcapng.PCAPNG_OPT_IF_TSRESOL, data=b"\x09"),  # nanoseconds
            le(code=dpkt.pcapng.PCAPNG_OPT_ENDOFOPT)])
        self._pcap_writer = dpkt.pcapng.Writer(self._pcap, shb=shb, idb=idb)

    def wrap_clock(self, clock: _Clock) -> RecordingClock:
        """``clock`` with its readings recorded; fixes the clock origin (UNIX ns at clock time 0)."""
        self._origin_ns = time.time_ns() - round(clock.now() * 1e9)
        self._manifest["clock"] = {"origin_unix_ns": self._origin_ns, "kind": "monotonic wall clock"}
        self._save_manifest()
        return RecordingClock(clock, self)

    def describe_drone(self, description: Mapping[str, Any]) -> None:
        """The client's configuration (link, delays, session ids, configuration keys)."""
        self._manifest["drone"] = dict(description)
        self._save_manifest()

    def _save_manifest(self) -> None:
        with self._lock:
            write_manifest(os.path.join(self.directory, MANIFEST_NAME), self._manifest)

    # -- the reader threads --------------------------------------------------------------------------

    def navdata(self, data: bytes, t_received: float) -> None:
        """One navdata datagram as ``recvfrom`` returned it, at ``t_received`` (flight clock, s)."""
        if self._closed:
            return
        index = self._nav_count
        self._nav_count += 1
        self._nav_pending.append((t_received, index))
        self._queue.put(("nav", t_received, bytes(data), index))

    def video_connect(self, t: float) -> None:
        """The video TCP connection (re)opened at ``t`` (s): a new stream follows."""
        if not self._closed:
            self._queue.put(("conn", t))

    def video(self, data: bytes, t_received: float) -> None:
        """One ``recv`` of the video stream, at ``t_received`` (s)."""
        if self._closed:
            return
        index = self._chunk_count
        self._chunk_count += 1
        self._chunk_pending.append((t_received, index))
        self._queue.put(("vid", t_received, bytes(data), index))

    # -- the executive's thread ----------------------------------------------------------------------

    def clock_read(self, t: float) -> None:
        if not self._closed:
            self._segment.now.append(t)

    def tick(self, t: float) -> None:
        """The executive waits for ``t``: what it did since its last wait is one line."""
        if self._closed:
            return
        self._queue.put(("seg", self._segment.as_dict()))
        self._segments += 1
        self._segment = _Segment(float(t))

    def drained_navdata(self, samples: list[NavdataSample]) -> None:
        """``poll_navdata`` returned ``samples``: note which datagrams they were decoded from."""
        if self._closed:
            return
        indices = []
        for s in samples:
            while self._nav_pending and self._nav_pending[0][0] != s.t_received:
                self._nav_pending.popleft()  # a datagram that gave no sample (stale, malformed, no demo)
            if self._nav_pending:
                indices.append(self._nav_pending.popleft()[1])
            else:
                indices.append(-1)
                self.unmatched += 1
        self._segment.nav.append(indices)

    def took_frame(self, frame: Frame | None) -> None:
        """``latest_frame`` returned ``frame``: note the ``recv`` whose bytes completed it."""
        if self._closed:
            return
        if frame is None:
            self._segment.frame.append(None)
            return
        while self._chunk_pending and self._chunk_pending[0][0] != frame.t_received:
            self._chunk_pending.popleft()
        if self._chunk_pending:
            chunk = self._chunk_pending[0][1]  # kept: a later frame of the same recv may follow
        else:
            chunk = -1
            self.unmatched += 1
        self._segment.frame.append([chunk, int(frame.seq), frame.camera.value])

    # -- the writer thread ---------------------------------------------------------------------------

    def _epb(self, payload: bytes, t: float, comment: str) -> None:
        ns = self._origin_ns + round(t * 1e9)
        le = dpkt.pcapng.PcapngOptionLE
        epb = dpkt.pcapng.EnhancedPacketBlockLE(
            ts_high=ns >> 32, ts_low=ns & 0xFFFFFFFF, pkt_data=payload,
            opts=[le(code=dpkt.pcapng.PCAPNG_OPT_COMMENT, text=comment), le(code=dpkt.pcapng.PCAPNG_OPT_ENDOFOPT)])
        self._pcap_writer.writepkt(epb)

    def _write(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        c = self._counts
        if kind == "nav":
            _, t, data, index = item
            self._epb(ipv4_udp(data, sport=NAVDATA_PORT, dport=NAVDATA_PORT, ident=index), t, f"t={t!r}")
            c["navdata_datagrams"] += 1
            c["navdata_bytes"] += len(data)
        elif kind == "conn":
            self._connections += 1
            self._seq = _ISN + 1
            self._epb(ipv4_tcp(b"", sport=VIDEO_PORT, dport=self._dport(), seq=_ISN, flags=_TCP_SYN | _TCP_ACK,
                               ident=0), item[1], f"t={item[1]!r} connect={self._connections}")
            c["video_connections"] += 1
        elif kind == "vid":
            _, t, data, index = item
            if self._connections == 0:  # bytes before any connect note: open a stream for them
                self._write(("conn", t))
            for k in range(0, len(data), _MAX_TCP_PAYLOAD):
                part = data[k:k + _MAX_TCP_PAYLOAD]
                self._epb(ipv4_tcp(part, sport=VIDEO_PORT, dport=self._dport(), seq=self._seq,
                                   flags=_TCP_ACK | _TCP_PSH, ident=index), t, f"t={t!r} chunk={index}")
                self._seq += len(part)
                c["video_segments"] += 1
            c["video_chunks"] += 1
            c["video_bytes"] += len(data)
        elif kind == "seg":
            self._ticks.write(json.dumps(item[1], separators=(",", ":")) + "\n")
            c["segments"] += 1

    def _dport(self) -> int:
        return CLIENT_VIDEO_PORT_BASE + (self._connections - 1) % 15000

    def _write_loop(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=self.flush_s)
            except queue.Empty:
                item = ()
            if item is None:
                break
            if item and not self.write_error:
                try:
                    self._write(item)
                except (OSError, ValueError) as exc:  # a full disk must not stop the flight
                    self.write_error = f"{type(exc).__name__}: {exc}"
            if time.monotonic() - last_flush >= self.flush_s and not self.write_error:
                try:
                    self._pcap.flush()
                    self._ticks.flush()
                except OSError as exc:
                    self.write_error = f"{type(exc).__name__}: {exc}"
                last_flush = time.monotonic()

    def close(self, *, link_stats: Mapping[str, Any] | None = None) -> None:
        """Write the last line, stop the writer, close the files and complete the manifest
        (idempotent)."""
        if self._closed:
            return
        self._queue.put(("seg", self._segment.as_dict()))
        self._segments += 1
        self._closed = True
        self._queue.put(None)
        self._writer.join(timeout=30.0)
        for fh in (self._pcap, self._ticks):
            try:
                fh.close()
            except OSError as exc:
                self.write_error = self.write_error or f"{type(exc).__name__}: {exc}"
        self._manifest["complete"] = not self.write_error
        self._manifest["counts"] = {**dict(self._counts), "unmatched": self.unmatched, "write_error": self.write_error}
        if link_stats is not None:
            self._manifest["link_stats"] = dict(link_stats)
        self._save_manifest()
