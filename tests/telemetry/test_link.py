"""Endpoints (udpin, tcpin), loopback-only binding, signing keys."""

from __future__ import annotations

import hashlib
import time

import numpy as np
import pytest
from pymavlink import mavutil

from labdrone.estimation.state import StateEstimate
from labdrone.telemetry import BridgeOptions, MavlinkBridge, Stage, VehicleSnapshot, load_signing_key, parse_endpoint


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def _snap(t: float) -> VehicleSnapshot:
    return VehicleSnapshot(t=t, estimate=StateEstimate(t, np.zeros(10), np.eye(10) * 0.01), stage=Stage(0, "IDLE"))


def _pump_until(bridge, clock, gcs, kind: str, *, timeout_s: float = 3.0):
    """Tick the bridge (fake clock) until the ground station has a message of ``kind``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        clock.t += 1 / 30
        bridge.publish(_snap(clock.t))
        m = gcs.recv_match(type=kind, blocking=True, timeout=0.01)
        if m is not None:
            return m
    raise AssertionError(f"no {kind} within {timeout_s} s")


def test_parse_endpoint_refuses_non_loopback_unless_allowed():
    """Only loopback unless allow_remote; malformed URLs say what was expected."""
    assert parse_endpoint("udpout:127.0.0.1:14550").url == "udpout:127.0.0.1:14550"
    assert parse_endpoint("tcpin:localhost:5760").host == "127.0.0.1"
    with pytest.raises(ValueError, match="not a loopback address"):
        parse_endpoint("udpin:0.0.0.0:14550")
    assert parse_endpoint("udpin:0.0.0.0:14550", allow_remote=True).host == "0.0.0.0"
    with pytest.raises(ValueError, match="expected udpout:"):
        parse_endpoint("serial:/dev/ttyUSB0:57600")
    with pytest.raises(ValueError, match="port must be"):
        parse_endpoint("udpout:127.0.0.1:0")


def test_signing_key_from_file_or_environment(tmp_path, monkeypatch):
    """32 raw bytes or 64 hex chars from a file, 64 hex from $LABDRONE_MAVLINK_KEY; else an error."""
    key = hashlib.sha256(b"pass").digest()
    raw = tmp_path / "raw.key"
    binary = bytes(range(0, 256, 8))  # contains 0x20 and 0x08: no stripping of binary keys
    raw.write_bytes(binary)
    assert load_signing_key(path=str(raw)) == binary
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(key.hex() + "\n")
    assert load_signing_key(path=str(hexfile)) == key
    monkeypatch.setenv("LABDRONE_MAVLINK_KEY", key.hex())
    assert load_signing_key() == key
    monkeypatch.setenv("LABDRONE_MAVLINK_KEY", "abcd")
    with pytest.raises(ValueError, match="expected 32 raw bytes or 64 hex"):
        load_signing_key()
    monkeypatch.delenv("LABDRONE_MAVLINK_KEY")
    assert load_signing_key() is None


@pytest.mark.network
def test_udpin_streams_to_the_ground_station_it_heard():
    """udpin: silent until a ground station speaks, then it gets the streams and its commands' ACKs."""
    clock = _Clock()
    bridge = MavlinkBridge(clock, options=BridgeOptions(url="udpin:127.0.0.1:0"))
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{bridge.link.local_port}", dialect="development",
                                     source_system=255, source_component=190)
    try:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
        hb = _pump_until(bridge, clock, gcs, "HEARTBEAT")
        assert (hb.get_srcSystem(), hb.type) == (1, 2)
        assert bridge.ground_station_seen
        gcs.mav.command_long_send(1, 1, 300, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = _pump_until(bridge, clock, gcs, "COMMAND_ACK")
        assert (ack.command, ack.result) == (300, 5)
    finally:
        bridge.close()
        gcs.close()


@pytest.mark.network
def test_tcpin_serves_a_tcp_ground_station():
    """tcpin: a pymavlink tcp: client connects, receives HEARTBEAT and gets PARAM_VALUEs."""
    clock = _Clock()
    bridge = MavlinkBridge(clock, options=BridgeOptions(url="tcpin:127.0.0.1:0"))
    gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{bridge.link.local_port}", dialect="development",
                                     source_system=255, source_component=190)
    try:
        assert _pump_until(bridge, clock, gcs, "HEARTBEAT").custom_mode == 0
        gcs.mav.param_request_list_send(1, 1)
        pv = _pump_until(bridge, clock, gcs, "PARAM_VALUE")
        assert pv.param_id in ("GCS_TIMEOUT", "CMD_TIMEOUT") and pv.param_count == 2
    finally:
        bridge.close()
        gcs.close()


def test_tcp_client_parse_failure_resets_that_clients_parser_only():
    """A parser exception on one TCP client's bytes resets that client's parser (counted rx_bad), keeps
    the client connected, and leaves the UDP parser's state alone; the client's next frames get through."""
    clock = _Clock()
    bridge = MavlinkBridge(clock, options=BridgeOptions(url="tcpin:127.0.0.1:0"))
    gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{bridge.link.local_port}", dialect="development",
                                     source_system=255, source_component=190)
    link = bridge.link
    try:
        _pump_until(bridge, clock, gcs, "HEARTBEAT")
        (client, parser), = link._tcp_clients.items()
        sentinel = bytearray(b"\xfd\x09\x00")  # a partial frame the UDP parser would be holding
        link._udp_parser.buf = sentinel
        real = parser.parse_buffer
        calls = []

        def broken_once(data):
            calls.append(data)
            if len(calls) == 1:
                parser.buf = bytearray(b"\xfd\x05\x00\x00")  # half a frame, then the parser "bug"
                raise IndexError("parser bug")
            return real(data)
        parser.parse_buffer = broken_once
        gcs.mav.param_request_list_send(1, 1)
        deadline = time.monotonic() + 3.0
        while bridge.stats().rx_bad == 0:
            assert time.monotonic() < deadline, "the failing parse was not counted"
            time.sleep(0.002)
        assert len(parser.buf) == 0 and parser.buf_index == 0  # that client's parser was reset
        assert link._udp_parser.buf is sentinel and bytes(sentinel) == b"\xfd\x09\x00"
        assert client in link._tcp_clients  # still connected
        gcs.mav.param_request_list_send(1, 1)
        pv = _pump_until(bridge, clock, gcs, "PARAM_VALUE")
        assert pv.param_count == 2
    finally:
        bridge.close()
        gcs.close()


def test_idle_reader_blocks_without_wake_ups_and_close_wakes_it(monkeypatch):
    """An idle link's reader sits in one select() call (no polling timeout); close() ends it at once."""
    import select as select_module

    calls = []
    real_select = select_module.select

    def counting_select(*args):
        calls.append(args[3:])  # the timeout, if any
        return real_select(*args)

    monkeypatch.setattr(select_module, "select", counting_select)
    bridge = MavlinkBridge(_Clock(), options=BridgeOptions(url="udpin:127.0.0.1:0"))
    try:
        time.sleep(0.5)  # the old 0.2 s polling timeout would have looped twice by now
        assert calls == [()], calls  # one blocking call, no timeout argument
    finally:
        bridge.close()
    assert not bridge.link._thread.is_alive()  # woken by close(), not by a timeout (join waits <= 2 s)
