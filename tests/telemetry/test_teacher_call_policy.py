"""The default stage policy on the teacher call (MAV_CMD_USER_2): accepted in the mission's air
stages, refused with a reason in a failsafe or without a teacher in the lab (no sockets)."""

from __future__ import annotations

import pytest

from labdrone.telemetry import CommandKind, GroundCommand, LandedState, MavResult, Stage, StagePolicy, VehicleSnapshot

_TREE = ["call_teacher", "release_teacher", "return_home", "land"]


def _snap(stage_id: int, name: str, failsafe: str = "") -> VehicleSnapshot:
    return VehicleSnapshot(t=0.0, estimate=None, stage=Stage(stage_id, name), landed=LandedState.IN_AIR,
                           failsafe=failsafe)


@pytest.mark.parametrize("stage", [(2, "DETECT"), (3, "INSPECT"), (4, "GO_HOME"), (5, "FIND_PAD")])
def test_a_call_in_the_mission_is_in_progress_until_the_stage_shows_it(stage):
    """USER_2 param1 = 1 in an air stage: IN_PROGRESS, the effect is the TEACHER_CALL stage."""
    policy = StagePolicy(tree_kinds=_TREE)
    cmd = GroundCommand(CommandKind.CALL_TEACHER)
    assert policy.verdict(cmd, _snap(*stage)).result is MavResult.IN_PROGRESS
    assert not policy.effect_seen(cmd, _snap(*stage))
    assert policy.effect_seen(cmd, _snap(7, "TEACHER_CALL"))


@pytest.mark.parametrize("stage", [(8, "FAILSAFE"), (9, "EMERGENCY")])
def test_a_call_during_a_failsafe_is_denied_with_the_reason(stage):
    """The failsafe keeps priority: DENIED, and the reason says so."""
    v = StagePolicy(tree_kinds=_TREE).verdict(GroundCommand(CommandKind.CALL_TEACHER), _snap(*stage))
    assert v.result is MavResult.DENIED and "failsafe has priority" in v.reason and stage[1] in v.reason


def test_a_call_during_the_failsafes_return_home_is_denied():
    """The low-battery failsafe flies home through GO_HOME: the snapshot's failsafe names it."""
    v = StagePolicy(tree_kinds=_TREE).verdict(GroundCommand(CommandKind.CALL_TEACHER),
                                              _snap(4, "GO_HOME", failsafe="low_battery"))
    assert v.result is MavResult.DENIED and v.reason.startswith("failsafe low_battery:")


def test_a_call_without_a_teacher_in_the_lab_is_denied():
    """[teacher] present = false: DENIED "no teacher in the lab", whatever the stage."""
    policy = StagePolicy(tree_kinds=_TREE, teacher_present=False)
    v = policy.verdict(GroundCommand(CommandKind.CALL_TEACHER), _snap(3, "INSPECT"))
    assert v.result is MavResult.DENIED and v.reason == "no teacher in the lab"


def test_release_only_during_a_call():
    """USER_2 param1 = 0: IN_PROGRESS during TEACHER_CALL (effect: the stage changes), else DENIED."""
    policy = StagePolicy(tree_kinds=_TREE)
    cmd = GroundCommand(CommandKind.RELEASE_TEACHER)
    assert policy.verdict(cmd, _snap(7, "TEACHER_CALL")).result is MavResult.IN_PROGRESS
    assert policy.verdict(cmd, _snap(3, "INSPECT")).result is MavResult.DENIED
    assert policy.effect_seen(cmd, _snap(3, "INSPECT")) and not policy.effect_seen(cmd, _snap(7, "TEACHER_CALL"))
