"""Flight behaviours and conditions against the stub drone, ticked step by step."""

import dataclasses

import pytest
from py_trees.common import Status

from labdrone.behaviours import BatteryAbove, Hover, IsFlying, Land, NavdataAlive, NavdataCache, TakeOff
from labdrone.bt import Blackboard, Literal, PortError, PortSpec, PortValues, Ref, check_port_value
from labdrone.drone.stub import StubDrone
from labdrone.drone.types import ControlState, StateBit


class Clock:
    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t


def ports(cls, **values):
    specs = {p.name: p for p in cls.PORTS}
    bindings = {p.name: Literal(check_port_value(p, p.default)) for p in cls.PORTS if p.has_default}
    bindings.update({k: Literal(check_port_value(specs[k], v)) for k, v in values.items()})
    return PortValues(specs, bindings, Blackboard())


def fly(behaviour, drone, nav, clock, *, seconds, dt=1 / 30):
    """Tick ``behaviour`` like the runner does until it finishes or ``seconds`` pass."""
    t_end = clock.t + seconds
    while clock.t <= t_end + 1e-9:
        drone.step_to(clock.t)
        nav.drain(drone, clock.t)
        behaviour.tick_once()
        if behaviour.status != Status.RUNNING:
            return behaviour.status
        clock.t += dt
    return behaviour.status


@pytest.fixture
def rig():
    drone, nav, clock = StubDrone(takeoff_duration=2.0, land_duration=1.5), NavdataCache(), Clock()
    drone.step_to(0.0)
    nav.drain(drone, 0.0)
    return drone, nav, clock


def test_takeoff_succeeds_when_hovering(rig):
    """TakeOff asks once and succeeds when navdata reports HOVERING (2 s in the stub), not before."""
    drone, nav, clock = rig
    b = TakeOff("takeoff", ports=ports(TakeOff), drone=drone, clock=clock, navdata=nav)
    assert fly(b, drone, nav, clock, seconds=5) == Status.SUCCESS
    assert len(drone.calls("takeoff")) == 1
    assert clock.t == pytest.approx(2.0, abs=1 / 15 + 1e-9)  # within one navdata period of the 2 s climb


def test_takeoff_times_out_and_fails_on_emergency(rig):
    """TakeOff fails after its timeout if the drone never hovers, and at once on an emergency."""
    drone, nav, clock = rig
    drone.emergency()
    b = TakeOff("takeoff", ports=ports(TakeOff, timeout="1.0"), drone=drone, clock=clock, navdata=nav)
    assert fly(b, drone, nav, clock, seconds=3) == Status.FAILURE
    assert "emergency" in b.feedback_message

    stuck = StubDrone(navdata_script=lambda s, n: dataclasses.replace(n, control_state=ControlState.LANDED))
    nav2, clock2 = NavdataCache(), Clock()
    b = TakeOff("takeoff", ports=ports(TakeOff, timeout="1.0"), drone=stuck, clock=clock2, navdata=nav2)
    assert fly(b, stuck, nav2, clock2, seconds=3) == Status.FAILURE
    assert clock2.t == pytest.approx(1.0, abs=1 / 30 + 1e-9) and "no hovering state" in b.feedback_message


def test_hover_then_land(rig):
    """Hover holds the hover command for its duration; Land succeeds once LANDED is reported."""
    drone, nav, clock = rig
    fly(TakeOff("t", ports=ports(TakeOff), drone=drone, clock=clock, navdata=nav), drone, nav, clock, seconds=5)
    t0 = clock.t
    hover = Hover("h", ports=ports(Hover, duration="1.5"), drone=drone, clock=clock, navdata=nav)
    assert fly(hover, drone, nav, clock, seconds=3) == Status.SUCCESS
    assert clock.t - t0 == pytest.approx(1.5, abs=1 / 30 + 1e-9)
    sends = drone.calls("send")
    assert sends and all(e.command.hover for e in sends)
    land = Land("l", ports=ports(Land), drone=drone, clock=clock, navdata=nav)
    t1 = clock.t
    assert fly(land, drone, nav, clock, seconds=5) == Status.SUCCESS
    assert clock.t - t1 == pytest.approx(1.5, abs=1 / 15 + 1e-9)
    assert nav.latest.control_state == ControlState.LANDED


def test_hover_fails_on_the_ground(rig):
    """Hover refuses to run when navdata says the drone is landed."""
    drone, nav, clock = rig
    hover = Hover("h", ports=ports(Hover), drone=drone, clock=clock, navdata=nav)
    assert fly(hover, drone, nav, clock, seconds=1) == Status.FAILURE and not drone.calls("send")


def test_conditions(rig):
    """BatteryAbove, NavdataAlive and IsFlying read the drained navdata; no navdata means FAILURE."""
    drone, nav, clock = rig
    empty = NavdataCache()
    assert BatteryAbove("b", ports=ports(BatteryAbove), navdata=empty).update() == Status.FAILURE
    assert BatteryAbove("b", ports=ports(BatteryAbove, threshold="0.5"), navdata=nav).update() == Status.SUCCESS
    assert BatteryAbove("b", ports=ports(BatteryAbove, threshold="1.0"), navdata=nav).update() == Status.FAILURE
    with pytest.raises(PortError, match=r"expects a value in \[0, 1\]"):
        ports(BatteryAbove, threshold="1.5")  # a literal out of range: refused when the tree is built
    specs = {p.name: p for p in BatteryAbove.PORTS}
    bb = Blackboard()
    bb.set("level", 1.5)
    from_entry = BatteryAbove("b", ports=PortValues(specs, {"threshold": Ref("level")}, bb), navdata=nav)
    from_entry.tick_once()  # an entry out of range: a FAILURE with the reason, not an exception
    assert from_entry.status == Status.FAILURE and "expects a value in [0, 1]" in from_entry.feedback_message
    alive = NavdataAlive("a", ports=ports(NavdataAlive, max_age="0.2"), navdata=nav, clock=clock)
    assert alive.update() == Status.SUCCESS
    clock.t = 0.3  # no drain since t = 0
    assert alive.update() == Status.FAILURE
    assert IsFlying("f", ports=ports(IsFlying), navdata=nav).update() == Status.FAILURE


def test_stub_drone_navdata_rate_battery_and_low_battery_bit():
    """The stub emits navdata at its rate, drains the battery in flight and sets LOW_BATTERY below 20 %."""
    drone = StubDrone(navdata_rate_hz=15, battery=0.25, battery_drain_per_s=0.01)
    drone.step_to(0.0)
    drone.takeoff()
    drone.step_to(10.0)
    samples = drone.poll_navdata()
    assert len(samples) == 151 and [s.seq for s in samples] == list(range(151))
    assert samples[-1].battery == pytest.approx(0.25 - 0.01 * 10, abs=1e-9)
    assert samples[-1].state & StateBit.LOW_BATTERY and not samples[0].state & StateBit.LOW_BATTERY
    assert drone.poll_navdata() == []
    with pytest.raises(ValueError, match="must not decrease"):
        drone.step_to(5.0)


def test_port_values_convert_blackboard_strings():
    """A port bound to an entry converts strings like an XML literal, and names what is wrong."""
    spec = PortSpec("duration", "duration")
    bb = Blackboard()
    values = PortValues({"duration": spec}, {"duration": Ref("d")}, bb)
    with pytest.raises(PortError, match="has not been written"):
        values.get("duration")
    bb.set("d", "250ms")
    assert values.get("duration") == pytest.approx(0.25)
    bb.set("d", "soon")
    with pytest.raises(PortError, match="expects a duration"):
        values.get("duration")


def test_stub_state_machine_and_altitude():
    """Take-off climbs linearly to hover altitude in takeoff_duration; a landing begun mid-climb
    descends from the altitude reached; events are recorded with their times."""
    drone = StubDrone(takeoff_duration=2.0, land_duration=1.0, hover_altitude=1.2)
    drone.step_to(0.5)
    drone.takeoff()
    drone.step_to(1.5)
    assert drone.state().control_state == ControlState.TAKING_OFF
    assert drone.state().altitude == pytest.approx(1.2 * 0.5)
    drone.land()
    drone.step_to(2.0)
    assert drone.state().control_state == ControlState.LANDING
    assert drone.state().altitude == pytest.approx(0.6 * 0.5)
    drone.step_to(2.6)
    assert drone.state().control_state == ControlState.LANDED and drone.state().altitude == 0.0
    assert [(e.kind, e.t) for e in drone.events] == [("takeoff", 0.5), ("land", 1.5)]


@pytest.mark.parametrize("kind, text, expected", [
    ("float", " 2.5 ", 2.5), ("int", "-1", -1), ("bool", "TRUE", True), ("bool", "0", False),
    ("duration", "1.5", 1.5), ("duration", "250ms", 0.25), ("duration", "3s", 3.0), ("msec", "1500", 1.5),
])
def test_port_literals_convert(kind, text, expected):
    """XML literals convert to the port type (durations and msec to seconds)."""
    assert check_port_value(PortSpec("p", kind), text) == pytest.approx(expected)


@pytest.mark.parametrize("kind, value", [
    ("float", "nan"), ("float", "1e999"), ("int", "2.5"), ("bool", "yes"), ("duration", "-1"),
    ("duration", "5min"), ("msec", "-3"), ("msec", float("inf")), ("str", 3), ("float", True),
])
def test_port_values_rejected(kind, value):
    """Values outside the port type are PortErrors naming the port and the value."""
    with pytest.raises(PortError, match=r"port 'p' expects"):
        check_port_value(PortSpec("p", kind), value)


def test_stub_frames_newest_only_and_camera_switch():
    """Scripted frames are released when received; latest_frame hands out the newest once; a frame
    callable sees the selected camera."""
    import numpy as np

    from labdrone.drone.types import CameraId, Frame

    image = np.zeros((4, 6), np.uint8)
    frames = [Frame(t_capture=0.1 * k - 0.05, t_received=0.1 * k, camera=CameraId.FRONT, seq=k, image=image)
              for k in range(1, 6)]
    drone = StubDrone(frames=frames)
    drone.step_to(0.05)
    assert drone.latest_frame() is None
    drone.step_to(0.35)
    assert drone.latest_frame().seq == 3 and drone.latest_frame() is None  # 1 and 2 dropped, 3 given once
    seen = []

    def render(t, camera):
        seen.append(camera)
        return Frame(t_capture=t, t_received=t, camera=camera, seq=len(seen), image=image)
    drone = StubDrone(frames=render)
    drone.step_to(0.1)
    drone.select_camera(CameraId.BOTTOM)
    drone.step_to(0.2)
    assert seen == [CameraId.FRONT, CameraId.BOTTOM]  # one call per step_to, with the camera then selected
    assert drone.latest_frame().camera == CameraId.BOTTOM and drone.camera == CameraId.BOTTOM
    assert [e.kind for e in drone.events] == ["select_camera"]


def test_takeoff_never_succeeds_on_a_sample_from_before_its_request():
    """A HOVERING sample 2 s old (navdata stopped since): not fresh, so TakeOff asks for a take-off
    and, with no sample after the request, times out instead of succeeding at once."""
    drone = StubDrone(navdata_script=lambda s, n: None)  # the link is silent from now on
    nav, clock = NavdataCache(), Clock()
    drone.step_to(0.0)
    old = NavdataSampleFactory.hovering(t=0.0)
    nav.ingest([old], 0.0)
    clock.t = 2.0
    drone.step_to(2.0)
    b = TakeOff("takeoff", ports=ports(TakeOff, timeout="1.0"), drone=drone, clock=clock, navdata=nav)
    b.tick_once()
    assert b.status == Status.RUNNING and len(drone.calls("takeoff")) == 1
    assert fly(b, drone, nav, clock, seconds=2) == Status.FAILURE and "no hovering state" in b.feedback_message


def test_takeoff_when_already_airborne_asks_nothing_and_waits_for_a_newer_sample(rig):
    """Hovering with live navdata: TakeOff sends no second take-off and succeeds on the first sample
    received after it started (not on the one already in the cache)."""
    drone, nav, clock = rig
    fly(TakeOff("t", ports=ports(TakeOff), drone=drone, clock=clock, navdata=nav), drone, nav, clock, seconds=5)
    clock.t += 1 / 30
    drone.step_to(clock.t)
    nav.drain(drone, clock.t)
    t_start = clock.t
    again = TakeOff("again", ports=ports(TakeOff), drone=drone, clock=clock, navdata=nav)
    assert fly(again, drone, nav, clock, seconds=1) == Status.SUCCESS
    assert len(drone.calls("takeoff")) == 1
    assert nav.latest.t_received > t_start and clock.t - t_start <= 1 / 15 + 1e-9


class NavdataSampleFactory:
    @staticmethod
    def hovering(*, t):
        from labdrone.drone.types import NavdataSample

        return NavdataSample(t_capture=t, t_received=t, seq=0, state=StateBit.NAVDATA_DEMO | StateBit.FLYING,
                             control_state=ControlState.HOVERING, battery=0.9, roll=0.0, pitch=0.0, yaw=0.0,
                             altitude=1.0, vx=0.0, vy=0.0)
