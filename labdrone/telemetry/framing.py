"""MAVLink 2 frames of pymavlink messages, packed without pymavlink's per-message machinery.

``msg.pack(mav)`` builds a header object, several bytearrays and a checksum object per message
and re-checks the wire protocol version twice; at the ~60 frames/s of the default streams that
is the largest single cost of the telemetry after the sockets (benchmarks/bench_telemetry.py).
`Framer` takes the payload fields in wire order (per message class, from pymavlink's own
``ordered_fieldnames`` / ``array_lengths``), packs them with the class's ``struct.Struct`` and
frames them itself (MAVLink 2: trailing-zero truncation, header, CRC with crc_extra, optional
signature: reference/mavlink.md).

Self-checking: the first message of every class is also packed by pymavlink (with a scratch,
unsigned ``MAVLink`` of the same identity) and the two payloads compared; a class whose fields
this module cannot reproduce is packed by pymavlink from then on. tests/telemetry/test_framing.py
compares whole frames, signed and unsigned, for every message the bridge sends.
"""

from __future__ import annotations

import hashlib
import operator
import struct
from typing import Callable

from pymavlink.dialects.v20 import development as mavlink2

__all__ = ["Framer"]

_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, msgid (24 bit)
_CRC = struct.Struct("<H")
_SIGN_TAIL = struct.Struct("<BQ")  # link id, 48-bit timestamp (the low 6 bytes of a u64)
_MAGIC_V2 = 253


def _payload_getter(cls: type) -> Callable[[mavlink2.MAVLink_message], tuple]:
    """A function msg -> the ``unpacker.pack`` arguments of a message class, in wire order."""
    names = []
    arrays = []  # (position in names, array length) of numeric arrays, flattened into the args
    for name, length in zip(cls.ordered_fieldnames, cls.array_lengths):
        if length and _is_char_array(cls, name):
            names.append("_" + name + "_raw")  # char[N]: one "Ns" item, pymavlink keeps the bytes there
        elif length:
            arrays.append((len(names), length))
            names.append(name)
        else:
            names.append(name)
    get = operator.attrgetter(*names)
    if len(names) == 1:
        return lambda msg: (get(msg),)
    if not arrays:
        return get

    def flattened(msg: mavlink2.MAVLink_message) -> tuple:
        values = list(get(msg))
        for position, length in reversed(arrays):  # from the end, so earlier positions hold
            values[position : position + 1] = values[position][:length]
        return tuple(values)

    return flattened


def _is_char_array(cls: type, name: str) -> bool:
    """True for a ``char[N]`` field (packed as one ``Ns`` bytes item, not N items)."""
    index = cls.fieldnames.index(name)
    return cls.fieldtypes[index] == "char"


class Framer:
    """Frames messages for one sender (`labdrone.telemetry.link.Link`).

    Parameters
    ----------
    mav : pymavlink MAVLink
        The sender: its ``srcSystem``/``srcComponent``, ``seq`` (advanced per frame) and
        ``signing`` (``sign_outgoing``, ``secret_key``, ``link_id``, ``timestamp``, advanced per
        signed frame) are read and updated exactly as ``MAVLink.send`` does.
    """

    def __init__(self, mav: mavlink2.MAVLink) -> None:
        self.mav = mav
        # Per message class: (unpacker, field getter, crc_extra byte, id low 16 bits, id high
        # 8 bits), or None when pymavlink packs that class.
        self._plans: dict[type, tuple | None] = {}
        self._scratch = mavlink2.MAVLink(None, srcSystem=mav.srcSystem, srcComponent=mav.srcComponent)
        fast = getattr(mavlink2, "mcrf4xx", None)  # fastcrc's CRC-16/MCRF4XX, when installed
        self._crc: Callable[[bytes], int] = (
            (lambda data: fast(data, 0xFFFF)) if fast is not None else (lambda data: mavlink2.x25crc(data).crc)
        )

    def _plan(self, msg: mavlink2.MAVLink_message) -> tuple | None:
        cls = type(msg)
        try:
            getter = _payload_getter(cls)
            ours = cls.unpacker.pack(*getter(msg))
        except Exception:  # noqa: BLE001  (an unexpected class layout: pymavlink packs it)
            getter, ours = None, None
        msg.pack(self._scratch)  # pymavlink's payload (stripped), for the comparison
        reference = bytes(msg.get_payload() or b"")
        plan = None
        if ours is not None and _strip(ours) == reference:
            plan = (cls.unpacker, getter, bytes((cls.crc_extra,)), cls.id & 0xFFFF, cls.id >> 16)
        self._plans[cls] = plan
        return plan

    def frame(self, msg: mavlink2.MAVLink_message) -> bytes:
        """The wire bytes of ``msg`` (MAVLink 2, signed if the sender signs); advances ``seq``."""
        mav = self.mav
        plan = self._plans.get(type(msg), False)
        if plan is False:
            plan = self._plan(msg)
        if plan is None:
            buf = msg.pack(mav)
            mav.seq = (mav.seq + 1) & 0xFF
            return buf
        unpacker, getter, crc_extra, id_low, id_high = plan
        payload = unpacker.pack(*getter(msg)).rstrip(b"\0") or b"\0"  # = _strip
        signing = mav.signing
        signed = signing.sign_outgoing
        buf = _HEADER.pack(
            _MAGIC_V2, len(payload), mavlink2.MAVLINK_IFLAG_SIGNED if signed else 0, 0,
            mav.seq, mav.srcSystem, mav.srcComponent, id_low, id_high,
        ) + payload  # fmt: skip
        buf += _CRC.pack(self._crc(buf[1:] + crc_extra))
        if signed:
            buf += _SIGN_TAIL.pack(signing.link_id, signing.timestamp)[:7]
            buf += hashlib.sha256(signing.secret_key + buf).digest()[:6]
            signing.timestamp += 1
        mav.seq = (mav.seq + 1) & 0xFF
        return buf


def _strip(payload: bytes) -> bytes:
    """MAVLink 2 payload truncation: trailing zero bytes dropped, at least one byte kept."""
    return payload.rstrip(b"\0") or b"\0"
