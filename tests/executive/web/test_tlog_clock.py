"""The record's telemetry.tlog is stamped with the flight's own clock, not the wall clock."""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

import labdrone.trees
from labdrone.executive.cli import main
from labdrone.telemetry.tlog import FlightTime, TlogWriter

DEMO = Path(labdrone.trees.__file__).parent / "demo.xml"


def test_flight_time_follows_the_clock_from_its_anchor(tmp_path):
    """FlightTime = UNIX anchor + clock advance; a TlogWriter stamps with it."""
    class Clock:
        t = 50.0

        def now(self):
            return self.t

    clock = Clock()
    stamp = FlightTime(clock, wall_time=lambda: 1_600_000_000.0)
    writer = TlogWriter(tmp_path / "x.tlog", wall_time=stamp)
    writer.write(b"\xfd" + bytes(11))
    clock.t = 62.5
    writer.write(b"\xfd" + bytes(11))
    writer.close()
    raw = (tmp_path / "x.tlog").read_bytes()
    stamps = [int.from_bytes(raw[i:i + 8], "big") for i in (0, 20)]
    assert stamps == [1_600_000_000_000_000, 1_600_000_012_500_000]


def test_a_fast_simulated_flight_spans_its_own_duration_in_the_tlog(tmp_path):
    """A faster-than-real-time run's tlog spans the flight's simulated time (within a tick or two),
    as mavutil (mavlogdump) reads it; with wall-clock stamps it spanned only the run's wall time."""
    assert main(["run", str(DEMO), "--record", str(tmp_path), "--quiet", "--fast"]) == 0
    stop = [json.loads(line) for line in (tmp_path / "flight_record.jsonl").read_text().splitlines()][-1]
    assert stop["event"] == "stop"
    log = mavutil.mavlink_connection(str(tmp_path / "telemetry.tlog"), dialect="development")
    stamps = []
    while (m := log.recv_match()) is not None:
        stamps.append(m._timestamp)
    assert len(stamps) > 100
    assert abs((stamps[-1] - stamps[0]) - stop["t"]) < 0.25  # first packets go out on the first tick
    assert all(b >= a for a, b in zip(stamps, stamps[1:]))
