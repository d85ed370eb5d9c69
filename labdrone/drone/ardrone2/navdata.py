"""Navdata of the AR.Drone 2.0 (UDP 5554): packet parser, unit/frame conversion, packet builder.

Layout (reference/ardrone2-protocol.md, ARDroneLib ``navdata_common.h``), little-endian: header
u32 magic 0x55667788, u32 state, u32 sequence, u32 vision flag; then options, each u16 tag, u16
size (the size counts the 4-byte option header); the last is the checksum option (tag 0xFFFF,
size 8, u32 = sum of every preceding byte as uint8, mod 2^32). Options are found by tag and
skipped by size, never by an assumed size (tag 27 changed size with firmware 2.4.8).

Every option is located when a packet is parsed (`NavdataPacket.spans`) and decoded with its
precompiled layout (`navdata_options`): the demo, time and phys-measures options at once (the
sample needs them), any other on request (`NavdataPacket.option`), one ``unpack_from`` each.
`NavdataParser` remembers the option layouts it has seen: the drone sends the same options packet
after packet, so a packet whose option headers equal a remembered layout is checked with a single
``unpack_from`` of the header words instead of a walk option by option. `parse_packet` always walks.

Conversion to `labdrone.drone.types.NavdataSample` happens here and nowhere else. The AR.Drone
reports FRD body quantities (ardrone_autonomy's driver negates theta, psi, vy, vz and phys_accs y/z
to get the FLU/counter-clockwise ones): theta > 0 nose up, phi > 0 right side down, psi > 0
clockwise from above, vy > 0 to the right, vz > 0 down, accelerometers in milli-g along x forward,
y right, z down (about -1000 mg on z at rest). So, in the z-up frames of
``labdrone.geometry``: roll = phi, pitch = -theta, yaw = -psi, vy = -vy, vz = -vz,
ay = -acc_y, az = -acc_z. Demo altitude is taken as mm (most clients; some sources say cm).
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass

import numpy as np

from labdrone.drone.types import ControlState, NavdataSample, StateBit
from labdrone.geometry import wrap_angle

from . import navdata_options as options
from .errors import ProtocolError

__all__ = [
    "NAVDATA_MAGIC",
    "MAX_PACKET_BYTES",
    "TAG_DEMO",
    "TAG_TIME",
    "TAG_PHYS_MEASURES",
    "TAG_CHECKSUM",
    "NAVDATA_TRIGGER",
    "GRAVITY_M_S2",
    "DemoOption",
    "PhysMeasures",
    "NavdataPacket",
    "NavdataParser",
    "parse_packet",
    "to_sample",
    "checksum",
    "build_packet",
    "demo_option",
    "demo_option_from_sample",
    "time_option",
    "decode_time",
    "phys_measures_option",
]

NAVDATA_MAGIC = 0x55667788
MAX_PACKET_BYTES = 4096
TAG_DEMO = 0
TAG_TIME = 1
TAG_PHYS_MEASURES = 3
TAG_CHECKSUM = 0xFFFF
NAVDATA_TRIGGER = b"\x01\x00\x00\x00"  # sent to 5554 to start (and keep) the stream
GRAVITY_M_S2 = 9.80665  # one g, for the milli-g accelerometers

_HEADER = struct.Struct("<IIII")
_OPTION_HEADER = struct.Struct("<HH")
_U32 = struct.Struct("<I")
_DEMO = struct.Struct("<IIfffifffI")  # ctrl_state .. num_frames: bytes 4..44 of the option
DEMO_SIZE = 148  # full option size on the wire (the camera matrices follow num_frames)
_PHYS = struct.Struct("<fH3f3fIII")  # packed: 42 bytes after the option header (size 46)
_TIME_US_BITS = 21


@dataclass(frozen=True)
class DemoOption:
    """The demo option (tag 0) in the drone's own units and FRD signs.

    Attributes
    ----------
    ctrl_state : int
        ``major << 16 | minor``.
    battery_percent : int
        0-100.
    theta_mdeg, phi_mdeg, psi_mdeg : float
        Pitch (nose up +), roll (right side down +), heading (clockwise +), millidegrees.
    altitude_mm : int
        Ultrasound altitude (mm).
    vx_mm_s, vy_mm_s, vz_mm_s : float
        Body velocities, FRD (mm/s).
    num_frames : int
        Frame counter of the on-board video pipeline.
    """

    ctrl_state: int
    battery_percent: int
    theta_mdeg: float
    phi_mdeg: float
    psi_mdeg: float
    altitude_mm: int
    vx_mm_s: float
    vy_mm_s: float
    vz_mm_s: float
    num_frames: int

    @property
    def control_major(self) -> int:
        return self.ctrl_state >> 16

    @property
    def control_minor(self) -> int:
        return self.ctrl_state & 0xFFFF


@dataclass(frozen=True)
class PhysMeasures:
    """The physical-measures option (tag 3): accelerometers (milli-g, FRD) and gyros (deg/s, FRD)."""

    accs_mg: tuple[float, float, float]
    gyros_deg_s: tuple[float, float, float]


@dataclass(frozen=True)
class NavdataPacket:
    """One parsed navdata packet.

    Attributes
    ----------
    state : StateBit
        Header state word.
    seq : int
        Sequence number.
    vision : int
        Vision flag of the header.
    tags : tuple of int
        Option tags in wire order (the checksum's included).
    demo, time_s, phys : optional
        The decoded demo option, the drone's clock from the time option (s), the phys-measures option.
    spans : tuple of (tag, offset, size)
        Every option in wire order: its tag, the offset of its header in `raw`, its size (header
        included).
    raw : bytes
        The datagram.
    checksum_ok : bool or None
        The checksum option's verdict; None without a checksum option. Only False when parsed with
        ``check_checksum=False`` (otherwise a mismatch raises).
    """

    state: StateBit
    seq: int
    vision: int
    tags: tuple[int, ...]
    demo: DemoOption | None = None
    time_s: float | None = None
    phys: PhysMeasures | None = None
    spans: tuple[tuple[int, int, int], ...] = ()
    raw: bytes = b""
    checksum_ok: bool | None = None

    @property
    def bootstrap(self) -> bool:
        """The drone waits for the navdata_demo configuration (state bit 11)."""
        return bool(self.state & StateBit.NAVDATA_BOOTSTRAP)

    @property
    def unknown_tags(self) -> tuple[int, ...]:
        """Tags of options without a known layout (skipped by their size), in wire order."""
        return tuple(t for t in self.tags if t != TAG_CHECKSUM and t not in options.LAYOUTS)

    def option(self, tag: int) -> tuple | None:
        """The values of the first option ``tag`` in field order (`navdata_options.LAYOUTS`), or
        None if the packet has none or its tag is unknown."""
        for t, offset, size in self.spans:
            if t == tag:
                return options.decode_option(tag, self.raw, offset, size)
        return None


def checksum(data: bytes) -> int:
    """Sum of the bytes as uint8, mod 2^32 (the checksum option's value)."""
    return int(np.frombuffer(data, dtype=np.uint8).sum(dtype=np.uint64)) & 0xFFFFFFFF


def decode_time(raw: int) -> float:
    """The time option's u32: top 11 bits seconds, low 21 bits microseconds -> seconds."""
    return (raw >> _TIME_US_BITS) + (raw & ((1 << _TIME_US_BITS) - 1)) * 1e-6


@dataclass(frozen=True)
class _Layout:
    """Where the options of a packet are, found by a walk and reusable for every packet whose
    option headers are the same words at the same offsets."""

    size: int
    spans: tuple[tuple[int, int, int], ...]
    tags: tuple[int, ...]
    words: tuple[int, ...]  # each option header read as u32 (tag | size << 16), in wire order
    check: struct.Struct | None  # header + every option header word + the checksum value (if any)
    checksum_at: int  # offset of the checksum option, -1 if none
    demo_at: int
    time_at: int
    phys_at: int


def _check_body(tag: int, size: int, seq: int) -> None:
    """The demo, time and phys-measures options must hold the fields the sample needs."""
    body = size - _OPTION_HEADER.size
    if tag == TAG_DEMO and body < _DEMO.size:
        raise ProtocolError(f"navdata seq {seq}: demo option size {size}; expected at least {_DEMO.size + 4}")
    if tag == TAG_TIME and body < 4:
        raise ProtocolError(f"navdata seq {seq}: time option size {size}; expected 8")
    if tag == TAG_PHYS_MEASURES and body < _PHYS.size:
        raise ProtocolError(f"navdata seq {seq}: phys_measures option size {size}; expected {_PHYS.size + 4}")


def _walk(data: bytes, n: int, seq: int, *, remember: bool = False) -> _Layout:
    """Locate and check every option of a packet of ``n`` bytes (header already checked);
    ``remember``: also compile the struct that re-checks the layout in one unpack."""
    spans: list[tuple[int, int, int]] = []
    first: dict[int, int] = {}
    checksum_at = -1
    pos = _HEADER.size
    unpack = _OPTION_HEADER.unpack_from
    while pos < n:
        if checksum_at >= 0:
            raise ProtocolError(f"navdata seq {seq}: {n - pos} bytes after the checksum option")
        if pos + _OPTION_HEADER.size > n:
            raise ProtocolError(f"navdata seq {seq}: option header at byte {pos} runs past the end ({n})")
        tag, size = unpack(data, pos)
        if size < _OPTION_HEADER.size or pos + size > n:
            raise ProtocolError(f"navdata seq {seq}: option tag {tag} at byte {pos} has size {size}; "
                                f"expected 4..{n - pos}")
        if tag not in first:
            if tag == TAG_CHECKSUM:
                if size != 8:
                    raise ProtocolError(f"navdata seq {seq}: checksum option size expected 8; got {size}")
                checksum_at = pos
            elif tag <= TAG_PHYS_MEASURES:
                _check_body(tag, size, seq)
            first[tag] = pos
        spans.append((tag, pos, size))
        pos += size
    check = None
    if remember:  # magic, state, seq, vision, each option header word (its body skipped), the checksum
        fmt = "<IIII" + "".join("II" if t == TAG_CHECKSUM else f"I{s - 4}x" for t, _, s in spans)
        check = struct.Struct(fmt)
    return _Layout(size=n, spans=tuple(spans), tags=tuple([t for t, _, _ in spans]),
                   words=tuple([t | s << 16 for t, _, s in spans]), check=check, checksum_at=checksum_at,
                   demo_at=first.get(TAG_DEMO, -1), time_at=first.get(TAG_TIME, -1),
                   phys_at=first.get(TAG_PHYS_MEASURES, -1))


def _check_header(data: bytes) -> int:
    n = len(data)
    if n < _HEADER.size + 8:
        raise ProtocolError(f"navdata packet of {n} bytes is shorter than header + checksum (24)")
    if n > MAX_PACKET_BYTES:
        raise ProtocolError(f"navdata packet of {n} bytes exceeds {MAX_PACKET_BYTES}")
    return n


def _finish(data: bytes, lay: _Layout, state: int, seq: int, vision: int, checksum_value: int | None, *,
            require_checksum: bool, check_checksum: bool) -> NavdataPacket:
    """Checksum verdict and the demo / time / phys options of a located packet."""
    ok = None
    if lay.checksum_at >= 0:
        # sum of the bytes before the checksum option as uint8, mod 2^32
        # (at most MAX_PACKET_BYTES x 255 < 2^32: a uint32 accumulator is exact, and cheaper)
        expected = int(np.add.reduce(np.frombuffer(data, np.uint8, lay.checksum_at), dtype=np.uint32))
        ok = checksum_value == expected
        if not ok and check_checksum:
            raise ProtocolError(f"navdata seq {seq}: checksum expected {expected}; got {checksum_value}")
    elif require_checksum:
        raise ProtocolError(f"navdata seq {seq}: no checksum option")
    demo = None if lay.demo_at < 0 else DemoOption(*_DEMO.unpack_from(data, lay.demo_at + 4))
    time_s = None if lay.time_at < 0 else decode_time(_U32.unpack_from(data, lay.time_at + 4)[0])
    phys = None
    if lay.phys_at >= 0:
        v = _PHYS.unpack_from(data, lay.phys_at + 4)
        phys = PhysMeasures(accs_mg=(v[2], v[3], v[4]), gyros_deg_s=(v[5], v[6], v[7]))
    return NavdataPacket(state=_state_flags(state), seq=seq, vision=vision, tags=lay.tags, demo=demo, time_s=time_s,
                         phys=phys, spans=lay.spans, raw=data, checksum_ok=ok)


# The state word changes a few times a flight; building its IntFlag costs ~1 us a packet.
_state_flags = functools.lru_cache(maxsize=256)(StateBit)


def parse_packet(data: bytes, *, require_checksum: bool = True, check_checksum: bool = True) -> NavdataPacket:
    """Parse one navdata datagram (walking its options; `NavdataParser` is faster on a stream).

    Parameters
    ----------
    data : bytes
        The UDP payload.
    require_checksum : bool
        A packet without a checksum option is an error.
    check_checksum : bool
        A checksum that does not match is an error; False: the packet is returned with
        ``checksum_ok`` False (for decoding tools).

    Raises
    ------
    ProtocolError
        Too short or too long, wrong magic, an option header that runs past the end or a size
        below 4, a demo/time/phys option too short for its fields, a checksum that does not match,
        a missing checksum option (with ``require_checksum``), or bytes after the checksum.
    """
    data = bytes(data)
    n = _check_header(data)
    magic, state, seq, vision = _HEADER.unpack_from(data, 0)
    if magic != NAVDATA_MAGIC:
        raise ProtocolError(f"navdata magic: expected 0x{NAVDATA_MAGIC:08x}; got 0x{magic:08x}")
    lay = _walk(data, n, seq)
    value = _U32.unpack_from(data, lay.checksum_at + 4)[0] if lay.checksum_at >= 0 else None
    return _finish(data, lay, state, seq, vision, value, require_checksum=require_checksum,
                   check_checksum=check_checksum)


class NavdataParser:
    """`parse_packet` for a stream: remembers the last ``max_layouts`` option layouts it walked.

    A packet of a remembered size whose option header words all equal the remembered ones has the
    same structure as a packet already checked, so one ``unpack_from`` replaces the walk; the
    checksum and the decoded options are computed for every packet. Same results and errors as
    `parse_packet`. Not thread-safe: one parser per receiving thread.
    """

    def __init__(self, *, max_layouts: int = 8) -> None:
        self._layouts: dict[int, _Layout] = {}
        self._max_layouts = max(int(max_layouts), 1)
        self.walks = 0

    def parse(self, data: bytes, *, require_checksum: bool = True, check_checksum: bool = True) -> NavdataPacket:
        """Parse one datagram (see `parse_packet`)."""
        data = bytes(data)
        n = len(data)
        lay = self._layouts.get(n)
        if lay is not None and lay.check is not None:
            v = lay.check.unpack_from(data, 0)
            if v[0] == NAVDATA_MAGIC and v[4:4 + len(lay.words)] == lay.words:
                value = v[-1] if lay.checksum_at >= 0 else None
                return _finish(data, lay, v[1], v[2], v[3], value, require_checksum=require_checksum,
                               check_checksum=check_checksum)
        _check_header(data)
        magic, state, seq, vision = _HEADER.unpack_from(data, 0)
        if magic != NAVDATA_MAGIC:
            raise ProtocolError(f"navdata magic: expected 0x{NAVDATA_MAGIC:08x}; got 0x{magic:08x}")
        lay = _walk(data, n, seq, remember=True)
        self.walks += 1
        if len(self._layouts) >= self._max_layouts:
            self._layouts.pop(next(iter(self._layouts)))
        self._layouts[n] = lay
        value = _U32.unpack_from(data, lay.checksum_at + 4)[0] if lay.checksum_at >= 0 else None
        return _finish(data, lay, state, seq, vision, value, require_checksum=require_checksum,
                       check_checksum=check_checksum)


def _check_finite(named: tuple[tuple[str, float], ...]) -> None:
    for where, v in named:
        if not math.isfinite(v):
            raise ProtocolError(f"navdata {where}: expected a finite number; got {v!r}")


def to_sample(packet: NavdataPacket, *, t_capture: float, t_received: float) -> NavdataSample:
    """The packet as a `NavdataSample` in SI and the z-up frames (see the module docstring).

    Raises
    ------
    ProtocolError
        No demo option (a bootstrap packet), an unknown control state, a non-finite value.
    """
    d = packet.demo
    if d is None:
        raise ProtocolError(f"navdata seq {packet.seq}: no demo option to convert (bootstrap packet?)")
    try:
        control_state = ControlState(d.control_major)
    except ValueError:
        raise ProtocolError(f"navdata seq {packet.seq}: control state {d.control_major}; expected 0..9") from None
    accs = packet.phys.accs_mg if packet.phys is not None else (0.0, 0.0, 0.0)
    # one test for the common case: a sum of finite values is finite unless it overflows
    if not math.isfinite(d.phi_mdeg + d.theta_mdeg + d.psi_mdeg + d.vx_mm_s + d.vy_mm_s + d.vz_mm_s + sum(accs)):
        _check_finite(tuple(("phys_accs", a) for a in accs) + (
            ("phi", d.phi_mdeg), ("theta", d.theta_mdeg), ("psi", d.psi_mdeg), ("vx", d.vx_mm_s),
            ("vy", d.vy_mm_s), ("vz", d.vz_mm_s)))
    ax, ay, az = 0.0, 0.0, GRAVITY_M_S2
    if packet.phys is not None:
        acc_x, acc_y, acc_z = (a * 1e-3 * GRAVITY_M_S2 for a in accs)
        ax, ay, az = acc_x, -acc_y, -acc_z  # FRD -> FLU
    return NavdataSample(
        t_capture=t_capture, t_received=t_received, seq=packet.seq, state=packet.state,
        control_state=control_state, battery=min(max(d.battery_percent / 100.0, 0.0), 1.0),
        roll=math.radians(d.phi_mdeg * 1e-3),
        pitch=-math.radians(d.theta_mdeg * 1e-3),
        yaw=float(wrap_angle(-math.radians(d.psi_mdeg * 1e-3))),
        altitude=d.altitude_mm * 1e-3,
        vx=d.vx_mm_s * 1e-3, vy=-d.vy_mm_s * 1e-3,
        vz=-d.vz_mm_s * 1e-3,
        ax=ax, ay=ay, az=az,
    )


# ------------------------------------------------------------------------------------------------
# Building packets (the emulator and the tests)
# ------------------------------------------------------------------------------------------------


def build_packet(*, state: int, seq: int, vision: int = 0, options: tuple[bytes, ...] = ()) -> bytes:
    """Header + the given encoded options + the checksum option."""
    body = _HEADER.pack(NAVDATA_MAGIC, int(state) & 0xFFFFFFFF, seq & 0xFFFFFFFF, vision) + b"".join(options)
    return body + _OPTION_HEADER.pack(TAG_CHECKSUM, 8) + struct.pack("<I", checksum(body))


def demo_option(d: DemoOption) -> bytes:
    """The 148-byte demo option (camera matrices zero: no tag detection)."""
    fields = _DEMO.pack(d.ctrl_state, d.battery_percent, d.theta_mdeg, d.phi_mdeg, d.psi_mdeg,
                        d.altitude_mm, d.vx_mm_s, d.vy_mm_s, d.vz_mm_s, d.num_frames)
    pad = DEMO_SIZE - _OPTION_HEADER.size - len(fields)
    return _OPTION_HEADER.pack(TAG_DEMO, DEMO_SIZE) + fields + bytes(pad)


def demo_option_from_sample(s: NavdataSample, *, minor: int = 0, num_frames: int = 0) -> DemoOption:
    """The inverse of `to_sample`'s demo part: SI/z-up back to the drone's units and FRD signs."""
    return DemoOption(
        ctrl_state=(int(s.control_state) << 16) | (minor & 0xFFFF),
        battery_percent=int(round(min(max(s.battery, 0.0), 1.0) * 100.0)),
        theta_mdeg=-math.degrees(s.pitch) * 1e3, phi_mdeg=math.degrees(s.roll) * 1e3,
        psi_mdeg=-math.degrees(s.yaw) * 1e3, altitude_mm=int(round(s.altitude * 1e3)),
        vx_mm_s=s.vx * 1e3, vy_mm_s=-s.vy * 1e3, vz_mm_s=-s.vz * 1e3, num_frames=num_frames,
    )


def time_option(t: float) -> bytes:
    """Time option (tag 1) for the drone's clock ``t`` (s, wraps after 2048 s as on the drone)."""
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"time_option: t must be finite and >= 0; got {t!r}")
    seconds = int(t)
    us = min(int(round((t - seconds) * 1e6)), 999_999)
    raw = ((seconds & 0x7FF) << _TIME_US_BITS) | us
    return _OPTION_HEADER.pack(TAG_TIME, 8) + struct.pack("<I", raw)


def phys_measures_option(*, ax: float, ay: float, az: float,
                         gyros_deg_s: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> bytes:
    """Phys-measures option (tag 3, 46 bytes) from FLU specific force (m/s^2) and FRD gyros (deg/s)."""
    k = 1e3 / GRAVITY_M_S2
    fields = _PHYS.pack(25.0, 300, ax * k, -ay * k, -az * k, *gyros_deg_s, 0, 0, 0)
    return _OPTION_HEADER.pack(TAG_PHYS_MEASURES, _OPTION_HEADER.size + _PHYS.size) + fields
