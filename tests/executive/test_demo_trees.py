"""The shipped example trees, flown against the stub drone with scripted failures."""

import os

import pytest
from py_trees.common import Status

from labdrone.behaviours.navdata import NavdataCache
from labdrone.behaviours.registry import MissionServices, drone_registry
from labdrone.bt.builder import load_tree
from labdrone.drone.stub import StubDrone
from labdrone.drone.types import ControlState
from labdrone.executive.clock import SimClock
from labdrone.executive.record import FlightRecord
from labdrone.executive.runner import Runner

TREES = os.path.join(os.path.dirname(__file__), "..", "..", "labdrone", "trees")


def fly(name, drone, tree_id=None, runner_options=None, **entries):
    services = MissionServices(drone=drone, clock=SimClock(), navdata=NavdataCache())
    tree = load_tree(os.path.join(TREES, name), services=services, registry=drone_registry(), tree_id=tree_id)
    for key, value in entries.items():
        tree.blackboard.set(key, value)
    record = FlightRecord(tree.root, node_ids={k: o.node_id for k, o in tree.origins.items()})
    result = Runner(tree.root, services=services, record=record, max_time=120, **(runner_options or {})).run()
    return result, record, services


class DelayedLink:
    """A stepped drone whose navdata arrives ``delay`` s after capture (the simulator's first packet
    is ~32 ms late, a real AR.Drone's more): samples are released once the clock passes t + delay."""

    def __init__(self, inner, delay):
        self.inner = inner
        self.delay = delay
        self.held = []
        self.t = 0.0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step_to(self, t):
        self.t = t
        self.inner.step_to(t)

    def poll_navdata(self):
        from dataclasses import replace

        self.held += [replace(s, t_received=s.t_capture + self.delay) for s in self.inner.poll_navdata()]
        out = [s for s in self.held if s.t_received <= self.t + 1e-12]
        self.held = [s for s in self.held if s.t_received > self.t + 1e-12]
        return out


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


def test_runner_ends_cleanly_when_the_link_never_delivers_navdata():
    """A drone that never sends navdata: the runner waits its first_navdata_timeout (5 s), never
    ticks the tree (nothing was commanded, so nothing to land) and names the drone link."""
    drone = StubDrone(navdata_script=lambda state, s: None)
    result, _, _ = fly("demo.xml", drone)
    assert result.reason.startswith("no navdata: the drone link (StubDrone)") and result.ticks == 0
    assert result.t_end == 0.0 and not drone.calls("takeoff") and not drone.calls("land")
    assert not result.landed_by_failsafe


def test_demo_fails_cleanly_without_navdata_when_the_runner_does_not_wait():
    """With the runner's wait off the demo's own 3 s wait gives up; the runner lands (the tree ran
    and no navdata says where the drone is), then, with no navdata confirming, cuts the motors."""
    drone = StubDrone(navdata_script=lambda state, s: None)
    result, _, _ = fly("demo.xml", drone, runner_options={"first_navdata_timeout": None, "land_timeout": 2.0})
    assert result.reason.startswith("failure; landing not confirmed") and result.landed_by_failsafe
    assert result.t_end == pytest.approx(3.0, abs=1 / 30 + 1e-9) and not drone.calls("takeoff")
    assert result.land_confirmed is False and drone.calls("emergency")


@pytest.mark.parametrize("delay", [0.032, 0.2])
def test_demo_trees_fly_on_a_link_with_delay(delay):
    """Navdata 32 ms (simulator) or 200 ms late: the runner waits for the first sample, the battery
    and link conditions never see "no navdata yet", both demos complete."""
    result, record, _ = fly("demo.xml", DelayedLink(StubDrone(), delay))
    assert result.reason == "success"
    assert not any(x.get("feedback") == "no navdata yet" for x in record.lines)
    result, record, _ = fly("demo_failsafe.xml", DelayedLink(StubDrone(), delay), "GuardedHover",
                            min_battery="0.2", hover_s="2")
    assert result.reason == "success"
    waited = next(x for x in record.lines if x.get("event") == "navdata")["waited_s"]
    assert delay <= waited < delay + 1 / 30 + 1e-9  # the first tick slot after the first sample


def test_battery_condition_fails_before_the_first_sample_unless_the_runner_waits():
    """Oracle for the wait: BatteryAbove ticked before any sample arrived (32 ms late, no wait)
    fails with "no navdata yet"; with the runner's wait it succeeds at the first slot after it."""
    drone = DelayedLink(StubDrone(), 0.032)
    services = MissionServices(drone=drone, clock=SimClock(), navdata=NavdataCache())
    from labdrone.behaviours import BatteryAbove
    from labdrone.bt.ports import PortValues, parse_binding

    spec = BatteryAbove.PORTS[0]
    leaf = BatteryAbove("battery", ports=PortValues({spec.name: spec}, {spec.name: parse_binding(spec, "0.2")}, None),
                        navdata=services.navdata)
    result = Runner(leaf, services=services, first_navdata_timeout=None).run()
    assert result.reason == "failure" and leaf.feedback_message == "no navdata yet"
    fresh = MissionServices(drone=DelayedLink(StubDrone(), 0.032), clock=SimClock(), navdata=NavdataCache())
    result = Runner(BatteryAbove("battery", ports=leaf.ports, navdata=fresh.navdata), services=fresh).run()
    assert result.reason == "success" and result.t_end == pytest.approx(1 / 30)  # first slot after 32 ms


def test_failsafe_demo_main_tree_passes_parameters(capsys):
    """The file's main tree instantiates GuardedHover with literal parameters and completes (CLI)."""
    from labdrone.executive.cli import main

    assert main(["run", os.path.join(TREES, "demo_failsafe.xml")]) == 0
    assert main(["run", os.path.join(TREES, "demo_failsafe.xml"), "--tree", "GuardedHover",
                 "--set", "min_battery=0.99", "--set", "hover_s=5"]) == 1  # 100 % battery then 0.99 fails
    out = capsys.readouterr().out
    assert "success: root SUCCESS" in out and "failure: root FAILURE" in out
