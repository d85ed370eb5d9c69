"""The stream schedule, STATUSTEXT chunking and the custom-mode map (no sockets)."""

from __future__ import annotations

import json

from pymavlink.dialects.v20 import development as mavlink2

from labdrone.telemetry import DEFAULT_STAGES
from labdrone.telemetry.snapshot import LabOrigin, custom_mode_map, install_custom_mode_map
from labdrone.telemetry.streams import StreamEncoder, StreamSchedule


def test_schedule_keeps_the_average_rate_on_a_30_hz_tick():
    """4 Hz on 30 Hz ticks for 30 s: exactly 120 sends, never two in one tick, no burst after a stall."""
    s = StreamSchedule({"A": 4.0, "B": 0.0})
    sent = [t for k in range(900) for t in [k / 30.0] if s.due(t)]
    assert len(sent) == 120
    assert min(b - a for a, b in zip(sent, sent[1:])) > 1 / 30.0 - 1e-9
    assert s.due(100.0) == ["A"] and s.due(100.0 + 1 / 30) == []  # after a 70 s stall: one, not 280


def test_nearly_due_streams_share_the_ticks_of_the_10_hz_ones():
    """Default rates, 30 Hz ticks, 60 s: only the 10 Hz ticks send; counts exact ±1; intervals
    within the early bound (min(25 % of the period, 0.1 s)) plus one tick of quantisation."""
    from labdrone.telemetry import DEFAULT_RATES_HZ

    s = StreamSchedule(DEFAULT_RATES_HZ)
    tick = 1 / 30.0
    sends: dict[str, list[float]] = {name: [] for name in DEFAULT_RATES_HZ}
    busy = 0
    for k in range(1800):
        due = s.due(k * tick)
        busy += bool(due)
        for name in due:
            sends[name].append(k * tick)
    assert busy == len(sends["ATTITUDE"]) == 600  # no tick sends without the 10 Hz streams
    for name, rate in DEFAULT_RATES_HZ.items():
        times = sends[name]
        assert abs(len(times) - rate * 60.0) <= 1, (name, len(times))
        period = 1.0 / rate
        early = min(0.25 * period, 0.1)
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert min(gaps) >= period - early - tick - 1e-9 and max(gaps) <= period + early + tick + 1e-9, name
    # Without the merge the 4 Hz stream needs ticks of its own (the cost the merge removes).
    plain = StreamSchedule(DEFAULT_RATES_HZ, early_fraction=0.0)
    assert sum(bool(plain.due(k * tick)) for k in range(1800)) > 600


def test_long_statustext_is_chunked_and_custom_mode_map():
    """A 120-char text goes out as 3 chunks sharing an id; the MAVProxy mode map lists every stage."""
    enc = StreamEncoder(mavlink2.MAVLink(None, 1, 1), origin=LabOrigin(), boot_time=0.0)
    text = "x" * 120
    msgs = enc.statustext(4, text)
    assert [m.chunk_seq for m in msgs] == [0, 1, 2] and len({m.id for m in msgs}) == 1 and msgs[0].id != 0
    assert b"".join(m.text if isinstance(m.text, bytes) else m.text.encode() for m in msgs) == text.encode()
    assert custom_mode_map() == {"2": {str(k): v for k, v in DEFAULT_STAGES.items()}}


def test_install_custom_mode_map_keeps_other_vehicle_types(tmp_path):
    """An existing map for another MAV_TYPE survives; ours is written under "2" (quadrotor)."""
    path = tmp_path / "custom_mode_map.json"
    path.write_text(json.dumps({"1": {"0": "MANUAL"}}))
    assert install_custom_mode_map(tmp_path) == path
    data = json.loads(path.read_text())
    assert data["1"] == {"0": "MANUAL"} and data["2"]["3"] == "INSPECT"
