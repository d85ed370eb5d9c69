"""The kill path: a ground emergency stop / flight termination cuts the motors through the runner's
`GroundKill` hook, whatever the tree does; the COMMAND_ACK is IN_PROGRESS until navdata shows the
motors off, then ACCEPTED. pymavlink ground station on loopback, stub drone."""

import os
import time

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil

from labdrone.behaviours.navdata import NavdataCache
from labdrone.behaviours.registry import MissionServices
from labdrone.drone.stub import StubDrone
from labdrone.executive.clock import SimClock
from labdrone.executive.runner import GroundKill, Runner, ground_command_kinds
from labdrone.telemetry import BridgeOptions, LandedState, MavlinkBridge, Stage, VehicleSnapshot

pytestmark = pytest.mark.network

IN_PROGRESS, ACCEPTED, UNSUPPORTED = 5, 0, 3


class Ground:
    """A pymavlink ground station (udpin, ephemeral port) and the bridge talking to it."""

    def __init__(self, clock):
        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="development",
                                              source_system=255, source_component=190)
        port = self.gcs.port.getsockname()[1]
        self.bridge = MavlinkBridge(clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{port}"))
        self.acks = []

    def send_and_wait(self, command, *params):
        st = self.bridge.stats()
        before = st.rx_packets
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(1, 1, command, 0, *p)
        deadline = time.monotonic() + 5.0
        while self.bridge.stats().rx_packets <= before:  # loopback delivery to the reader thread
            assert time.monotonic() < deadline, "the bridge did not receive the command within 5 s"
            time.sleep(0.001)

    def drain(self):
        while (m := self.gcs.recv_match(blocking=False)) is not None:
            if m.get_type() == "COMMAND_ACK":
                self.acks.append((m.command, m.result))

    def close(self):
        self.bridge.close()
        self.gcs.close()


def snapshot(t, navdata):
    latest = navdata.latest
    airborne = latest is not None and latest.control_state.airborne
    return VehicleSnapshot(t=t, estimate=None, stage=Stage(3, "INSPECT"), armed=airborne,
                           landed=LandedState.IN_AIR if airborne else LandedState.ON_GROUND,
                           battery=1.0 if latest is None else latest.battery)


@pytest.mark.parametrize("command,params", [(400, (0, 21196)), (185, (1,))])
def test_ground_kill_cuts_the_motors_of_a_tree_that_ignores_it(build, command, params):
    """Forced disarm (400, 21196) or flight termination (185) at t=3 s, the tree hovering and never
    reading it: emergency() within the same tick; IN_PROGRESS, then ACCEPTED once navdata shows the
    motors off; the runner does not land a drone whose motors are cut."""
    clock = SimClock()
    drone = StubDrone(takeoff_duration=1.0)
    services = MissionServices(drone=drone, clock=clock, navdata=NavdataCache())
    ground = Ground(clock)
    try:
        services = MissionServices(drone=drone, clock=clock, navdata=services.navdata, telemetry=ground.bridge)
        tree = build('<Sequence><TakeOff/><Hover duration="60"/></Sequence>', services_=services)
        sent = []

        def ground_station(t):
            if t >= 3.0 and not sent:
                ground.send_and_wait(command, *params)
                sent.append(t)

        def publish(t):
            ground.bridge.publish(snapshot(t, services.navdata))
            ground.drain()

        kill = GroundKill(ground.bridge, drone, services.navdata)
        result = Runner(tree.root, services=services, before_tick=[ground_station, kill], after_tick=[publish],
                        max_time=6.0).run()
        deadline = time.monotonic() + 2.0
        while len(ground.acks) < 2 and time.monotonic() < deadline:
            time.sleep(0.005)
            ground.drain()
        cuts = drone.calls("emergency")
        assert cuts and cuts[0].t == pytest.approx(sent[0]) and kill.confirmed
        assert len(cuts) == 1  # confirmed by the next navdata sample: no toggling re-send
        assert ground.acks == [(command, IN_PROGRESS), (command, ACCEPTED)]
        assert result.reason == "failure" and not drone.calls("land")  # Hover fails: not airborne
    finally:
        ground.close()


def test_ground_kill_resends_until_navdata_confirms():
    """An emergency() the drone never acts on (lost UDP) is re-sent every resend_s until navdata
    shows the motors off."""

    class Source:
        def __init__(self):
            self.pending = ["kill"]

        def take_kill_requests(self):
            out, self.pending = self.pending, []
            return out

    drone = StubDrone(takeoff_duration=0.0)
    navdata = NavdataCache()
    drone.takeoff()
    lost = [2]
    real = drone.emergency

    def flaky():
        if lost[0]:
            lost[0] -= 1
            drone.events.append(type(drone.events[0])(drone.now, "emergency_lost"))
            return
        real()
    drone.emergency = flaky
    kill = GroundKill(Source(), drone, navdata, resend_s=0.5)
    t = 0.0
    while t < 3.0 and not kill.confirmed:
        t += 1 / 30
        drone.step_to(t)
        navdata.drain(drone, t)
        kill(t)
    assert kill.confirmed and kill.sends == 3 and len(drone.calls("emergency")) == 1
    assert drone.calls("emergency")[0].t == pytest.approx(1.0 + 1 / 30, abs=1 / 30 + 1e-9)


def test_runner_tells_the_bridge_the_kinds_the_tree_reads(build, services):
    """The runner gives the telemetry bridge the tree's CommandRequested kinds (UNSUPPORTED for others)."""

    class Bridge:
        kinds = "never told"

        def set_tree_commands(self, kinds):
            self.kinds = kinds

    bridge = Bridge()
    svc = MissionServices(clock=SimClock(), telemetry=bridge, mission=object())
    tree = build('<Fallback><CommandRequested kind="land"/><Inverter><CommandRequested kind="call_teacher"/>'
                 '</Inverter><AlwaysSuccess/></Fallback>', services_=svc)
    Runner(tree.root, services=svc)
    assert bridge.kinds == frozenset({"land", "call_teacher"})
    assert ground_command_kinds(build('<AlwaysSuccess/>').root) == frozenset()
    unknowable = build('<CommandRequested kind="{k}"/>', services_=svc)
    assert ground_command_kinds(unknowable.root) is None


def test_a_session_with_telemetry_runs_the_kill_switch_first():
    """open_session with a MAVLink endpoint puts GroundKill before the mission's hook (the kill does not
    wait for the mission pipeline or the tree)."""
    from labdrone.executive.mission_session import MissionSetup
    from labdrone.executive.session import open_session

    probe = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="development")
    port = probe.port.getsockname()[1]
    session = open_session("sim", mission=MissionSetup(mavlink_url=f"udpout:127.0.0.1:{port}"))
    try:
        assert isinstance(session.before_tick[0], GroundKill) and len(session.before_tick) == 2
        assert session.before_tick[0].source is session.services.telemetry
    finally:
        session.close()
        probe.close()
