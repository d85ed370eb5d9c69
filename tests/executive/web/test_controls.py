"""The page's controls go through the bridge's command path: real COMMAND_LONGs, its ACKs back."""

from __future__ import annotations

import os
import socket

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink import mavutil

from labdrone.bt.blackboard import Blackboard
from labdrone.estimation.state import StateEstimate
from labdrone.executive.web.controls import WEB_SYSTEM, CommandChannel, CommandError, parse_command
from labdrone.telemetry import BridgeOptions, LandedState, MavlinkBridge, Stage, VehicleSnapshot

INSTRUMENTS = ("oscilloscope", "multimeter", "signal_generator")


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t


@pytest.fixture()
def rig(tmp_path):
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a ground port nobody reads: no ICMP refusals
    sink.bind(("127.0.0.1", 0))
    clock = FakeClock()
    bridge = MavlinkBridge(clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{sink.getsockname()[1]}",
                                                        tlog_path=str(tmp_path / "t.tlog"), instrument_count=3))
    board = Blackboard()
    board.set("inspect_s", 20.0)
    mono = [0.0]
    channel = CommandChannel(bridge, blackboard=lambda: board, monotonic=lambda: mono[0])
    answers: list = []
    yield bridge, clock, board, channel, answers, mono, tmp_path / "t.tlog"
    bridge.close()
    sink.close()


def snapshot(clock, stage=Stage(0, "IDLE"), landed=LandedState.ON_GROUND, instrument=-1):
    est = StateEstimate(clock.t, np.zeros(10), np.eye(10) * 0.01, "none")
    return VehicleSnapshot(t=clock.t, estimate=est, stage=stage, armed=landed is not LandedState.ON_GROUND,
                           landed=landed, instrument=instrument)


def tick(bridge, clock, **kw):
    clock.t += 1 / 30
    bridge.publish(snapshot(clock, **kw))


def test_start_is_a_mission_start_in_progress_then_accepted_and_sets_the_inspection_time(rig):
    """start -> MISSION_START(p1 = instrument index) queued for the tree, IN_PROGRESS, inspect_s on the
    blackboard at once, ACCEPTED once a snapshot shows the mission started with that instrument."""
    bridge, clock, board, channel, answers, _, _ = rig
    tick(bridge, clock)
    channel.send(parse_command({"command": "start", "instrument": "multimeter", "inspect_s": 7}, instruments=INSTRUMENTS),
                 answers.append)
    queued = bridge.poll_commands()
    assert [(c.kind.value, dict(c.params), c.source[0]) for c in queued] == [("mission_start", {"instrument": 1}, WEB_SYSTEM)]
    assert [(a.result, a.final) for a in answers] == [("IN_PROGRESS", False)]
    assert board.get("inspect_s") == 7.0
    tick(bridge, clock, stage=Stage(1, "INITIALISE"), landed=LandedState.TAKEOFF, instrument=1)
    assert [(a.result, a.final) for a in answers] == [("IN_PROGRESS", False), ("ACCEPTED", True)]
    assert channel.in_flight == 0


def test_refusals_come_back_with_the_bridges_reason_and_change_nothing(rig):
    """go home on the ground is DENIED 'on the ground'; a denied start leaves inspect_s alone."""
    bridge, clock, board, channel, answers, _, _ = rig
    tick(bridge, clock, stage=Stage(2, "DETECT"), landed=LandedState.IN_AIR)
    channel.send(parse_command({"command": "start", "instrument": "oscilloscope", "inspect_s": 5}, instruments=INSTRUMENTS),
                 answers.append)
    tick(bridge, clock, stage=Stage(2, "DETECT"), landed=LandedState.IN_AIR)
    assert answers[-1].result == "TEMPORARILY_REJECTED" and "mission running" in answers[-1].reason
    assert board.get("inspect_s") == 20.0
    tick(bridge, clock)
    channel.send(parse_command({"command": "go_home"}, instruments=INSTRUMENTS), answers.append)
    tick(bridge, clock)
    assert (answers[-1].result, answers[-1].reason, answers[-1].final) == ("DENIED", "on the ground", True)
    assert bridge.poll_commands() == []


def test_every_control_answers_with_a_mav_result_and_the_tlog_holds_the_web_commands(rig):
    """Each control gets a final MAV_RESULT (or IN_PROGRESS); the tlog records the web's COMMAND_LONGs
    (system 250) and the ACKs addressed to them, as mavutil reads them."""
    bridge, clock, board, channel, answers, _, tlog = rig
    tick(bridge, clock, stage=Stage(3, "INSPECT"), landed=LandedState.IN_AIR)
    for control in ("call_teacher", "release_teacher", "go_home", "emergency_land"):
        channel.send(parse_command({"command": control}, instruments=INSTRUMENTS), answers.append)
        tick(bridge, clock, stage=Stage(3, "INSPECT"), landed=LandedState.IN_AIR)
    names = {"ACCEPTED", "IN_PROGRESS", "DENIED", "TEMPORARILY_REJECTED", "UNSUPPORTED", "FAILED"}
    assert len(answers) == 4 and all(a.result in names for a in answers)
    assert [a.result for a in answers[2:]] == ["IN_PROGRESS", "IN_PROGRESS"]  # return home, land in flight
    bridge.close()
    log = mavutil.mavlink_connection(str(tlog), dialect="development")
    longs, acks = [], []
    while (m := log.recv_match(type=["COMMAND_LONG", "COMMAND_ACK"])) is not None:
        (longs if m.get_type() == "COMMAND_LONG" else acks).append(m)
    assert [(m.get_srcSystem(), m.command) for m in longs] == [(WEB_SYSTEM, 31011), (WEB_SYSTEM, 31011),
                                                                (WEB_SYSTEM, 20), (WEB_SYSTEM, 21)]
    assert {m.target_system for m in acks} == {WEB_SYSTEM}


def test_unanswered_commands_are_told_so(rig):
    """A command no tick handles (the loop stopped) is answered NO_ANSWER after 3 s."""
    bridge, clock, board, channel, answers, mono, _ = rig
    channel.send(parse_command({"command": "go_home"}, instruments=INSTRUMENTS), answers.append)
    mono[0] = 2.0
    channel.expire()
    assert answers == []
    mono[0] = 3.5
    channel.expire()
    assert answers[0].result == "NO_ANSWER" and channel.in_flight == 0


@pytest.mark.parametrize("body, match", [
    ({"command": "start", "instrument": "spectrum_analyser", "inspect_s": 10},
     "no instrument 'spectrum_analyser'; its instruments: oscilloscope, multimeter, signal_generator"),
    ({"command": "start", "instrument": "oscilloscope", "inspect_s": 0}, r"inspect_s must be .* \[1, 600\]"),
    ({"command": "start", "instrument": "oscilloscope", "inspect_s": True}, "inspect_s"),
    ({"command": "start", "instrument": "oscilloscope", "inspect_s": "20"}, "inspect_s"),
    ({"command": "start", "instrument": "oscilloscope"}, "inspect_s"),
    ({"command": "fly_to_the_moon"}, "expected one of start, call_teacher"),
    ({"command": "go_home", "instrument": "oscilloscope"}, "unexpected key 'instrument'"),
    (["start"], "must be a JSON object"),
])
def test_malformed_or_unknown_commands_are_refused_before_the_bridge(body, match):
    """A command the lab cannot carry out is refused at the boundary, saying what was expected."""
    with pytest.raises(CommandError, match=match):
        parse_command(body, instruments=INSTRUMENTS)
