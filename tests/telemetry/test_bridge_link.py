"""Loopback: parameters, broken packets, signing, the ground-link watch and the .tlog."""

from __future__ import annotations

import hashlib
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from labdrone.telemetry import Stage

pytestmark = pytest.mark.network


def _param_values(h) -> dict:
    return {m.param_id: m for m in h.of_type("PARAM_VALUE")}


def test_param_list_set_applied_and_refused(harness, tuning_params):
    """PARAM_REQUEST_LIST lists all with count/index; in-bounds set applied; out-of-bounds keeps the old value."""
    h = harness(params=tuning_params)
    h.tick()
    before = h.rx_count()
    h.gcs.mav.param_request_list_send(1, 1)
    h.wait_delivered(before)
    h.tick()
    values = _param_values(h)
    names = list(tuning_params)
    assert set(values) == set(names) and "GCS_TIMEOUT" in values
    assert {v.param_count for v in values.values()} == {len(names)}
    assert sorted(v.param_index for v in values.values()) == list(range(len(names)))
    assert values["SEARCH_STEPS"].param_type == 6 and values["PID_X_KP"].param_type == 9

    def param_set(name, value):
        start = len(h.received)
        before = h.rx_count()
        h.gcs.mav.param_set_send(1, 1, name.encode(), value, 9)
        h.wait_delivered(before)
        h.tick()
        return [m for _, m in h.received[start:] if m.get_type() == "PARAM_VALUE" and m.param_id == name]

    reply = param_set("PID_X_KP", 1.25)
    assert [r.param_value for r in reply] == [1.25]
    assert tuning_params.get("PID_X_KP") == 1.25
    version = tuning_params.version
    reply = param_set("PID_X_KP", 7.0)  # bound is [0, 2]
    assert [r.param_value for r in reply] == [1.25]
    assert tuning_params.get("PID_X_KP") == 1.25 and tuning_params.version == version
    assert any("PARAM_SET PID_X_KP: 7 outside [0, 2] 1/s" in t for t in h.texts())
    reply = param_set("SEARCH_STEPS", 12.5)  # INT32 must be whole
    assert [r.param_value for r in reply] == [12.0]
    reply = param_set("NO_SUCH", 1.0)
    assert reply == [] and any("unknown parameter 'NO_SUCH'" in t for t in h.texts())
    before = h.rx_count()
    h.gcs.mav.param_request_read_send(1, 1, b"INSP_TIME", -1)
    h.wait_delivered(before)
    start = len(h.received)
    h.tick()
    assert [m.param_value for _, m in h.received[start:] if m.get_type() == "PARAM_VALUE"] == [10.0]


def test_garbage_truncated_and_oversized_packets_do_not_stop_the_bridge(harness):
    """Random bytes, a cut frame, a bad CRC and a 10 kB datagram are counted; commands still work.
    The random bytes (no magic byte at the start) are refused before the parser sees them."""
    h = harness()
    h.tick()
    rng = np.random.default_rng(6)
    frame = h.gcs.mav.command_long_encode(1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0).pack(h.gcs.mav)
    bad_crc = bytearray(frame)
    bad_crc[-1] ^= 0xFF
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    dest = ("127.0.0.1", h.bridge.link.local_port)
    datagrams = [
        bytes(rng.integers(0, 256, 300, dtype=np.uint8).tolist()).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00"),
        frame[:20],
        bytes(bad_crc),
        bytes(rng.integers(0, 256, 10_000, dtype=np.uint8).tolist()),
    ]
    for d in datagrams:
        before = h.rx_count()
        raw.sendto(d, dest)
        h.wait_delivered(before)
    raw.close()
    st = h.bridge.stats()
    assert st.rx_not_mavlink == 1  # the random bytes: no MAVLink magic at the start
    assert st.rx_bad >= 1  # the bad CRC
    assert st.rx_truncated == 1
    assert st.rx_oversized == 1
    assert st.rx_packets == 0  # none of them was taken for a message
    h.fly(Stage(3, "INSPECT"))
    h.tick()
    assert [a.result for a in h.command(21)] == [5]  # the link still works
    h.tick(31)
    sys_status = h.of_type("SYS_STATUS")[-1]
    assert sys_status.errors_comm == st.rx_bad + st.rx_not_mavlink + 2 and sys_status.drop_rate_comm > 0


def test_signed_mode_refuses_unsigned_commands_while_telemetry_flows(harness):
    """With a key: unsigned COMMAND_LONG gets no ACK and no effect; a signed one works; telemetry is signed."""
    key = hashlib.sha256(b"labdrone test passphrase").digest()
    h = harness(signing_key=key)
    h.fly(Stage(3, "INSPECT"))
    h.tick(30)
    hb = h.of_type("HEARTBEAT")
    assert hb and all(m.get_signed() is False for m in hb)  # our GCS has no key: it cannot verify...
    # ...but the frames carry a signature: the incompat flag is set on every one.
    assert all(m.get_msgbuf()[2] & 0x01 for m in hb)
    assert h.command(21) == []
    assert h.bridge.poll_commands() == []
    assert h.bridge.stats().rx_unsigned_refused == 1
    n_att = len(h.of_type("ATTITUDE"))
    h.tick(30)
    assert len(h.of_type("ATTITUDE")) > n_att  # telemetry keeps flowing
    assert any("refused 1 unsigned" in t for t in h.texts())
    # A ground station with a wrong key is refused too; with the right key it is obeyed.
    h.gcs.setup_signing(hashlib.sha256(b"wrong").digest(), sign_outgoing=True)
    assert h.command(21) == []
    h.gcs.setup_signing(key, sign_outgoing=True)
    assert [a.result for a in h.command(21)] == [5]
    assert h.of_type("COMMAND_ACK")[-1].get_signed() is True  # verified by the ground's key now


def test_ground_link_lost_only_after_a_ground_station_was_seen(harness):
    """No GCS yet: never lost. After a GCS heartbeat, > 5 s of silence is lost; a new heartbeat restores."""
    h = harness()
    h.tick(200)
    assert not h.bridge.ground_link_lost(h.clock.now())
    h.heartbeat()
    h.tick()
    t_hb = h.clock.now()
    assert "Ground station 255:190 connected" in h.texts()
    assert not h.bridge.ground_link_lost(t_hb + 5.0)
    assert h.bridge.ground_link_lost(t_hb + 5.01)
    h.tick(int(5.2 * 30))
    assert "Ground link lost" in h.texts()
    h.heartbeat()
    h.tick()
    assert not h.bridge.ground_link_lost(h.clock.now())
    assert h.texts()[-1] == "Ground link back"


def _mavlogdump() -> list[str]:
    exe = shutil.which("mavlogdump.py") or str(Path(sys.executable).with_name("mavlogdump.py"))
    return [sys.executable, exe]


def test_tlog_records_sent_and_received_and_reads_back_with_mavlogdump(harness, tmp_path):
    """mavlogdump.py decodes the .tlog: our HEARTBEATs and ATTITUDEs, and the ground's COMMAND_LONG."""
    h = harness()
    h.fly(Stage(3, "INSPECT"))
    h.tick(60)
    h.command(21)
    h.tick(5)
    sent_att = len(h.of_type("ATTITUDE"))
    h.close()
    out = subprocess.run(
        _mavlogdump() + ["--dialect", "development", "--format", "csv", "--types", "ATTITUDE", str(h.tlog)],
        capture_output=True, text=True, timeout=60, check=True,
    ).stdout.strip().splitlines()
    assert out[0].startswith("timestamp,") and "roll" in out[0]
    assert len(out) - 1 == sent_att
    dump = subprocess.run(
        _mavlogdump() + ["--dialect", "development", "--types", "HEARTBEAT,COMMAND_LONG,COMMAND_ACK", str(h.tlog)],
        capture_output=True, text=True, timeout=60, check=True,
    ).stdout
    assert dump.count("HEARTBEAT {type : 2") == 3  # t = 0, 1, 2 s
    assert dump.count("COMMAND_LONG {target_system : 1, target_component : 1, command : 21") == 1
    assert dump.count("COMMAND_ACK {command : 21, result : 5") == 1


def test_timesync_requests_are_answered_with_the_executive_clock(harness):
    """TIMESYNC tc1=0 gets tc1 = ns since boot on the executive clock and ts1 mirrored."""
    h = harness()
    h.tick(30)
    before = h.rx_count()
    h.gcs.mav.timesync_send(0, 123456789)
    h.wait_delivered(before)
    start = len(h.received)
    h.tick()
    replies = [m for _, m in h.received[start:] if m.get_type() == "TIMESYNC"]
    assert len(replies) == 1 and replies[0].ts1 == 123456789
    assert replies[0].tc1 == pytest.approx(31 / 30 * 1e9, abs=1e3)  # 31 ticks after boot


def test_fuzzed_frames_never_stop_the_reader(harness):
    """1500 mutated copies of valid frames (flipped bytes, cut, spliced): the link still takes a command."""
    h = harness()
    h.fly(Stage(3, "INSPECT"))
    h.tick()
    rng = np.random.default_rng(66)
    mav = h.gcs.mav
    frames = [
        mav.command_long_encode(1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.param_set_encode(1, 1, b"GCS_TIMEOUT", 3.0, 9).pack(mav),
        mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav),
        mav.statustext_encode(4, b"x" * 50).pack(mav),
    ]
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    dest = ("127.0.0.1", h.bridge.link.local_port)
    for k in range(1500):
        if k % 50 == 0:  # pace: never more in flight than the socket buffer holds
            deadline = time.monotonic() + 5.0
            while h.rx_count() < k and time.monotonic() < deadline:
                time.sleep(0.001)
        f = bytearray(frames[int(rng.integers(len(frames)))])
        for i in rng.integers(0, len(f), int(rng.integers(1, 4))):
            f[int(i)] = int(rng.integers(256))
        cut = int(rng.integers(1, len(f) + 1))
        tail = bytes(frames[int(rng.integers(len(frames)))][int(rng.integers(0, 20)):])
        raw.sendto(bytes(f[:cut]) + (tail if rng.random() < 0.3 else b""), dest)
    raw.close()
    # Loopback UDP keeps order on one socket: once a sentinel request is answered, every fuzzed
    # datagram before it has been through the reader. (Resent each second in case the kernel
    # dropped it under load: UDP may.)
    deadline = time.monotonic() + 20.0
    next_send = 0.0
    while not any(m.get_type() == "PARAM_VALUE" and m.param_index == 1 for _, m in h.received):
        assert time.monotonic() < deadline, f"the sentinel was never answered: {h.bridge.stats()}"
        if time.monotonic() >= next_send:
            h.gcs.mav.param_request_read_send(1, 1, b"", 1)  # CMD_TIMEOUT: no fuzzed frame asks for it
            next_send = time.monotonic() + 1.0
        h.tick()
        time.sleep(0.005)
    assert h.bridge.link._thread.is_alive()
    st = h.bridge.stats()
    # the damage was seen and counted (a datagram whose first byte was hit is refused unparsed;
    # past its peer's burst budget the rest is dropped unparsed, also counted)
    assert st.rx_bad + st.rx_truncated + st.rx_not_mavlink + st.rx_over_budget > 1000
    h.bridge.poll_commands()  # whatever survived the mutations intact (a byte "changed" to itself)
    assert [a.result for a in h.command(21)] == [5]  # a fresh LAND: IN_PROGRESS
