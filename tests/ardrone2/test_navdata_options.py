"""Navdata option layouts (navdata_common.h) and the layout-remembering parser."""

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labdrone.drone.ardrone2 import navdata as nd
from labdrone.drone.ardrone2 import navdata_options as no
from labdrone.drone.ardrone2.errors import ProtocolError
from labdrone.drone.types import StateBit

# Option sizes ps-drone checks on real drones (ps_drone.py decode_ID0..27): an independent oracle
# for the layouts written from navdata_common.h.
REAL_SIZES = {0: 148, 1: 8, 2: 52, 3: 46, 4: 16, 5: 12, 6: 88, 7: 16, 8: 24, 9: (92, 76), 10: 56, 11: 16,
              12: 44, 13: 92, 14: 108, 15: 364, 16: 328, 17: 8, 18: 40, 19: 65, 20: 12, 21: 18, 22: 83,
              23: (64, 56), 24: 72, 25: 32, 26: 8, 27: 216}


def _demo():
    return nd.DemoOption(ctrl_state=4 << 16, battery_percent=80, theta_mdeg=1500.0, phi_mdeg=-800.0,
                         psi_mdeg=45000.0, altitude_mm=1000, vx_mm_s=120.0, vy_mm_s=-30.0, vz_mm_s=5.0, num_frames=10)


def full_packet(seq=5, **values):
    """Tags 0..27 and the checksum, as the 2.0 sends in full mode (2152 bytes); ``values``: option
    name -> field values for `encode_option`."""
    def option(tag):
        return no.encode_option(tag, values.get(no.LAYOUTS[tag].name))

    opts = [nd.demo_option(_demo()), nd.time_option(12.5), option(2), nd.phys_measures_option(ax=0.1, ay=0.0, az=9.8)]
    opts += [option(t) for t in range(4, 28)]
    return nd.build_packet(state=int(StateBit.FLYING), seq=seq, options=tuple(opts))


def test_layout_sizes_are_those_of_real_drones():
    """Every layout's wire size (and older sizes) equals what ps-drone checks on real drones."""
    for tag, size in REAL_SIZES.items():
        sizes = size if isinstance(size, tuple) else (size,)
        assert no.LAYOUTS[tag].sizes == sizes, no.LAYOUTS[tag].name
    assert no.layout_for(27, 12).name == "zimmu_3000" and no.layout_for(27, 216).name == "gps"
    assert len(full_packet()) == 16 + sum(max(np.atleast_1d(s)) for s in REAL_SIZES.values()) + 8 == 2152


def test_full_packet_every_option_located_and_decoded_by_name():
    """29 options in wire order; named fields round-trip through encode_option; SI conversions
    of known units (mdeg -> rad, mm -> m, milli-g -> m/s^2, tsecdec -> s)."""
    data = full_packet(pwm={"motor": [10, 20, 30, 40], "current_motor": [100, 200, 300, 400]},
                       wifi={"link_quality": 3}, altitude={"altitude_raw": 1234, "obs_accZ": 0.5})
    p = nd.parse_packet(data)
    assert p.tags == tuple(range(28)) + (0xFFFF,) and p.checksum_ok is True
    assert [s[1] for s in p.spans][:2] == [16, 16 + 148]
    assert no.encode_option(9, {"motor": [1, 2, 3, 4]})[4:8] == bytes([1, 2, 3, 4])
    pwm, _ = no.describe_option(9, 92, p.option(9))
    by_name = {f.name: f for f in pwm}
    assert by_name["motor"].raw == [10, 20, 30, 40]
    assert by_name["current_motor"].si == pytest.approx([0.1, 0.2, 0.3, 0.4]) and by_name["current_motor"].si_unit == "A"
    assert p.option(26) == (3,)
    alt = {f.name: f for f in no.describe_option(10, 56, p.option(10))[0]}
    assert (alt["altitude_raw"].raw, alt["altitude_raw"].si, alt["altitude_raw"].si_unit) == (1234, 1.234, "m")
    demo = {f.name: f for f in no.describe_option(0, 148, p.option(0))[0]}
    assert demo["theta"].si == pytest.approx(math.radians(1.5)) and demo["battery"].si == 0.8
    phys = {f.name: f for f in no.describe_option(3, 46, p.option(3))[0]}
    assert phys["phys_accs"].si[2] == pytest.approx(-9.8, rel=1e-6)  # FRD: z down
    assert no.si_value("tsecdec", (12 << 21) | 500_000) == (12.5, "s")
    assert p.unknown_tags == ()


def test_older_and_unexpected_option_sizes_decode_the_fields_that_fit():
    """pwm of 76 bytes (before 2.4.8) lacks motor_status; tag 27 of 12 bytes is zimmu_3000; a
    newer, longer option reports its extra bytes; an unknown tag is skipped and listed."""
    pwm76 = no.encode_option(9, {"motor": [1, 2, 3, 4]})[:76]
    pwm76 = struct.pack("<HH", 9, 76) + pwm76[4:]
    zimmu = struct.pack("<HHif", 27, 12, -7, 2.5)
    wind_plus = struct.pack("<HH", 23, 72) + no.encode_option(23, {"wind_speed": 1.5})[4:] + bytes(8)
    odd = struct.pack("<HH", 99, 9) + b"\x01" * 5
    p = nd.parse_packet(nd.build_packet(state=0, seq=1, options=(pwm76, zimmu, wind_plus, odd)))
    fields, extra = no.describe_option(9, 76, p.option(9))
    assert [f.name for f in fields][-1] == "altitude_der" and extra == 0 and fields[0].raw == [1, 2, 3, 4]
    assert p.option(27) == (-7, 2.5) and no.layout_for(27, 12).name == "zimmu_3000"
    fields, extra = no.describe_option(23, 72, p.option(23))
    assert fields[0].raw == 1.5 and extra == 8
    assert p.unknown_tags == (99,) and p.option(99) is None
    short = nd.parse_packet(nd.build_packet(state=0, seq=1, options=(struct.pack("<HHI", 10, 12, 77) + bytes(4),)))
    assert short.option(10) == (77, 0.0)  # altitude_vision, altitude_vz: the prefix that fits


def test_parser_remembers_layouts_but_checks_every_packet():
    """NavdataParser walks a layout once; later packets of that layout give the same result as
    parse_packet, a changed layout of the same size is walked again, and a bad checksum in a
    remembered layout still raises."""
    parser = nd.NavdataParser()
    a, b = full_packet(seq=1), full_packet(seq=2, wifi={"link_quality": 9})
    assert parser.parse(a) == nd.parse_packet(a) and parser.walks == 1
    assert parser.parse(b) == nd.parse_packet(b) and parser.walks == 1
    swapped = bytearray(b)
    struct.pack_into("<HH", swapped, 16 + 148, 26, 8)  # time option relabelled as wifi: same size
    struct.pack_into("<I", swapped, len(swapped) - 4, nd.checksum(bytes(swapped[:-8])))
    p = parser.parse(bytes(swapped))
    assert parser.walks == 2 and p.time_s is None and p.tags[1] == 26
    damaged = bytearray(a)
    damaged[100] ^= 1
    with pytest.raises(ProtocolError, match="checksum expected"):
        parser.parse(bytes(damaged))
    assert parser.parse(bytes(damaged), check_checksum=False).checksum_ok is False


GOOD = full_packet()


@settings(max_examples=200, deadline=None)
@given(st.integers(0, len(GOOD) - 1), st.binary(min_size=1, max_size=8), st.integers(0, 3))
def test_parser_and_parse_packet_agree_on_any_damage(at, noise, cut):
    """A remembered-layout parser and the walking parse_packet give equal packets or the same
    error for any overwrite or truncation of a full packet."""
    data = (GOOD[:at] + noise + GOOD[at + len(noise):])[:len(GOOD) - cut]
    parser = nd.NavdataParser()
    parser.parse(GOOD)
    outcomes = []
    for parse in (parser.parse, nd.parse_packet):
        try:
            outcomes.append(parse(data))
        except ProtocolError as exc:
            outcomes.append(str(exc))
    assert outcomes[0] == outcomes[1]
