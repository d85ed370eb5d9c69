"""Captured AR.Drone 2.0 traffic read back: navdata datagrams and the video byte stream.

What a file can be (recognised by its first bytes, never by its name):

- a pcap (tcpdump, any byte order, micro- or nanosecond) or pcapng (Wireshark) capture, read with
  dpkt. Link layers: Ethernet, Linux cooked (SLL, SLL2), raw IPv4/IPv6, BSD loopback, 802.11 with
  or without radiotap (the drone's Wi-Fi is open, so its frames are readable). IPv4 fragments are
  reassembled (a full navdata packet is larger than the Wi-Fi MTU). Navdata: the UDP datagrams
  from or to the navdata port (5554); the 4-byte start requests ``01 00 00 00`` sent to it are
  counted, not returned. Video: the TCP segments from the video port (5555), one stream per
  connection, put in sequence order; retransmitted and overlapping bytes are counted and used
  once, and a hole (a segment the capture missed) splits the stream into pieces so that no frame
  is assembled across it;
- one raw navdata packet (a UDP payload, starting with the magic ``88 77 66 55``), or a directory
  of such files (read in natural name order: 2.bin before 10.bin);
- a raw dump of the TCP 5555 stream (PaVE frames; it may start mid-frame).

Anything else raises `CaptureError` naming the file and what was expected.
"""

from __future__ import annotations

import bisect
import ipaddress
import os
import re
import struct
from dataclasses import dataclass, field

import dpkt

from .errors import CaptureError

__all__ = [
    "NAVDATA_PORT",
    "VIDEO_PORT",
    "Datagram",
    "NavdataCapture",
    "StreamPiece",
    "TcpStream",
    "VideoCapture",
    "capture_kind",
    "read_navdata_capture",
    "read_video_capture",
]

NAVDATA_PORT = 5554
VIDEO_PORT = 5555
_NAVDATA_MAGIC_LE = b"\x88\x77\x66\x55"
_PCAP_MAGICS = (b"\xd4\xc3\xb2\xa1", b"\xa1\xb2\xc3\xd4", b"\x4d\x3c\xb2\xa1", b"\xa1\xb2\x3c\x4d")
_PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"
_PAVE = b"PaVE"
_PAVE_SEARCH_BYTES = 1 << 16  # a raw dump may start mid-frame: look this far for a signature
_TRIGGER = b"\x01\x00\x00\x00"
_SEQ_MOD = 1 << 32


@dataclass(frozen=True)
class Datagram:
    """One navdata datagram: capture time (s, the capture's clock; None for raw files), payload,
    and where it came from ("pcap packet 17 192.168.1.1:5554 -> 192.168.1.2:5554", a file name)."""

    t: float | None
    data: bytes
    source: str


@dataclass(frozen=True)
class NavdataCapture:
    """The navdata datagrams of a capture, in capture order.

    Attributes
    ----------
    kind : str
        "pcap", "pcapng", "raw" or "directory".
    datagrams : list of Datagram
    triggers : int
        Start requests (``01 00 00 00``) seen going to the navdata port.
    other_packets : int
        Packets of the capture that are not UDP to/from the port (or not decodable as IP).
    """

    kind: str
    datagrams: list[Datagram]
    triggers: int = 0
    other_packets: int = 0


@dataclass(frozen=True)
class StreamPiece:
    """Contiguous bytes of a TCP stream: ``data``, the stream offset of its first byte, and the
    capture time of the segment that brought each run of it (``times``: (offset, t) pairs)."""

    offset: int
    data: bytes
    times: tuple[tuple[int, float], ...] = ()

    def time_at(self, offset: int) -> float | None:
        """Capture time of the segment carrying stream byte ``offset`` (None if untimed)."""
        k = bisect.bisect_right(self.times, offset, key=lambda run: run[0])
        return self.times[k - 1][1] if k else None


@dataclass(frozen=True)
class TcpStream:
    """One TCP connection's bytes from the video port, as pieces between holes.

    Attributes
    ----------
    name : str
        "192.168.1.1:5555 -> 192.168.1.2:51234" (or the file name of a raw dump).
    pieces : list of StreamPiece
    retransmitted_bytes, gap_bytes, out_of_order_segments : int
        Bytes seen more than once; bytes missing between pieces; segments that arrived after a
        segment of a later sequence number.
    """

    name: str
    pieces: list[StreamPiece]
    retransmitted_bytes: int = 0
    gap_bytes: int = 0
    out_of_order_segments: int = 0

    @property
    def total_bytes(self) -> int:
        return sum(len(p.data) for p in self.pieces)


@dataclass(frozen=True)
class VideoCapture:
    """The video streams of a capture: ``kind`` ("pcap", "pcapng", "raw") and one `TcpStream` per
    connection, in the order they opened; ``other_packets`` as in `NavdataCapture`."""

    kind: str
    streams: list[TcpStream]
    other_packets: int = 0


def capture_kind(path: str) -> str:
    """"directory", "pcap", "pcapng", "navdata" (a raw packet), "video" (a raw PaVE dump) or
    "unknown", from the file's first bytes.

    Raises
    ------
    CaptureError
        The file cannot be read.
    """
    if os.path.isdir(path):
        return "directory"
    try:
        with open(path, "rb") as fh:
            head = fh.read(_PAVE_SEARCH_BYTES)
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    magic = head[:4]
    if magic in _PCAP_MAGICS:
        return "pcap"
    if magic == _PCAPNG_MAGIC:
        return "pcapng"
    if magic == _NAVDATA_MAGIC_LE:
        return "navdata"
    if _PAVE in head:
        return "video"
    return "unknown"


def _describe_head(path: str) -> str:
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError:
        return "unreadable"
    return f"{len(head)} bytes" if len(head) < 4 else "bytes " + head.hex(" ")


# -- link and IP layers ---------------------------------------------------------------------------------

_LINKTYPES = frozenset({dpkt.pcap.DLT_EN10MB, dpkt.pcap.DLT_LINUX_SLL, 276, dpkt.pcap.DLT_NULL, dpkt.pcap.DLT_LOOP,
                        12, 14, 101, 228, 229, dpkt.pcap.DLT_IEEE802_11, dpkt.pcap.DLT_IEEE802_11_RADIO})


def _ip_of(linktype: int, buf: bytes) -> object | None:
    """The dpkt IP/IP6 object inside one captured frame, or None."""
    if linktype == dpkt.pcap.DLT_EN10MB:
        return dpkt.ethernet.Ethernet(buf).data
    if linktype == dpkt.pcap.DLT_LINUX_SLL:
        return dpkt.sll.SLL(buf).data
    if linktype == 276:  # LINUX_SLL2
        return dpkt.sll2.SLL2(buf).data
    if linktype in (dpkt.pcap.DLT_NULL, dpkt.pcap.DLT_LOOP):
        return dpkt.loopback.Loopback(buf).data
    if linktype in (12, 14, 101, 228, 229):  # raw IP (DLT_RAW on various systems, LINKTYPE_RAW/IPV4/IPV6)
        return dpkt.ip.IP(buf) if buf[:1] and buf[0] >> 4 == 4 else dpkt.ip6.IP6(buf)
    if linktype in (dpkt.pcap.DLT_IEEE802_11, dpkt.pcap.DLT_IEEE802_11_RADIO):
        if linktype == dpkt.pcap.DLT_IEEE802_11_RADIO:
            (length,) = struct.unpack_from("<H", buf, 2)  # radiotap header length
            buf = buf[length:]
        frame = dpkt.ieee80211.IEEE80211(buf)
        data_frame = getattr(frame, "data_frame", None)
        if data_frame is None:
            return None
        return dpkt.llc.LLC(data_frame.data).data
    return None


def _transport(ip: object, fragments: dict) -> tuple[str, str, int, object] | None:
    """(source address, destination address, IP protocol, dpkt transport object or raw bytes),
    reassembling IPv4 fragments (None until the last one is in)."""
    if isinstance(ip, dpkt.ip.IP):
        src, dst = _addr(ip.src), _addr(ip.dst)
        if ip.mf or ip.offset:
            key = (ip.src, ip.dst, ip.id, ip.p)
            parts = fragments.setdefault(key, {})
            parts[ip.offset] = (bytes(ip.data), not ip.mf)
            payload = _reassemble(parts)
            if payload is None:
                return None
            del fragments[key]
            cls = {dpkt.ip.IP_PROTO_UDP: dpkt.udp.UDP, dpkt.ip.IP_PROTO_TCP: dpkt.tcp.TCP}.get(ip.p)
            return src, dst, ip.p, cls(payload) if cls else payload
        return src, dst, ip.p, ip.data
    if isinstance(ip, dpkt.ip6.IP6):
        return _addr(ip.src), _addr(ip.dst), ip.nxt, ip.data
    return None


def _reassemble(parts: dict[int, tuple[bytes, bool]]) -> bytes | None:
    out, pos, last = bytearray(), 0, False
    for offset in sorted(parts):
        data, is_last = parts[offset]
        if offset > pos:
            return None
        out += data[pos - offset:]
        pos = max(pos, offset + len(data))
        last = last or is_last
    return bytes(out) if last else None


def _addr(raw: bytes) -> str:
    return str(ipaddress.ip_address(raw))


def _packets(path: str, kind: str):
    """(index, time, linktype, frame bytes) of every packet of a pcap/pcapng file."""
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    with fh:
        try:
            reader = dpkt.pcap.Reader(fh) if kind == "pcap" else dpkt.pcapng.Reader(fh)
        except (ValueError, dpkt.UnpackError, struct.error) as exc:
            raise CaptureError(f"{path}: not a readable {kind} file ({exc})") from None
        linktype = reader.datalink()
        if linktype not in _LINKTYPES:
            raise CaptureError(f"{path}: link type {linktype} is not supported (Ethernet, Linux cooked SLL/SLL2, "
                               f"raw IPv4/IPv6, BSD loopback, 802.11 with or without radiotap are)")
        try:
            for i, (ts, buf) in enumerate(reader, start=1):
                yield i, float(ts), linktype, buf
        except (dpkt.UnpackError, struct.error, ValueError):
            return  # a capture cut short mid-packet: keep what came before


# -- navdata -----------------------------------------------------------------------------------------------


def _natural_key(name: str) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


class _PortSegments:
    """The UDP or TCP segments from or to ``port`` in a pcap/pcapng capture, in file order, as
    ``(packet number, time, source address, destination address, segment)`` (IPv4 fragments
    reassembled); `other` counts the packets that are not such a segment (unparsable, another
    protocol or port). Fragments of an unfinished datagram are neither."""

    def __init__(self, path: str, kind: str, port: int, proto: int, segment_type: type) -> None:
        self._path, self._kind, self._port = path, kind, port
        self._proto, self._type = proto, segment_type
        self.other = 0

    def __iter__(self):  # type: ignore[no-untyped-def]
        fragments: dict = {}
        for i, ts, linktype, buf in _packets(self._path, self._kind):
            try:
                tp = _transport(_ip_of(linktype, buf), fragments)
            except (dpkt.UnpackError, struct.error, ValueError, IndexError):
                self.other += 1
                continue
            if tp is None:
                continue
            src, dst, proto, seg = tp
            if proto != self._proto or not isinstance(seg, self._type) or self._port not in (seg.sport, seg.dport):
                self.other += 1
                continue
            yield i, ts, src, dst, seg


def read_navdata_capture(path: str, *, port: int = NAVDATA_PORT) -> NavdataCapture:
    """The navdata datagrams of ``path`` (see the module docstring).

    Raises
    ------
    CaptureError
        Unreadable, not one of the accepted kinds, an empty directory, an unsupported link type.
    """
    kind = capture_kind(path)
    if kind == "directory":
        names = sorted((n for n in os.listdir(path) if os.path.isfile(os.path.join(path, n))), key=_natural_key)
        if not names:
            raise CaptureError(f"{path}: an empty directory; expected files each holding one navdata packet")
        datagrams = []
        for n in names:
            try:
                with open(os.path.join(path, n), "rb") as fh:
                    datagrams.append(Datagram(None, fh.read(), n))
            except OSError as exc:
                raise CaptureError(f"{os.path.join(path, n)}: cannot read it ({exc.strerror or exc})") from None
        return NavdataCapture("directory", datagrams)
    if kind == "navdata":
        with open(path, "rb") as fh:
            return NavdataCapture("raw", [Datagram(None, fh.read(), os.path.basename(path))])
    if kind not in ("pcap", "pcapng"):
        raise CaptureError(f"{path} is not a navdata capture: expected a pcap/pcapng file, a raw navdata packet "
                           f"(starting 88 77 66 55, the magic 0x55667788) or a directory of them; got "
                           f"{_describe_head(path)}")
    datagrams, triggers = [], 0
    segments = _PortSegments(path, kind, port, dpkt.ip.IP_PROTO_UDP, dpkt.udp.UDP)
    for i, ts, src, dst, udp in segments:
        data = bytes(udp.data)
        if udp.dport == port and data == _TRIGGER:
            triggers += 1
            continue
        datagrams.append(Datagram(ts, data, f"{kind} packet {i} {src}:{udp.sport} -> {dst}:{udp.dport}"))
    return NavdataCapture(kind, datagrams, triggers=triggers, other_packets=segments.other)


# -- video ----------------------------------------------------------------------------------------------------


@dataclass
class _Flow:
    name: str
    segments: list[tuple[int, float, bytes]] = field(default_factory=list)  # (absolute offset, t, data)
    base: int | None = None  # sequence number of stream offset 0
    high: int = 0  # highest stream offset seen (for unwrapping 32-bit sequence numbers)


def _unwrap(flow: _Flow, seq: int) -> int:
    if flow.base is None:
        flow.base = seq
    near = (flow.base + flow.high) % _SEQ_MOD
    delta = (seq - near + (1 << 31)) % _SEQ_MOD - (1 << 31)
    return flow.high + delta


def _assemble(flow: _Flow) -> TcpStream:
    order = sorted(range(len(flow.segments)), key=lambda k: (flow.segments[k][0], k))
    out_of_order = sum(1 for a, b in zip(flow.segments, flow.segments[1:]) if b[0] < a[0])
    pieces: list[StreamPiece] = []
    run, times = bytearray(), []
    start = cursor = None
    retrans = gaps = 0
    for k in order:
        offset, t, data = flow.segments[k]
        if cursor is None:
            start = cursor = offset
        end = offset + len(data)
        if end <= cursor:
            retrans += len(data)
            continue
        if offset > cursor:
            pieces.append(StreamPiece(start, bytes(run), tuple(times)))  # type: ignore[arg-type]
            gaps += offset - cursor
            run, times, start = bytearray(), [], offset
            cursor = offset
        retrans += cursor - offset
        times.append((cursor, t))
        run += data[cursor - offset:]
        cursor = end
    if run:
        pieces.append(StreamPiece(start, bytes(run), tuple(times)))  # type: ignore[arg-type]
    return TcpStream(flow.name, pieces, retransmitted_bytes=retrans, gap_bytes=gaps, out_of_order_segments=out_of_order)


def read_video_capture(path: str, *, port: int = VIDEO_PORT) -> VideoCapture:
    """The video byte streams of ``path`` (see the module docstring).

    Raises
    ------
    CaptureError
        Unreadable, a directory, not one of the accepted kinds, an unsupported link type.
    """
    kind = capture_kind(path)
    if kind == "video":
        with open(path, "rb") as fh:
            data = fh.read()
        return VideoCapture("raw", [TcpStream(os.path.basename(path), [StreamPiece(0, data)])])
    if kind not in ("pcap", "pcapng"):
        what = "a directory" if kind == "directory" else _describe_head(path)
        raise CaptureError(f"{path} is not a video capture: expected a pcap/pcapng file or a raw dump of the TCP "
                           f"{VIDEO_PORT} stream (PaVE frames, the signature 'PaVE' in its first 64 kB); got {what}")
    flows: dict[tuple, _Flow] = {}
    done: list[_Flow] = []
    segments = _PortSegments(path, kind, port, dpkt.ip.IP_PROTO_TCP, dpkt.tcp.TCP)
    for _, ts, src, dst, tcp in segments:
        if tcp.sport != port:
            continue  # the client's side carries no video (requests and ACKs)
        key = (src, tcp.sport, dst, tcp.dport)
        flow = flows.get(key)
        if tcp.flags & dpkt.tcp.TH_SYN:
            if flow is not None and flow.segments:
                done.append(flow)  # a new connection on the same addresses
            flow = flows[key] = _Flow(f"{src}:{tcp.sport} -> {dst}:{tcp.dport}")
            flow.base = (tcp.seq + 1) % _SEQ_MOD
            continue
        if flow is None:
            flow = flows[key] = _Flow(f"{src}:{tcp.sport} -> {dst}:{tcp.dport}")
        data = bytes(tcp.data)
        if data:
            offset = _unwrap(flow, tcp.seq)
            flow.segments.append((offset, ts, data))
            flow.high = max(flow.high, offset + len(data))
    streams = [_assemble(f) for f in done + list(flows.values()) if f.segments]
    first_t = {id(s): (s.pieces[0].times[0][1] if s.pieces and s.pieces[0].times else 0.0) for s in streams}
    streams.sort(key=lambda s: first_t[id(s)])
    return VideoCapture(kind, streams, other_packets=segments.other)
