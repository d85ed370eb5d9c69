"""Each failsafe of ``trees/inspect_instrument.xml`` in the simulator, triggered by the world
(battery, a ground station that goes quiet or commands an emergency stop, a silent sensor, a
behaviour that raises), with what the drone then does judged from ground truth."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from labdrone.behaviours import InitialiseLocalisation
from labdrone.drone.types import ControlState
from labdrone.executive.mission_run import fly_mission
from labdrone.executive.mission_session import MissionSetup

from .conftest import MAIN_TREE, lab_variant, silence_after

pytestmark = [pytest.mark.slow]


def _landing_time(truth) -> float:
    return next(e.t for e in truth.events if e.kind == "state" and e.detail == "LANDING")


def _final(run):
    truth = run.drone.truth
    return truth.control_states[-1], truth.states[-1]


class GroundStation:
    """A pymavlink GCS on loopback: heartbeats each simulated second until ``quiet_from`` (s),
    optionally one COMMAND_LONG at ``command_at`` (s). Runs as a before-tick hook."""

    def __init__(self, *, quiet_from: float = math.inf, command_at: float = math.inf, command=None) -> None:
        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="development", source_system=255,
                                              source_component=190)
        self.url = f"udpout:127.0.0.1:{self.gcs.port.getsockname()[1]}"
        self.quiet_from, self.command_at, self.command = quiet_from, command_at, command
        self.next_beat = 0.0
        self.last_beat = -math.inf
        self.sent_command = False
        self.heard = False

    def factory(self, session):
        def hook(t: float) -> None:
            while (msg := self.gcs.recv_match(blocking=False)) is not None:
                self.heard = self.heard or msg.get_type() == "HEARTBEAT"
            if not self.heard:
                return
            if t >= self.next_beat and t < self.quiet_from:
                mav = mavutil.mavlink
                self.gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.next_beat = t + 1.0
                self.last_beat = t
            if t >= self.command_at and not self.sent_command:
                self.gcs.mav.command_long_send(1, 1, *self.command)
                self.sent_command = True
            time.sleep(0.0005)  # let the bridge's reader thread take what arrived
        return hook


def test_low_battery_returns_home_and_lands_on_the_pad(lab_dir):
    """Battery below the return fraction mid-mission: failsafe low_battery, home, pad, landed
    within 10 cm of its centre; the mission reports failure."""
    (lab_dir / "battery").mkdir()
    lab = lab_variant(lab_dir / "battery", replace={r"^initial_fraction = 1\.0": "initial_fraction = 0.262"})
    run = fly_mission(MAIN_TREE, seed=5, lab_path=lab, setup=MissionSetup(inspect_s=8.0))
    assert not run.result.ok
    assert run.mission.failsafe == "low_battery"
    names = [n for _, n in run.mission.stage_log]
    assert names.index("FAILSAFE") < names.index("GO_HOME") < names.index("FIND_PAD") < names.index("LAND")
    state, x = _final(run)
    assert state == ControlState.LANDED
    assert math.hypot(x[0], x[1]) <= 0.10


def test_ground_link_lost_returns_home_and_lands(lab_dir):
    """A ground station that stops its heartbeats at 14 s: after the 5 s link timeout the mission
    turns to failsafe ground_link_lost, flies home and lands on the pad."""
    gcs = GroundStation(quiet_from=14.0)
    run = fly_mission(MAIN_TREE, seed=6, setup=MissionSetup(inspect_s=8.0, mavlink_url=gcs.url),
                      before_tick=gcs.factory)
    assert run.mission.failsafe == "ground_link_lost"
    t_failsafe = next(t for t, k, d in run.mission.log.events if k == "failsafe")
    # the link timeout (lab failsafe.ground_link_timeout_s = 5 s) after the last heartbeat, plus a tick
    assert 13.0 < gcs.last_beat < 14.0
    assert gcs.last_beat + 5.0 <= t_failsafe <= gcs.last_beat + 5.0 + 0.2
    state, x = _final(run)
    assert state == ControlState.LANDED
    assert math.hypot(x[0], x[1]) <= 0.10


def test_emergency_stop_cuts_the_motors():
    """COMPONENT_ARM_DISARM with the force code (21196) from the ground: the motors are cut
    (firmware emergency) within half a second, without any landing sequence, and the mission
    does not go on."""
    disarm = (mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
    gcs = GroundStation(command_at=6.0, command=disarm)
    run = fly_mission(MAIN_TREE, seed=7, setup=MissionSetup(mavlink_url=gcs.url), before_tick=gcs.factory,
                      max_time=12.0)
    assert not run.result.ok
    assert "DETECT" not in [n for _, n in run.mission.stage_log]
    truth = run.drone.truth
    cut = [e for e in truth.events if "emergency" in (e.detail + e.kind).lower()]
    assert cut and 6.0 <= cut[0].t <= 6.5
    # it falls (down within 1 s of the cut), instead of a 0.45 m/s landing (> 2 s from 1 m)
    down = next(e.t for e in truth.events if e.kind == "state" and e.detail.startswith("LANDED"))
    assert down - cut[0].t < 1.0
    assert not truth.control_states[-1].airborne


def test_navdata_silent_lands_at_once():
    """No navdata from 6 s on: after 3 s of silence the tree lands (AT*REF land reaches the drone),
    failsafe navdata_silent."""
    run = fly_mission(MAIN_TREE, seed=8, before_tick=silence_after(6.0, "poll_navdata"), max_time=30.0)
    assert run.mission.failsafe == "navdata_silent"
    t_land = _landing_time(run.drone.truth)
    assert 9.0 <= t_land <= 9.0 + 0.5
    assert _final(run)[0] == ControlState.LANDED


def test_localisation_lost_lands_in_place():
    """The video link dies during the inspection (no frames, hence no homography and no SLAM poses):
    3 s without any pose correction, the drone lands where it is, failsafe localisation_lost."""
    run = fly_mission(MAIN_TREE, seed=9, setup=MissionSetup(inspect_s=30.0),
                      before_tick=silence_after(33.0, "poll_visual_poses", "latest_frame"), max_time=60.0)
    start = next(t for t, k, _ in run.mission.log.events if k == "inspect_start")
    assert start < 33.0  # the fault hits during the inspection
    assert run.mission.failsafe == "localisation_lost"
    truth = run.drone.truth
    t_land = _landing_time(truth)
    assert 36.0 <= t_land <= 37.0  # 3 s of nothing after the last pose, then the next ticks
    where = truth.at(33.0).position
    state, x = _final(run)
    assert state == ControlState.LANDED
    # in place, not flown home: over the plain floor patch neither the flow nor any pose source
    # holds the drone: the firmware hovers on inertial dead reckoning and drifts (~0.7 m here)
    assert math.hypot(x[0] - where[0], x[1] - where[1]) < 1.0
    assert math.hypot(x[0], x[1]) > 3.0


def test_exception_in_a_behaviour_lands(monkeypatch):
    """A behaviour that raises mid-flight: the leaf fails with the exception as its reason (the
    executive turns leaf exceptions into FAILURE), the failsafe lands the drone where it is."""
    calls = {"n": 0}

    def broken(self):
        calls["n"] += 1
        if calls["n"] > 30:
            raise RuntimeError("scale manoeuvre blew up")
        return original(self)

    original = InitialiseLocalisation.update
    monkeypatch.setattr(InitialiseLocalisation, "update", broken)
    run = fly_mission(MAIN_TREE, seed=10, max_time=30.0)
    assert run.result.leaf_exceptions == 1
    assert run.mission.failsafe == "stage_failed"
    assert "exception: RuntimeError: scale manoeuvre blew up" in run.summary.reason
    t_land = _landing_time(run.drone.truth)
    t_raise = next(t for t, k, _ in run.mission.log.events if k == "step_failed")
    assert t_raise <= t_land <= t_raise + 0.5
    assert _final(run)[0] == ControlState.LANDED
