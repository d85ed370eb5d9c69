"""H.264 Annex-B byte streams: start codes, NAL unit types, the slice type of the first slice.

Just enough of ITU-T H.264 to check a PaVE payload against its header (video.py): §B.1 (a byte
stream is NAL units each behind a ``00 00 01`` start code, optionally ``00 00 00 01``), §7.3.1 (the
NAL header byte: ``nal_unit_type`` in its low 5 bits), §7.3.3 (a slice header starts with
``first_mb_in_slice`` and ``slice_type``, both ue(v) Exp-Golomb codes, §9.1) and §7.4.1 (inside a
NAL unit ``00 00 0x``, x <= 3, is escaped as ``00 00 03 0x``, so ``00 00 01`` only ever starts a
NAL unit).
"""

from __future__ import annotations

__all__ = [
    "NAL_SLICE",
    "NAL_IDR",
    "NAL_SEI",
    "NAL_SPS",
    "NAL_PPS",
    "NAL_AUD",
    "SLICE_P",
    "SLICE_B",
    "SLICE_I",
    "SLICE_SP",
    "SLICE_SI",
    "starts_with_start_code",
    "nal_units",
    "first_slice",
]

NAL_SLICE, NAL_IDR, NAL_SEI, NAL_SPS, NAL_PPS, NAL_AUD = 1, 5, 6, 7, 8, 9
SLICE_P, SLICE_B, SLICE_I, SLICE_SP, SLICE_SI = 0, 1, 2, 3, 4  # slice_type % 5 (Table 7-6)
_START = b"\x00\x00\x01"
_SLICE_HEADER_BYTES = 8  # enough for first_mb_in_slice (< 2^16 macroblocks) and slice_type


def starts_with_start_code(payload: bytes) -> bool:
    """True if ``payload`` begins with ``00 00 01`` or ``00 00 00 01``."""
    return payload[:3] == _START or payload[:4] == b"\x00" + _START


def nal_units(payload: bytes, *, limit: int = 64) -> list[tuple[int, int]]:
    """(offset of the NAL header byte, nal_unit_type) of the first ``limit`` NAL units."""
    out: list[tuple[int, int]] = []
    pos = payload.find(_START)
    while pos >= 0 and len(out) < limit:
        header = pos + 3
        if header >= len(payload):
            break
        out.append((header, payload[header] & 0x1F))
        pos = payload.find(_START, header)
    return out


def _rbsp(data: bytes) -> bytes:
    """Remove the emulation-prevention bytes (``00 00 03`` -> ``00 00``)."""
    return data.replace(b"\x00\x00\x03", b"\x00\x00")


def _read_ue(bits: int, nbits: int, at: int) -> tuple[int, int] | None:
    """One ue(v) from the ``nbits``-bit integer ``bits`` (MSB first) at bit ``at``: (value, next bit)."""
    zeros = 0
    while at < nbits and not (bits >> (nbits - 1 - at)) & 1:
        zeros += 1
        at += 1
    if at + zeros >= nbits:
        return None
    at += 1  # the marker 1
    suffix = (bits >> (nbits - at - zeros)) & ((1 << zeros) - 1) if zeros else 0
    return (1 << zeros) - 1 + suffix, at + zeros


def first_slice(payload: bytes) -> tuple[int, int] | None:
    """(nal_unit_type, slice_type % 5) of the first coded slice (NAL type 1 or 5), or None if the
    payload has no slice or its header cannot be read."""
    for header, nal_type in nal_units(payload):
        if nal_type not in (NAL_SLICE, NAL_IDR):
            continue
        rbsp = _rbsp(payload[header + 1:header + 1 + _SLICE_HEADER_BYTES + 2])[:_SLICE_HEADER_BYTES]
        nbits = 8 * len(rbsp)
        bits = int.from_bytes(rbsp, "big")
        first_mb = _read_ue(bits, nbits, 0)
        if first_mb is None:
            return None
        slice_type = _read_ue(bits, nbits, first_mb[1])
        if slice_type is None or slice_type[0] > 9:
            return None
        return nal_type, slice_type[0] % 5
    return None
