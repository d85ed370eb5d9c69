"""Navdata of the AR.Drone 2.0 (UDP 5554): packet parser, unit/frame conversion, packet builder.

Layout (reference/ardrone2-protocol.md, ARDroneLib ``navdata_common.h``), little-endian: header
u32 magic 0x55667788, u32 state, u32 sequence, u32 vision flag; then options, each u16 tag, u16
size (the size counts the 4-byte option header); the last is the checksum option (tag 0xFFFF,
size 8, u32 = sum of every preceding byte as uint8, mod 2^32). Options are found by tag and
skipped by size, never by an assumed size (tag 27 changed size with firmware 2.4.8).

Conversion to `labdrone.drone.types.NavdataSample` happens here and nowhere else. The AR.Drone
reports FRD body quantities (ardrone_autonomy's driver negates theta, psi, vy, vz and phys_accs y/z
to get the FLU/counter-clockwise ones): theta > 0 nose up, phi > 0 right side down, psi > 0
clockwise from above, vy > 0 to the right, vz > 0 down, accelerometers in milli-g along x forward,
y right, z down (about -1000 mg on z at rest). So, in the z-up frames of
``labdrone.geometry``: roll = phi, pitch = -theta, yaw = -psi, vy = -vy, vz = -vz,
ay = -acc_y, az = -acc_z. Demo altitude is taken as mm (most clients; some sources say cm).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from labdrone.drone.types import ControlState, NavdataSample, StateBit
from labdrone.geometry import wrap_angle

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
    """

    state: StateBit
    seq: int
    vision: int
    tags: tuple[int, ...]
    demo: DemoOption | None = None
    time_s: float | None = None
    phys: PhysMeasures | None = None

    @property
    def bootstrap(self) -> bool:
        """The drone waits for the navdata_demo configuration (state bit 11)."""
        return bool(self.state & StateBit.NAVDATA_BOOTSTRAP)


def checksum(data: bytes) -> int:
    """Sum of the bytes as uint8, mod 2^32 (the checksum option's value)."""
    return int(np.frombuffer(data, dtype=np.uint8).sum(dtype=np.uint64)) & 0xFFFFFFFF


def decode_time(raw: int) -> float:
    """The time option's u32: top 11 bits seconds, low 21 bits microseconds -> seconds."""
    return (raw >> _TIME_US_BITS) + (raw & ((1 << _TIME_US_BITS) - 1)) * 1e-6


def parse_packet(data: bytes, *, require_checksum: bool = True) -> NavdataPacket:
    """Parse one navdata datagram.

    Raises
    ------
    ProtocolError
        Too short or too long, wrong magic, an option header that runs past the end or a size
        below 4, a demo/time/phys option too short for its fields, a checksum that does not match,
        a missing checksum option (with ``require_checksum``), or bytes after the checksum.
    """
    n = len(data)
    if n < _HEADER.size + 8:
        raise ProtocolError(f"navdata packet of {n} bytes is shorter than header + checksum (24)")
    if n > MAX_PACKET_BYTES:
        raise ProtocolError(f"navdata packet of {n} bytes exceeds {MAX_PACKET_BYTES}")
    magic, state, seq, vision = _HEADER.unpack_from(data, 0)
    if magic != NAVDATA_MAGIC:
        raise ProtocolError(f"navdata magic: expected 0x{NAVDATA_MAGIC:08x}; got 0x{magic:08x}")
    tags: list[int] = []
    demo = phys = None
    time_s = None
    have_checksum = False
    pos = _HEADER.size
    while pos < n:
        if have_checksum:
            raise ProtocolError(f"navdata seq {seq}: {n - pos} bytes after the checksum option")
        if pos + _OPTION_HEADER.size > n:
            raise ProtocolError(f"navdata seq {seq}: option header at byte {pos} runs past the end ({n})")
        tag, size = _OPTION_HEADER.unpack_from(data, pos)
        if size < _OPTION_HEADER.size or pos + size > n:
            raise ProtocolError(f"navdata seq {seq}: option tag {tag} at byte {pos} has size {size}; "
                                f"expected 4..{n - pos}")
        body = data[pos + _OPTION_HEADER.size:pos + size]
        if tag == TAG_CHECKSUM:
            if size != 8:
                raise ProtocolError(f"navdata seq {seq}: checksum option size expected 8; got {size}")
            (value,) = struct.unpack_from("<I", body, 0)
            expected = checksum(data[:pos])
            if value != expected:
                raise ProtocolError(f"navdata seq {seq}: checksum expected {expected}; got {value}")
            have_checksum = True
        elif tag == TAG_DEMO and demo is None:
            if len(body) < _DEMO.size:
                raise ProtocolError(f"navdata seq {seq}: demo option size {size}; expected at least {_DEMO.size + 4}")
            demo = DemoOption(*_DEMO.unpack_from(body, 0))
        elif tag == TAG_TIME and time_s is None:
            if len(body) < 4:
                raise ProtocolError(f"navdata seq {seq}: time option size {size}; expected 8")
            time_s = decode_time(struct.unpack_from("<I", body, 0)[0])
        elif tag == TAG_PHYS_MEASURES and phys is None:
            if len(body) < _PHYS.size:
                raise ProtocolError(f"navdata seq {seq}: phys_measures option size {size}; expected {_PHYS.size + 4}")
            v = _PHYS.unpack_from(body, 0)
            phys = PhysMeasures(accs_mg=(v[2], v[3], v[4]), gyros_deg_s=(v[5], v[6], v[7]))
        # any other tag: skipped by its size
        tags.append(tag)
        pos += size
    if require_checksum and not have_checksum:
        raise ProtocolError(f"navdata seq {seq}: no checksum option")
    return NavdataPacket(state=StateBit(state), seq=seq, vision=vision, tags=tuple(tags), demo=demo,
                         time_s=time_s, phys=phys)


def _finite(where: str, v: float) -> float:
    if not math.isfinite(v):
        raise ProtocolError(f"navdata {where}: expected a finite number; got {v!r}")
    return v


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
    ax, ay, az = 0.0, 0.0, GRAVITY_M_S2
    if packet.phys is not None:
        acc_x, acc_y, acc_z = (_finite("phys_accs", a) * 1e-3 * GRAVITY_M_S2 for a in packet.phys.accs_mg)
        ax, ay, az = acc_x, -acc_y, -acc_z  # FRD -> FLU
    return NavdataSample(
        t_capture=t_capture, t_received=t_received, seq=packet.seq, state=packet.state,
        control_state=control_state, battery=min(max(d.battery_percent / 100.0, 0.0), 1.0),
        roll=math.radians(_finite("phi", d.phi_mdeg) * 1e-3),
        pitch=-math.radians(_finite("theta", d.theta_mdeg) * 1e-3),
        yaw=float(wrap_angle(-math.radians(_finite("psi", d.psi_mdeg) * 1e-3))),
        altitude=d.altitude_mm * 1e-3,
        vx=_finite("vx", d.vx_mm_s) * 1e-3, vy=-_finite("vy", d.vy_mm_s) * 1e-3,
        vz=-_finite("vz", d.vz_mm_s) * 1e-3,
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
