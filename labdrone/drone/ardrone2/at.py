"""AT commands of the AR.Drone 2.0 (UDP 5556): encoding with sequence numbers, packing, parsing.

Syntax (reference/ardrone2-protocol.md, ARDroneLib ``at_msgs.h``): ``AT*NAME=<seq>[,arg...]\\r``;
integers in decimal, strings in double quotes, floats as the int32 with the same IEEE-754 bits
(``-0.8 -> -1085485875``). Several commands may share a UDP packet of at most 1024 characters.
The first command of a session has sequence 1; the drone ignores commands whose sequence is lower
than the last accepted one, and restarts at 1 (or after 2 s without commands).

`AtEncoder` owns the sequence counter (one per link, never module state). `parse_packet` is the
drone's side, used by the emulator and the tests.

Sign conventions: `labdrone.drone.types.Command` is z-up (positive pitch = nose down, positive yaw
= turn left); PCMD is the AR.Drone's (negative pitch = nose down, positive yaw = turn right). So
roll is kept, pitch and yaw are negated, gaz is kept (PCMD gaz is positive up).
"""

from __future__ import annotations

import math
import re
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

from labdrone.drone.types import Command

from .errors import ProtocolError

__all__ = [
    "MAX_PACKET_CHARS",
    "REF_BASE",
    "REF_TAKEOFF",
    "REF_EMERGENCY",
    "PCMD_PROGRESSIVE",
    "PCMD_COMBINED_YAW",
    "PCMD_ABSOLUTE",
    "CTRL_GET_CONFIG",
    "CTRL_ACK",
    "float_to_int",
    "int_to_float",
    "pcmd_arguments",
    "command_from_pcmd",
    "ConfigIds",
    "AtEncoder",
    "pack_commands",
    "AtMessage",
    "parse_packet",
]

MAX_PACKET_CHARS = 1024
REF_BASE = (1 << 18) | (1 << 20) | (1 << 22) | (1 << 24) | (1 << 28)  # 290717696: always set
REF_TAKEOFF = 1 << 9
REF_EMERGENCY = 1 << 8
PCMD_PROGRESSIVE = 1 << 0  # 0: hover (the four values are ignored)
PCMD_COMBINED_YAW = 1 << 1
PCMD_ABSOLUTE = 1 << 2  # absolute control (magnetometer), PCMD_MAG
CTRL_GET_CONFIG = 4  # AT*CTRL=seq,4,0: send the configuration file on TCP 5559
CTRL_ACK = 5  # AT*CTRL=seq,5,0: acknowledge (clears) the command-ACK state bit


def float_to_int(value: float) -> int:
    """The int32 with the same IEEE-754 single-precision bits as ``value`` (how AT sends floats)."""
    v = float(value)
    if not math.isfinite(v):
        raise ProtocolError(f"AT float argument must be finite; got {value!r}")
    return struct.unpack("<i", struct.pack("<f", v))[0]


def int_to_float(value: int) -> float:
    """Inverse of `float_to_int`: the float32 whose bits are the int32 ``value``."""
    if not -(1 << 31) <= value < (1 << 31):
        raise ProtocolError(f"AT float argument must be an int32; got {value}")
    return struct.unpack("<f", struct.pack("<i", value))[0]


def pcmd_arguments(command: Command) -> tuple[int, float, float, float, float]:
    """(flag, roll, pitch, gaz, yaw) of AT*PCMD for a z-up `Command` (floats still as floats).

    Roll kept, pitch and yaw negated, gaz kept; a hover command is flag 0 with zeros.
    """
    if command.hover:
        return 0, 0.0, 0.0, 0.0, 0.0
    # + 0.0 turns -0.0 into 0.0: the drone gets 0, not the int of -0.0's bits (-2147483648)
    return PCMD_PROGRESSIVE, command.roll + 0.0, -command.pitch + 0.0, command.gaz + 0.0, -command.yaw + 0.0


def command_from_pcmd(flag: int, roll: float, pitch: float, gaz: float, yaw: float) -> Command:
    """The z-up `Command` a PCMD stands for (the drone's side: emulator and tests)."""
    if not flag & PCMD_PROGRESSIVE:
        return Command.hover_command()

    def clip(u: float) -> float:
        return max(-1.0, min(1.0, u))  # the firmware clamps out-of-range values

    return Command(roll=clip(roll), pitch=clip(-pitch), gaz=clip(gaz), yaw=clip(-yaw))


def _check_hex_id(name: str, value: str) -> str:
    if not re.fullmatch(r"[0-9a-f]{8}", value):
        raise ValueError(f"ConfigIds.{name} must be 8 lowercase hex digits; got {value!r}")
    return value


@dataclass(frozen=True)
class ConfigIds:
    """The multi-configuration identifiers an AR.Drone 2.0 wants before every AT*CONFIG.

    Attributes
    ----------
    session, user, application : str
        8 lowercase hex digits each (``custom:session_id``, ``custom:profile_id``,
        ``custom:application_id``).
    """

    session: str
    user: str
    application: str

    def __post_init__(self) -> None:
        for name in ("session", "user", "application"):
            _check_hex_id(name, getattr(self, name))

    @classmethod
    def from_names(cls, *, session: int, user_name: str = "labdrone", app_name: str = "labdrone",
                   app_version: str = "1") -> "ConfigIds":
        """Ids the way ARDroneLib makes them: user = CRC32(user name), application = CRC32
        ("name:version"), session a caller-chosen non-zero 32-bit number (the caller draws it)."""
        if not 0 < session < (1 << 32):
            raise ValueError(f"ConfigIds.from_names: session must be a non-zero uint32; got {session}")
        return cls(session=f"{session:08x}", user=f"{zlib.crc32(user_name.encode()):08x}",
                   application=f"{zlib.crc32(f'{app_name}:{app_version}'.encode()):08x}")


def _quote(value: str) -> str:
    s = str(value)
    if '"' in s or "\r" in s or "\n" in s:
        raise ProtocolError(f"AT string argument must not contain quotes or line breaks; got {s!r}")
    return f'"{s}"'


class AtEncoder:
    """Encodes AT commands, numbering them from 1.

    Every method returns one command string ending in ``\\r`` and advances the sequence. Not
    thread-safe: the client calls it from its sender thread only.
    """

    def __init__(self) -> None:
        self._seq = 0

    @property
    def seq(self) -> int:
        """Sequence number of the last command encoded (0 before the first)."""
        return self._seq

    def reset(self) -> None:
        """Start again at sequence 1 (the drone resets its counter when it sees 1)."""
        self._seq = 0

    def _cmd(self, name: str, *args: str) -> str:
        self._seq += 1
        return f"AT*{name}=" + ",".join((str(self._seq), *args)) + "\r"

    def ref(self, *, takeoff: bool = False, emergency: bool = False) -> str:
        """AT*REF: land/idle (no flag), take off (bit 9) or the emergency toggle (bit 8)."""
        bits = REF_BASE | (REF_TAKEOFF if takeoff else 0) | (REF_EMERGENCY if emergency else 0)
        return self._cmd("REF", str(bits))

    def pcmd(self, command: Command) -> str:
        """AT*PCMD for a z-up `Command` (signs converted by `pcmd_arguments`)."""
        flag, roll, pitch, gaz, yaw = pcmd_arguments(command)
        return self._cmd("PCMD", str(flag), *(str(float_to_int(v)) for v in (roll, pitch, gaz, yaw)))

    def pcmd_mag(self, command: Command, *, psi: float, psi_accuracy: float) -> str:
        """AT*PCMD_MAG: PCMD plus the magnetometer heading ``psi`` and its accuracy, both
        normalised to [-1, 1] as the firmware expects (psi: -1 = -180 deg, 1 = 180 deg)."""
        flag, roll, pitch, gaz, yaw = pcmd_arguments(command)
        for name, v in (("psi", psi), ("psi_accuracy", psi_accuracy)):
            if not (math.isfinite(v) and -1.0 <= v <= 1.0):
                raise ValueError(f"AtEncoder.pcmd_mag: {name} must be in [-1, 1]; got {v!r}")
        return self._cmd("PCMD_MAG", str(flag),
                         *(str(float_to_int(v)) for v in (roll, pitch, gaz, yaw, psi, psi_accuracy)))

    def ftrim(self) -> str:
        """AT*FTRIM: flat-trim the gyros (on the ground only)."""
        return self._cmd("FTRIM")

    def calib(self, device: int = 0) -> str:
        """AT*CALIB: calibrate a device (0 = magnetometer; while flying)."""
        return self._cmd("CALIB", str(int(device)))

    def config(self, key: str, value: str) -> str:
        """AT*CONFIG="key","value" (on the 2.0 precede it with `config_ids`)."""
        return self._cmd("CONFIG", _quote(key), _quote(value))

    def config_ids(self, ids: ConfigIds) -> str:
        """AT*CONFIG_IDS="session","user","application"."""
        return self._cmd("CONFIG_IDS", _quote(ids.session), _quote(ids.user), _quote(ids.application))

    def ctrl(self, mode: int, argument: int = 0) -> str:
        """AT*CTRL=mode,argument (`CTRL_ACK` clears the ACK bit, `CTRL_GET_CONFIG` asks for config)."""
        return self._cmd("CTRL", str(int(mode)), str(int(argument)))

    def comwdg(self) -> str:
        """AT*COMWDG: reset the communication watchdog."""
        return self._cmd("COMWDG")


def pack_commands(commands: Iterable[str], *, max_chars: int = MAX_PACKET_CHARS) -> list[bytes]:
    """Group commands, in order, into as few packets of at most ``max_chars`` as possible.

    Raises
    ------
    ProtocolError
        A single command longer than ``max_chars`` (the drone would reject its packet whole).
    """
    packets: list[bytes] = []
    current = ""
    for c in commands:
        if len(c) > max_chars:
            raise ProtocolError(f"AT command of {len(c)} characters exceeds the {max_chars}-character packet: {c[:40]!r}")
        if len(current) + len(c) > max_chars:
            packets.append(current.encode("ascii"))
            current = ""
        current += c
    if current:
        packets.append(current.encode("ascii"))
    return packets


@dataclass(frozen=True)
class AtMessage:
    """One parsed AT command: ``name`` (e.g. "PCMD"), ``seq``, raw ``args`` (strings unquoted)."""

    name: str
    seq: int
    args: tuple[str, ...]

    def int_arg(self, i: int) -> int:
        """Argument ``i`` as an integer (raises ProtocolError naming the command)."""
        try:
            return int(self.args[i])
        except (IndexError, ValueError):
            raise ProtocolError(f"AT*{self.name} seq {self.seq}: argument {i} should be an integer; "
                                f"got {self.args[i] if i < len(self.args) else 'nothing'!r}") from None

    def float_arg(self, i: int) -> float:
        """Argument ``i`` decoded from its int32 bits."""
        return int_to_float(self.int_arg(i))


_COMMAND = re.compile(r'AT\*([A-Z_]+)=(\d+)((?:,(?:"[^"\r]*"|-?\d+))*)\r')
_ARG = re.compile(r'"([^"\r]*)"|(-?\d+)')


def parse_packet(data: bytes) -> list[AtMessage]:
    """The commands of one AT packet, in order (the drone's side).

    Raises
    ------
    ProtocolError
        Longer than 1024 characters, not ASCII, or any part that is not a well-formed command
        (the drone rejects such a packet whole).
    """
    if len(data) > MAX_PACKET_CHARS:
        raise ProtocolError(f"AT packet of {len(data)} bytes exceeds {MAX_PACKET_CHARS}")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError("AT packet is not ASCII") from None
    out: list[AtMessage] = []
    pos = 0
    while pos < len(text):
        m = _COMMAND.match(text, pos)
        if m is None:
            raise ProtocolError(f"AT packet: malformed command at character {pos}: {text[pos:pos + 40]!r}")
        args = tuple(a if a else b for a, b in _ARG.findall(m.group(3)))
        out.append(AtMessage(m.group(1), int(m.group(2)), args))
        pos = m.end()
    return out
