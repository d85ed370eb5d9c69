"""The whole inspection mission in the simulator, flown once and checked from several sides.

One flight (module fixture) of ``trees/inspect_instrument.xml`` with the default lab, seed 7 and
an 8 s inspection, recorded; the assertions below read its summary (ground truth), its mission
log and its flight record. Acceptance bounds are issue 7's: landed within 10 cm of the pad
centre, the instrument centred (5 cm, 5 deg) at least 90 % of the inspection.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from labdrone.executive.mission_run import fly_mission
from labdrone.executive.mission_session import MissionSetup

from .conftest import MAIN_TREE

pytestmark = pytest.mark.slow

STAGE_ORDER = ["INITIALISE", "DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "LAND"]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    record = tmp_path_factory.mktemp("record")
    t0 = time.perf_counter()
    run = fly_mission(MAIN_TREE, seed=7, setup=MissionSetup(inspect_s=8.0), record=str(record))
    return run, time.perf_counter() - t0, record


def test_mission_completes_and_lands_on_the_pad(flight):
    """The tree succeeds; the drone is landed within 10 cm of the pad centre (truth)."""
    run, _, _ = flight
    s = run.summary
    assert run.result.ok, s.reason
    assert s.landed
    assert s.landing_error_m <= 0.10


def test_instrument_held_centred(flight):
    """The inspection ends once the tracker has seen the instrument centred for the asked 8 s;
    by ground truth it is centred (5 cm, 5 deg) for at least 90 % of the inspection, which
    therefore lasts at most 8 / 0.9 s (+ one 30 Hz tick of slack each side)."""
    run = flight[0]
    s = run.summary
    end = next(e for e in run.mission.log.events if e[1] == "inspect_end")
    assert end[2]["status"] == "SUCCESS" and end[2]["centred_s"] >= 8.0
    assert 8.0 - 0.04 <= s.inspection_s <= 8.0 / 0.9 + 0.04
    assert s.centred_fraction >= 0.90
    assert s.median_centre_error_deg < 5.0


def test_six_stages_in_order(flight):
    """The stage log goes through the six stages in the thesis' order, no failsafe."""
    run = flight[0]
    names = [name for _, name in run.mission.stage_log if name != "IDLE"]
    assert names == STAGE_ORDER
    assert run.mission.failsafe == ""


def test_source_switching_world_object_world_pad(flight):
    """The EKF is corrected by the world source far, the homography near, the pad at the end,
    handed over with hysteresis (far threshold above the near one), and the record says so."""
    run = flight[0]
    switch = run.mission.switch
    assert [e.source for e in switch.events][:3] == ["object", "world", "pad"]
    to_object = switch.events[0]
    assert "tracked at" in to_object.reason
    assert float(to_object.reason.split(" at ")[1].split()[0]) <= switch.near_m + 0.005  # printed to 1 cm
    accepted = run.mission.estimator.accepted
    assert accepted.get("world", 0) > 100 and accepted.get("object", 0) > 100 and accepted.get("pad", 0) > 50


def test_landmark_placed_near_the_true_instrument(flight):
    """The stored landmark is within 0.3 m of the true oscilloscope (the world estimate's own error,
    map scale and drift, is in it; the inspection itself flies relative to the homography)."""
    run = flight[0]
    true = np.asarray(run.mission.lab.instrument("oscilloscope").center_m)
    assert np.linalg.norm(run.mission.landmarks["oscilloscope"][:3, 3] - true) < 0.3


def test_faster_than_real_time(flight):
    """The simulated mission runs faster than real time (wall clock of this test run)."""
    run, wall, _ = flight
    assert run.summary.duration_s / wall > 1.0


def test_flight_record_and_report(flight, tmp_path):
    """The record holds the tree JSONL, estimator+truth arrays, the tlog, snapshots; `labdrone
    report` turns it into the four PNGs and the summary table."""
    from pymavlink import mavutil

    from labdrone.executive.cli import main

    run, _, record = flight
    lines = (record / "flight_record.jsonl").read_text().splitlines()
    assert any(json.loads(line).get("event") == "stop" for line in lines)
    m = np.load(record / "mission.npz")
    truth = np.load(record / "truth.npz")
    assert len(m["t"]) == run.result.ticks and set(np.unique(m["source"])) >= {"world", "object", "pad"}
    assert truth["state"].shape[1] == 10
    snaps = list((record / "snapshots").glob("*.png"))
    assert any("oscilloscope" in p.name for p in snaps) and any("pad" in p.name for p in snaps)
    tlog = mavutil.mavlink_connection(str(record / "telemetry.tlog"), dialect="development")
    kinds = set()
    while (msg := tlog.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "STATUSTEXT"} <= kinds
    assert main(["report", str(record), "--out", str(tmp_path)]) == 0
    for name in ("pose.png", "path.png", "commands.png", "tracking.png", "summary.md"):
        assert (tmp_path / name).stat().st_size > 1000 or name == "summary.md"
    assert "landing error" in (tmp_path / "summary.md").read_text()
