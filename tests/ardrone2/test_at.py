"""AT command encoding against the reference's numbers, packing limits and the drone-side parser."""

import math
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labdrone.drone.ardrone2 import at
from labdrone.drone.ardrone2.errors import ProtocolError
from labdrone.drone.types import Command


def test_float_as_int_reference_values():
    """Floats travel as the int32 of their IEEE-754 bits: -0.8 -> -1085485875, 0 -> 0 (reference)."""
    assert at.float_to_int(-0.8) == -1085485875
    assert at.float_to_int(0.0) == 0
    assert at.float_to_int(0.5) == 0x3F000000
    assert at.float_to_int(1.0) == 1065353216
    with pytest.raises(ProtocolError):
        at.float_to_int(math.nan)


@given(st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, width=32))
def test_float_as_int_round_trip(x):
    """int_to_float inverts float_to_int exactly for float32 values."""
    assert at.int_to_float(at.float_to_int(x)) == x


def test_ref_values_from_the_reference():
    """REF land 290717696, take-off 290718208, emergency toggle 290717952; sequence starts at 1."""
    enc = at.AtEncoder()
    assert enc.ref() == "AT*REF=1,290717696\r"
    assert enc.ref(takeoff=True) == "AT*REF=2,290718208\r"
    assert enc.ref(emergency=True) == "AT*REF=3,290717952\r"
    assert enc.seq == 3
    enc.reset()
    assert enc.ref() == "AT*REF=1,290717696\r"


def test_pcmd_signs_roll_kept_pitch_and_yaw_negated():
    """Command(z-up) -> PCMD: roll kept, pitch and yaw negated, gaz kept, flag 1 (progressive)."""
    enc = at.AtEncoder()
    s = enc.pcmd(Command(roll=0.25, pitch=0.5, gaz=-0.75, yaw=0.8))
    i = at.float_to_int
    assert s == f"AT*PCMD=1,1,{i(0.25)},{i(-0.5)},{i(-0.75)},{i(-0.8)}\r"
    assert f",{i(-0.8)}\r" == ",-1085485875\r"


def test_hover_pcmd_is_flag_zero_and_zeros():
    """A hover command is flag 0 with four zeros; -0.0 never reaches the wire as -2147483648."""
    enc = at.AtEncoder()
    assert enc.pcmd(Command.hover_command()) == "AT*PCMD=1,0,0,0,0,0\r"
    assert enc.pcmd(Command(roll=0.0, pitch=0.0, gaz=0.0, yaw=0.0)) == "AT*PCMD=2,1,0,0,0,0\r"


def test_pcmd_mag_and_the_other_commands():
    """PCMD_MAG adds psi and accuracy; FTRIM, CALIB, CTRL, COMWDG, CONFIG, CONFIG_IDS spelled as the SDK."""
    enc = at.AtEncoder()
    i = at.float_to_int
    assert enc.pcmd_mag(Command(pitch=-0.5), psi=0.5, psi_accuracy=0.1) == \
        f"AT*PCMD_MAG=1,1,0,{i(0.5)},0,0,{i(0.5)},{i(0.1)}\r"
    assert enc.ftrim() == "AT*FTRIM=2\r"
    assert enc.calib(0) == "AT*CALIB=3,0\r"
    assert enc.ctrl(at.CTRL_ACK) == "AT*CTRL=4,5,0\r"
    assert enc.comwdg() == "AT*COMWDG=5\r"
    assert enc.config("general:navdata_demo", "TRUE") == 'AT*CONFIG=6,"general:navdata_demo","TRUE"\r'
    ids = at.ConfigIds("0000abcd", "12345678", "deadbeef")
    assert enc.config_ids(ids) == 'AT*CONFIG_IDS=7,"0000abcd","12345678","deadbeef"\r'
    with pytest.raises(ValueError):
        enc.pcmd_mag(Command(), psi=1.5, psi_accuracy=0.0)
    with pytest.raises(ProtocolError):
        enc.config('bad"key', "1")


def test_config_ids_are_crc32_of_the_names():
    """User id = CRC32(user name), app id = CRC32("name:version"), 8 lowercase hex digits."""
    ids = at.ConfigIds.from_names(session=0x1A2B, user_name="alice", app_name="labdrone", app_version="2")
    assert ids.session == "00001a2b"
    assert ids.user == f"{zlib.crc32(b'alice'):08x}"
    assert ids.application == f"{zlib.crc32(b'labdrone:2'):08x}"
    with pytest.raises(ValueError):
        at.ConfigIds.from_names(session=0)
    with pytest.raises(ValueError):
        at.ConfigIds("ABCDEF01", "00000000", "00000000")


def test_packets_never_exceed_1024_characters_and_keep_order():
    """pack_commands splits at command boundaries so every packet is <= 1024 characters."""
    enc = at.AtEncoder()
    cmds = [enc.config("video:some_long_key", "x" * 40) for _ in range(60)]
    packets = at.pack_commands(cmds)
    assert len(packets) > 1
    assert all(len(p) <= at.MAX_PACKET_CHARS for p in packets)
    assert b"".join(packets).decode() == "".join(cmds)
    seqs = [m.seq for p in packets for m in at.parse_packet(p)]
    assert seqs == list(range(1, 61))
    with pytest.raises(ProtocolError, match="exceeds"):
        at.pack_commands([enc.config("k", "y" * 1100)])


def test_parser_reads_what_the_encoder_writes():
    """parse_packet recovers names, sequences and arguments; command_from_pcmd inverts the signs."""
    enc = at.AtEncoder()
    cmd = Command(roll=-0.2, pitch=0.3, gaz=0.4, yaw=-0.6)
    data = (enc.ref(takeoff=True) + enc.pcmd(cmd) + enc.config("a:b", "")).encode()
    ref, pcmd, cfg = at.parse_packet(data)
    assert (ref.name, ref.seq, ref.int_arg(0)) == ("REF", 1, at.REF_BASE | at.REF_TAKEOFF)
    back = at.command_from_pcmd(pcmd.int_arg(0), *(pcmd.float_arg(k) for k in range(1, 5)))
    for name in ("roll", "pitch", "gaz", "yaw"):
        assert getattr(back, name) == pytest.approx(getattr(cmd, name), abs=1e-7)  # float32 rounding
    assert cfg.args == ("a:b", "")
    assert at.command_from_pcmd(0, 0.5, 0.5, 0.5, 0.5).hover


@pytest.mark.parametrize("bad", [
    b"AT*REF=1,290717696",  # no CR
    b"AT*REF=,290717696\r",  # no sequence
    b"AT*REF=1,29x\r",
    b"hello\r",
    b"AT*REF=1,290717696\rgarbage",
    "AT*CONFIG=1,\"k\",\"\u00e9\"\r".encode("utf-8"),
    b"A" * 1025,
])
def test_parser_rejects_malformed_packets_whole(bad):
    """Anything that is not a sequence of well-formed commands, or over 1024 bytes, is rejected."""
    with pytest.raises(ProtocolError):
        at.parse_packet(bad)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_parser_raises_only_protocol_errors(data):
    """Random bytes either parse or raise ProtocolError, never anything else."""
    try:
        at.parse_packet(data)
    except ProtocolError:
        pass
