"""The shipped example trees, flown against the stub drone with scripted failures."""

import os

import pytest
from py_trees.common import Status

from labdrone.behaviours.navdata import NavdataCache
from labdrone.drone.stub import StubDrone
from labdrone.drone.types import ControlState
from labdrone.executive.builder import load_tree
from labdrone.executive.clock import SimClock
from labdrone.executive.record import FlightRecord
from labdrone.executive.registry import Services
from labdrone.executive.runner import Runner

TREES = os.path.join(os.path.dirname(__file__), "..", "..", "labdrone", "trees")


def fly(name, drone, tree_id=None, **entries):
    services = Services(drone=drone, clock=SimClock(), navdata=NavdataCache())
    tree = load_tree(os.path.join(TREES, name), services=services, tree_id=tree_id)
    for key, value in entries.items():
        tree.blackboard.set(key, value)
    record = FlightRecord(tree.root, node_ids={k: o.node_id for k, o in tree.origins.items()})
    result = Runner(tree.root, services=services, record=record, max_time=120).run()
    return result, record, services


def first(record, path_end, new):
    return next(x["t"] for x in record.lines if x.get("path", "").endswith(path_end) and x["new"] == new)


def test_failsafe_lands_when_battery_runs_low():
    """Battery 30 % draining 1 %/s in flight: at 25 % (5 s after take-off) the hover is halted and the
    failsafe lands; the tree ends in FAILURE with the drone on the ground."""
    drone = StubDrone(battery=0.30, battery_drain_per_s=0.01)
    result, record, services = fly("demo_failsafe.xml", drone, "GuardedHover", min_battery="0.25", hover_s="60")
    assert result.reason == "failure" and not result.landed_by_failsafe
    t_land = drone.calls("land")[0].t
    assert t_land == pytest.approx(5.0, abs=1 / 15 + 1 / 30)  # one navdata period + one tick
    assert first(record, "/mission/Hover", "INVALID") == pytest.approx(t_land)
    assert services.navdata.latest.control_state == ControlState.LANDED


def test_failsafe_lands_when_navdata_stops():
    """Navdata lost from 4 s to 6 s: within max_age (0.5 s) plus a tick the mission is halted and the
    failsafe lands; when the link returns the abort stays latched (no second take-off)."""
    drone = StubDrone(navdata_script=lambda state, s: None if 4.0 <= state.t < 6.0 else s)
    result, record, _ = fly("demo_failsafe.xml", drone, "GuardedHover", min_battery="0.2", hover_s="60")
    t_land = drone.calls("land")[0].t
    t_last = 59 / 15  # last 15 Hz sample before the cut at 4 s
    assert t_last + 0.5 - 1e-9 <= t_land <= t_last + 0.5 + 1 / 30 + 1e-9  # first tick with age > max_age
    assert result.status == Status.FAILURE and len(drone.calls("takeoff")) == 1


def test_failsafe_mission_completes_when_healthy():
    """With a healthy drone the guarded mission takes off, hovers, lands and the tree succeeds."""
    result, record, _ = fly("demo_failsafe.xml", StubDrone(), "GuardedHover", min_battery="0.2", hover_s="2")
    assert result.reason == "success"
    assert first(record, "/mission/Land", "SUCCESS") == pytest.approx(2.0 + 2.0 + 1.5, abs=2 / 15)


def test_demo_fails_cleanly_without_navdata():
    """A drone that never sends navdata: the demo gives up after its 3 s wait, the runner lands."""
    drone = StubDrone(navdata_script=lambda state, s: None)
    result, _, _ = fly("demo.xml", drone)
    assert result.reason == "failure" and result.landed_by_failsafe
    assert result.t_end == pytest.approx(3.0, abs=1 / 30 + 1e-9) and not drone.calls("takeoff")


def test_failsafe_demo_main_tree_passes_parameters(capsys):
    """The file's main tree instantiates GuardedHover with literal parameters and completes (CLI)."""
    from labdrone.executive.cli import main

    assert main(["run", os.path.join(TREES, "demo_failsafe.xml")]) == 0
    assert main(["run", os.path.join(TREES, "demo_failsafe.xml"), "--tree", "GuardedHover",
                 "--set", "min_battery=0.99", "--set", "hover_s=5"]) == 1  # 100 % battery then 0.99 fails
    out = capsys.readouterr().out
    assert "success: root SUCCESS" in out and "failure: root FAILURE" in out
