"""Navdata parsing: layout, checksum, option skipping, malformed packets, SI and z-up conversion."""

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labdrone.drone.ardrone2 import navdata as nd
from labdrone.drone.ardrone2.errors import ProtocolError
from labdrone.drone.types import ControlState, NavdataSample, StateBit


def _demo(**over):
    d = dict(ctrl_state=(3 << 16) | 0, battery_percent=87, theta_mdeg=10000.0, phi_mdeg=-5000.0,
             psi_mdeg=90000.0, altitude_mm=1234, vx_mm_s=500.0, vy_mm_s=250.0, vz_mm_s=-100.0, num_frames=42)
    d.update(over)
    return nd.DemoOption(**d)


def _packet(*options, state=int(StateBit.FLYING | StateBit.NAVDATA_DEMO), seq=7):
    return nd.build_packet(state=state, seq=seq, vision=1, options=options)


def test_header_and_demo_option_layout_by_hand():
    """Byte offsets of the reference: magic, state, seq, vision; demo tag 0 size 148; checksum last."""
    data = _packet(nd.demo_option(_demo()))
    assert struct.unpack_from("<IIII", data, 0) == (0x55667788, int(StateBit.FLYING | StateBit.NAVDATA_DEMO), 7, 1)
    assert struct.unpack_from("<HH", data, 16) == (0, 148)
    o = 16
    assert struct.unpack_from("<I", data, o + 4)[0] == 3 << 16
    assert struct.unpack_from("<I", data, o + 8)[0] == 87
    assert struct.unpack_from("<f", data, o + 12)[0] == 10000.0  # theta
    assert struct.unpack_from("<i", data, o + 24)[0] == 1234  # altitude
    assert struct.unpack_from("<f", data, o + 28)[0] == 500.0  # vx
    assert struct.unpack_from("<I", data, o + 40)[0] == 42  # num_frames
    assert struct.unpack_from("<HHI", data, len(data) - 8) == (0xFFFF, 8, sum(data[:-8]))
    assert len(data) == 16 + 148 + 8


def test_demo_to_sample_units_and_signs():
    """mdeg -> rad, mm -> m, mm/s -> m/s; FRD -> z-up: pitch = -theta, yaw = -psi, vy = -vy, vz = -vz."""
    p = nd.parse_packet(_packet(nd.demo_option(_demo())))
    s = nd.to_sample(p, t_capture=1.0, t_received=1.04)
    assert (s.t_capture, s.t_received, s.seq) == (1.0, 1.04, 7)
    assert s.control_state == ControlState.FLYING and s.flying
    assert s.battery == pytest.approx(0.87)
    assert s.roll == pytest.approx(math.radians(-5.0), abs=1e-9)
    assert s.pitch == pytest.approx(math.radians(-10.0), abs=1e-9)  # theta +10 deg is nose up
    assert s.yaw == pytest.approx(math.radians(-90.0), abs=1e-9)  # psi +90 deg is clockwise
    assert s.altitude == pytest.approx(1.234)
    assert (s.vx, s.vy, s.vz) == pytest.approx((0.5, -0.25, 0.1))


def test_sample_round_trip_through_the_wire():
    """demo_option_from_sample inverts to_sample to float32 precision (and 1 mm, 1 % rounding)."""
    s = NavdataSample(t_capture=0.0, t_received=0.0, seq=3, state=StateBit.FLYING, control_state=ControlState.HOVERING,
                      battery=0.5, roll=0.05, pitch=-0.1, yaw=2.9, altitude=0.8504, vx=0.3, vy=-0.2, vz=0.05)
    back = nd.to_sample(nd.parse_packet(nd.build_packet(state=int(s.state), seq=3, options=(
        nd.demo_option(nd.demo_option_from_sample(s)),))), t_capture=0.0, t_received=0.0)
    for name in ("roll", "pitch", "yaw", "vx", "vy", "vz"):
        assert getattr(back, name) == pytest.approx(getattr(s, name), abs=1e-6)  # float32 of mdeg / mm/s
    assert back.altitude == pytest.approx(0.850, abs=1e-9)  # integer mm
    assert back.control_state == ControlState.HOVERING and back.battery == 0.5


def test_time_and_phys_measures_options():
    """Time: top 11 bits s, low 21 bits us. phys_accs milli-g FRD -> FLU m/s^2 (+g on az at rest)."""
    raw = (37 << 21) | 250_000
    assert nd.decode_time(raw) == pytest.approx(37.25)
    p = nd.parse_packet(_packet(nd.demo_option(_demo()), nd.time_option(37.25),
                                nd.phys_measures_option(ax=0.5, ay=-0.3, az=9.80665)))
    assert p.time_s == pytest.approx(37.25, abs=1e-6)
    assert p.phys.accs_mg[2] == pytest.approx(-1000.0, abs=1e-3)  # FRD z is down: -1 g at rest
    assert p.phys.accs_mg[1] == pytest.approx(0.3 / nd.GRAVITY_M_S2 * 1e3, rel=1e-6)
    s = nd.to_sample(p, t_capture=0.0, t_received=0.0)
    assert (s.ax, s.ay, s.az) == pytest.approx((0.5, -0.3, 9.80665), abs=1e-5)
    assert struct.unpack_from("<HH", nd.phys_measures_option(ax=0, ay=0, az=0), 0) == (3, 46)


def test_unknown_options_are_skipped_by_their_size():
    """A tag 27 of an odd size before the demo option does not disturb the demo fields."""
    odd = struct.pack("<HH", 27, 4 + 13) + bytes(range(13))
    p = nd.parse_packet(_packet(odd, nd.demo_option(_demo(altitude_mm=777))))
    assert p.tags == (27, 0, 0xFFFF)
    assert p.demo.altitude_mm == 777


def test_bootstrap_packet_has_no_sample():
    """Header + checksum only, bit 11 set: parses, is flagged bootstrap, has nothing to convert."""
    p = nd.parse_packet(nd.build_packet(state=int(StateBit.NAVDATA_BOOTSTRAP), seq=1))
    assert p.bootstrap and p.demo is None and p.tags == (0xFFFF,)
    with pytest.raises(ProtocolError, match="no demo option"):
        nd.to_sample(p, t_capture=0.0, t_received=0.0)


def _corrupt_checksum(data):
    b = bytearray(data)
    b[30] ^= 0x01
    return bytes(b)


def _patch(data, offset, fmt, value):
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


GOOD = _packet(nd.demo_option(_demo()))


@pytest.mark.parametrize("bad, words", [
    (GOOD[:20], "shorter"),
    (GOOD + bytes(5000), "exceeds"),
    (_patch(GOOD, 0, "<I", 0x11223344), "magic"),
    (_corrupt_checksum(GOOD), "checksum expected"),
    (GOOD[:-8], "no checksum"),
    (GOOD[:-6], "runs past"),
    (GOOD[:-4], "size 8; expected 4..4"),
    (_patch(GOOD, 18, "<H", 2), "size 2"),
    (_patch(GOOD, 18, "<H", 4000), "size 4000"),
    (GOOD + b"\0\0\0\0", "after the checksum"),
    (nd.build_packet(state=0, seq=1, options=(struct.pack("<HH", 0, 20) + bytes(16),)), "demo option size"),
])
def test_malformed_packets_raise_protocol_errors_naming_the_fault(bad, words):
    """Each kind of damage raises ProtocolError (a ValueError) with a message saying what was wrong."""
    with pytest.raises(ProtocolError, match=words):
        nd.parse_packet(bad)
    assert issubclass(ProtocolError, ValueError)


def test_unknown_control_state_is_a_protocol_error():
    """A major control state outside 0..9 cannot become a NavdataSample."""
    p = nd.parse_packet(_packet(nd.demo_option(_demo(ctrl_state=12 << 16))))
    with pytest.raises(ProtocolError, match="control state 12"):
        nd.to_sample(p, t_capture=0.0, t_received=0.0)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.integers(0, 400))
def test_random_damage_raises_only_protocol_errors(noise, at):
    """Garbage, or a valid packet with bytes overwritten, parses or raises ProtocolError, nothing else."""
    for data in (noise, GOOD[:at] + noise[:20] + GOOD[at + 20:]):
        try:
            p = nd.parse_packet(data)
            if p.demo is not None:
                nd.to_sample(p, t_capture=0.0, t_received=0.0)
        except ProtocolError:
            pass
