"""`Framer` frames byte for byte what pymavlink's ``MAVLink.send`` would, signed and unsigned."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import development as mavlink2

from labdrone.estimation.state import StateEstimate
from labdrone.telemetry import DEFAULT_RATES_HZ, Health, LabOrigin, LandedState, Stage, VehicleSnapshot
from labdrone.telemetry.framing import Framer
from labdrone.telemetry.streams import StreamEncoder

KEY = bytes(range(32))


def _sender(*, signed: bool, timestamp: int = 123456789) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 3
        mav.signing.timestamp = timestamp
    return mav


def _every_message_the_bridge_sends() -> list:
    """The streams of a flying snapshot, plus the replies and announcements of bridge.py."""
    mav = _sender(signed=False)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(10, 10)) * 0.1
    x = np.array([1.0, -0.5, 1.2, 0.3, -0.2, 0.05, 0.04, -0.03, 2.5, 0.2])
    prev = StateEstimate(0.9, x - 0.01, a @ a.T + 1e-3 * np.eye(10), "object")
    cur = StateEstimate(1.0, x, a @ a.T + 1e-3 * np.eye(10), "object")
    snap = VehicleSnapshot(
        t=1.0, estimate=cur, stage=Stage(3, "INSPECT"), armed=True, landed=LandedState.IN_AIR, battery=0.61,
        health=Health(tracker_enabled=True), home_world=(0.5, 0.2, 0.0), named_values={"map_scale": 1.03},
    )
    enc = StreamEncoder(mav, origin=LabOrigin(), boot_time=0.0, link_quality=lambda: (120, 4))
    msgs = [m for name in DEFAULT_RATES_HZ for m in enc.encode(name, snap, prev=prev, intended=None)]
    msgs += enc.statustext(4, "short") + enc.statustext(2, "y" * 120)
    msgs += [
        mav.command_ack_encode(511, 0, 0, 0, 255, 190),
        mav.param_value_encode(b"GCS_TIMEOUT", 5.0, 9, 2, 0),
        mav.timesync_encode(123, 456),
        mav.mission_count_encode(255, 190, 0, 0),
        mav.message_interval_encode(30, 100000),
        mav.autopilot_version_encode(0x4A, 0x01020300, 0, 0, 0, [1] * 8, [2] * 8, [3] * 8, 0, 0, 0),
        mav.available_modes_encode(9, 2, 0, 3, 0, b"INSPECT"),
        mav.timesync_encode(0, 0),  # an all-zero payload: one byte is kept
    ]
    return msgs


@pytest.mark.parametrize("signed", [False, True])
def test_frames_equal_pymavlink_send_for_every_bridge_message(signed):
    """Same bytes as MAVLink.send for each message, same seq/signing-timestamp advance, 300 frames
    (seq wraps at 256)."""
    msgs = _every_message_the_bridge_sends() * 10
    ours, reference = _sender(signed=signed), _sender(signed=signed)
    written: list[bytes] = []
    reference.file = type("Sink", (), {"write": staticmethod(written.append)})()
    framer = Framer(ours)
    for msg in msgs:
        frame = framer.frame(msg)
        reference.send(msg)
        assert frame == written[-1], msg.get_type()
        assert ours.seq == reference.seq and ours.signing.timestamp == reference.signing.timestamp
    assert len(msgs) > 256 and ours.seq == len(msgs) % 256
    # The fast path served every class (a pymavlink fallback would also match, trivially).
    assert all(plan is not None for plan in framer._plans.values())
    assert len(framer._plans) >= 20


def test_a_class_whose_fields_do_not_match_falls_back_to_pymavlink():
    """A message class packing something else than its field list is detected on its first
    message and packed by pymavlink from then on (still byte-identical)."""

    class Swapped(mavlink2.MAVLink_attitude_message):
        def pack(self, mav, force_mavlink1=False):
            payload = self.unpacker.pack(self.time_boot_ms, self.pitch, self.roll, self.yaw,
                                         self.rollspeed, self.pitchspeed, self.yawspeed)
            return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)

    msg = Swapped(10, 0.1, 0.2, 0.3, 0.0, 0.0, math.pi)
    ours, reference = _sender(signed=True), _sender(signed=True)
    framer = Framer(ours)
    assert framer.frame(msg) == msg.pack(reference)
    assert framer._plans[Swapped] is None
    # A plain ATTITUDE with the same fields frames differently: the swap is really in the bytes.
    plain = mavlink2.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0.0, 0.0, math.pi)
    assert Framer(_sender(signed=False)).frame(plain) != Framer(_sender(signed=False)).frame(msg)


def test_frames_parse_back_with_pymavlink_and_the_signature_verifies():
    """A pymavlink receiver with the key accepts every signed frame and decodes the same fields."""
    msgs = _every_message_the_bridge_sends()
    framer = Framer(_sender(signed=True))
    receiver = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    receiver.signing.secret_key = KEY
    receiver.signing.allow_unsigned_callback = lambda *_: False
    decoded = receiver.parse_buffer(b"".join(framer.frame(m) for m in msgs))
    assert [m.get_type() for m in decoded] == [m.get_type() for m in msgs]
    assert all(m.get_signed() for m in decoded)
    for sent, got in zip(msgs, decoded):
        for name in sent.get_fieldnames():
            a, b = sent.format_attr(name), got.format_attr(name)
            a, b = (list(a), list(b)) if isinstance(a, (list, tuple)) else (a, b)
            if isinstance(a, float) and math.isnan(a):
                assert math.isnan(b), (sent.get_type(), name)
            elif isinstance(a, float):
                # float32 on the wire: 1e-7 relative is the rounding of one float32.
                assert b == pytest.approx(a, rel=1e-6, abs=1e-30), (sent.get_type(), name)
            elif isinstance(a, list) and a and isinstance(a[0], float):
                np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-30)
            else:
                assert a == b, (sent.get_type(), name)
