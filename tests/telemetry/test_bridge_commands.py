"""Loopback: every ground command gets the right COMMAND_ACK and reaches the mission only via poll_commands."""

from __future__ import annotations

import pytest

from labdrone.telemetry import CommandKind, LandedState, MavResult, Stage, Verdict

pytestmark = pytest.mark.network

ACCEPTED, TEMP, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS = 0, 1, 2, 3, 4, 5


def results(acks):
    return [(a.result, a.progress) if a.result in (ACCEPTED, IN_PROGRESS) else a.result for a in acks]


def test_mission_start_in_progress_then_accepted_when_the_tree_acts(harness):
    """MISSION_START 1 on the pad: IN_PROGRESS, queued once; final ACCEPTED when the stage leaves IDLE."""
    h = harness(instrument_count=3)
    h.tick()
    assert results(h.command(300, 1)) == [(IN_PROGRESS, 0)]
    cmds = h.bridge.poll_commands()
    assert [(c.kind, dict(c.params), c.source) for c in cmds] == [(CommandKind.MISSION_START, {"instrument": 1}, (255, 190))]
    # The executive wrote it into the blackboard; the tree took off for instrument 1:
    h.fly(Stage(1, "INITIALISE"))
    h.instrument = 1
    start = len(h.received)
    h.tick()
    final = [m for _, m in h.received[start:] if m.get_type() == "COMMAND_ACK"]
    assert results(final) == [(ACCEPTED, 0)]
    assert h.bridge.poll_commands() == []


def test_retry_with_higher_confirmation_is_not_acted_on_twice(harness):
    """A resend with confirmation 1, 2 gets the original's ACK state and is never queued again."""
    h = harness()
    h.tick()
    assert results(h.command(300, 0)) == [(IN_PROGRESS, 0)]
    assert results(h.command(300, 0, confirmation=1)) == [(IN_PROGRESS, 0)]
    assert len(h.bridge.poll_commands()) == 1
    h.fly(Stage(1, "INITIALISE"))
    h.instrument = 0
    h.tick()
    assert results(h.command(300, 0, confirmation=2)) == [(ACCEPTED, 0)]  # the final result, again
    assert h.bridge.poll_commands() == []
    # A fresh command (confirmation 0) is a new request: now the mission is running.
    assert results(h.command(300, 0)) == [TEMP]


def test_command_int_duplicates_are_recognised(harness):
    """COMMAND_INT has no confirmation: an identical one inside the window is a retry."""
    h = harness()
    h.fly(Stage(3, "INSPECT"))
    h.tick()
    for _ in range(2):
        before = h.rx_count()
        h.gcs.mav.command_int_send(1, 1, 0, 21, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        h.wait_delivered(before)
        assert results(h.acks_after_tick(21)) == [(IN_PROGRESS, 0)]
    assert [c.kind for c in h.bridge.poll_commands()] == [CommandKind.LAND]


def test_land_and_return_home_acks_depend_on_the_flight_state(harness):
    """NAV_LAND on the ground DENIED; in the air IN_PROGRESS -> ACCEPTED; RTL ignored by the tree -> FAILED."""
    h = harness(command_timeout_s=2.0)
    h.tick()
    assert results(h.command(21)) == [DENIED]
    assert any("land denied: on the ground" in t for t in h.texts())
    h.fly(Stage(3, "INSPECT"))
    h.tick()
    assert results(h.command(21)) == [(IN_PROGRESS, 0)]
    h.landed = LandedState.LANDING
    assert results(h.acks_after_tick(21)) == [(ACCEPTED, 0)]
    h.landed = LandedState.IN_AIR
    assert results(h.command(20)) == [(IN_PROGRESS, 0)]
    h.tick(int(2.0 * 30) - 2)  # the tree never switches to GO_HOME
    assert results([m for m in h.of_type("COMMAND_ACK") if m.command == 20]) == [(IN_PROGRESS, 0)]
    h.tick(3)
    assert results([m for m in h.of_type("COMMAND_ACK") if m.command == 20]) == [(IN_PROGRESS, 0), FAILED]
    assert "return_home not carried out (timeout)" in h.texts()
    assert [c.kind for c in h.bridge.poll_commands()] == [CommandKind.LAND, CommandKind.RETURN_HOME]


def test_arm_disarm_force_and_flight_termination(harness):
    """Disarm in flight DENIED; with 21196 an emergency stop and DO_FLIGHTTERMINATION: IN_PROGRESS when
    queued (for the tree and the kill path), ACCEPTED only once a snapshot shows the motors off."""
    h = harness()
    h.tick()
    assert results(h.command(400, 1)) == [(ACCEPTED, 0)]
    h.fly(Stage(2, "DETECT"))
    h.tick()
    assert results(h.command(400, 1)) == [DENIED]
    assert results(h.command(400, 0)) == [DENIED]
    assert results(h.command(400, 0, 21196)) == [(IN_PROGRESS, 0)]
    assert results(h.command(185, 1)) == [(IN_PROGRESS, 0)]
    assert results(h.command(185, 0)) == [DENIED]
    assert [c.kind for c in h.bridge.take_kill_requests()] == [CommandKind.EMERGENCY_STOP,
                                                                CommandKind.FLIGHT_TERMINATION]
    assert h.bridge.take_kill_requests() == []  # each once
    h.tick(3)  # motors still on: no final ACK yet
    assert [m.result for m in h.of_type("COMMAND_ACK") if m.command in (400, 185)][-2:] == [IN_PROGRESS, DENIED]
    h.armed, h.landed = False, LandedState.ON_GROUND  # navdata: motors off
    start = len(h.received)
    h.tick()
    final = sorted((m.command, m.result) for _, m in h.received[start:] if m.get_type() == "COMMAND_ACK")
    assert final == [(185, ACCEPTED), (400, ACCEPTED)]
    assert any("emergency_stop: cutting the motors" in t for t in h.texts())
    kinds = [c.kind for c in h.bridge.poll_commands()]
    assert kinds == [CommandKind.ARM, CommandKind.EMERGENCY_STOP, CommandKind.FLIGHT_TERMINATION]


def test_emergency_stop_not_confirmed_fails_after_the_timeout(harness):
    """A kill whose effect never shows (motors still on) ends in FAILED after CMD_TIMEOUT, never ACCEPTED."""
    h = harness(command_timeout_s=1.0)
    h.fly(Stage(3, "INSPECT"))
    h.tick()
    assert results(h.command(400, 0, 21196)) == [(IN_PROGRESS, 0)]
    h.tick(int(1.0 * 30) + 2)
    assert [m.result for m in h.of_type("COMMAND_ACK") if m.command == 400] == [IN_PROGRESS, FAILED]


def test_set_mode_user_commands_and_unknown_ids(harness):
    """DO_SET_MODE to a stage, USER_1 instrument bounds, USER_2 call/release, unknown -> UNSUPPORTED."""
    h = harness(instrument_count=3)
    h.fly(Stage(2, "DETECT"))
    h.tick()
    assert results(h.command(176, 1, 4)) == [(IN_PROGRESS, 0)]  # GO_HOME
    h.stage = Stage(4, "GO_HOME")
    assert results(h.acks_after_tick(176)) == [(ACCEPTED, 0)]
    assert results(h.command(176, 1, 42)) == [DENIED]  # not a stage
    before = h.rx_count()
    h.gcs.mav.set_mode_send(1, 1, 6)  # the deprecated SET_MODE message: LAND
    h.wait_delivered(before)
    assert results(h.acks_after_tick(11)) == [(IN_PROGRESS, 0)]
    assert results(h.command(176, 0, 4)) == [DENIED]  # custom-mode flag missing
    assert results(h.command(31010, 5)) == [DENIED]  # 3 instruments: 0..2
    assert results(h.command(31010, 1.5)) == [DENIED]
    h.stage = Stage(2, "DETECT")
    h.tick()
    assert results(h.command(31010, 2)) == [(IN_PROGRESS, 0)]
    # No behaviour implements the teacher call: UNSUPPORTED, never queued.
    assert results(h.command(31011, 0)) == [UNSUPPORTED]
    assert results(h.command(31011, 1)) == [UNSUPPORTED]
    assert any("call_teacher not supported: no behaviour handles call_teacher" in t for t in h.texts())
    assert results(h.command(183, 1, 1500)) == [UNSUPPORTED]  # DO_SET_SERVO
    cmds = h.bridge.poll_commands()
    assert [(c.kind, dict(c.params)) for c in cmds] == [
        (CommandKind.SET_STAGE, {"stage": 4}),
        (CommandKind.SET_STAGE, {"stage": 6}),
        (CommandKind.INSPECT_INSTRUMENT, {"instrument": 2}),
    ]
    assert [c.id for c in cmds] == sorted(c.id for c in cmds)


def test_commands_for_another_system_are_ignored(harness):
    """A COMMAND_LONG addressed to system 2 gets no ACK and no effect."""
    h = harness()
    h.tick()
    assert h.command(300, 0, target=2) == []
    assert h.bridge.poll_commands() == []


def test_a_custom_policy_decides_acceptance(harness):
    """The executive's policy object is what says ACCEPTED or TEMPORARILY_REJECTED."""

    class OnlyLand:
        def verdict(self, command, snapshot):
            if command.kind is CommandKind.LAND:
                return Verdict(MavResult.ACCEPTED)
            return Verdict(MavResult.TEMPORARILY_REJECTED, "busy")

        def effect_seen(self, command, snapshot):
            return True

    h = harness(policy=OnlyLand())
    h.tick()
    assert results(h.command(21)) == [(ACCEPTED, 0)]
    assert results(h.command(20)) == [TEMP]
    assert [c.kind for c in h.bridge.poll_commands()] == [CommandKind.LAND]


def test_standard_modes_return_and_land(harness):
    """DO_SET_STANDARD_MODE 5 (safe recovery) -> return_home, 7 -> land; others FAILED (standard-modes rule)."""
    h = harness()
    h.fly(Stage(3, "INSPECT"))
    h.tick()
    assert results(h.command(262, 5)) == [(IN_PROGRESS, 0)]
    assert results(h.command(262, 7)) == [(IN_PROGRESS, 0)]
    assert results(h.command(262, 6)) == [FAILED]  # MISSION: not a stage of ours
    assert [c.kind for c in h.bridge.poll_commands()] == [CommandKind.RETURN_HOME, CommandKind.LAND]


def test_teacher_call_and_returns_follow_the_kinds_the_tree_reads(harness):
    """Once told the loaded tree's command kinds: a tree reading call_teacher gets USER_2 IN_PROGRESS;
    a land the tree does not read is UNSUPPORTED (it would never be carried out)."""
    h = harness()
    h.fly(Stage(2, "DETECT"))
    h.tick()
    h.bridge.set_tree_commands(["call_teacher", "return_home", "emergency_stop"])
    assert results(h.command(31011, 1)) == [(IN_PROGRESS, 0)]
    assert results(h.command(21)) == [UNSUPPORTED]
    assert any("the loaded tree does not handle land" in t for t in h.texts())
    assert results(h.command(20)) == [(IN_PROGRESS, 0)]
    assert [c.kind for c in h.bridge.poll_commands()] == [CommandKind.CALL_TEACHER, CommandKind.RETURN_HOME]
    with pytest.raises(ValueError, match="'hover' is no command kind"):
        h.bridge.set_tree_commands(["hover"])
