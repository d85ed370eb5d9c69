"""Command decoding, retry recognition and the default stage policy (no sockets)."""

from __future__ import annotations

import math
from types import MappingProxyType

import pytest

from labdrone.telemetry import (
    DEFAULT_STAGES,
    CommandKind,
    GroundCommand,
    LandedState,
    MavResult,
    Stage,
    StagePolicy,
    VehicleSnapshot,
)
from labdrone.telemetry.commands import DecodeError, RetryFilter, decode_command


def _decode(cmd, *params, count=3):
    p = tuple(params) + (0.0,) * (7 - len(params))
    return decode_command(cmd, p, stages=DEFAULT_STAGES, instrument_count=count)


def test_decode_maps_each_mav_cmd_to_a_mission_command():
    """Each implemented MAV_CMD decodes to its kind and integer arguments; others return None."""
    assert _decode(300, 2) == (CommandKind.MISSION_START, {"instrument": 2})
    assert _decode(31010, 0) == (CommandKind.INSPECT_INSTRUMENT, {"instrument": 0})
    assert _decode(31011, 1) == (CommandKind.CALL_TEACHER, {})
    assert _decode(31011, 0) == (CommandKind.RELEASE_TEACHER, {})
    assert _decode(20) == (CommandKind.RETURN_HOME, {})
    assert _decode(21) == (CommandKind.LAND, {})
    assert _decode(400, 1) == (CommandKind.ARM, {})
    assert _decode(400, 0) == (CommandKind.DISARM, {})
    assert _decode(400, 0, 21196) == (CommandKind.EMERGENCY_STOP, {})
    assert _decode(185, 1) == (CommandKind.FLIGHT_TERMINATION, {})
    assert _decode(176, 1, 6) == (CommandKind.SET_STAGE, {"stage": 6})
    assert _decode(183, 1, 1500) is None
    assert _decode(262, 5) == (CommandKind.RETURN_HOME, {})
    with pytest.raises(DecodeError) as info:
        _decode(262, 1)
    assert info.value.result is MavResult.FAILED
    assert _decode(300, 7, count=None) == (CommandKind.MISSION_START, {"instrument": 7})


@pytest.mark.parametrize(
    "cmd, params, message",
    [
        (300, (3,), r"integer in \[0, 2\]"),
        (300, (0.5,), "whole number"),
        (300, (math.nan,), "whole number"),
        (31011, (2,), r"\[0, 1\]"),
        (176, (0, 4), "CUSTOM_MODE_ENABLED"),
        (176, (1, 99), "not a stage"),
        (185, (0,), "> 0.5"),
        (400, (3,), r"\[0, 1\]"),
    ],
)
def test_decode_refuses_bad_parameters(cmd, params, message):
    """Out-of-range, fractional or NaN arguments raise DecodeError (answered DENIED)."""
    with pytest.raises(DecodeError, match=message):
        _decode(cmd, *params)


def test_retry_filter_follows_the_confirmation_rule():
    """Same params + higher confirmation within the window: retry; confirmation 0 or expired: new."""
    f = RetryFilter(window_s=5.0)
    key = RetryFilter.key((255, 190), 21, (0.0,) * 7, False)
    assert f.original(key, 0, 10.0) is None
    f.remember(key, 0, 10.0, 1, MavResult.IN_PROGRESS)
    assert f.original(key, 1, 11.0).ack is MavResult.IN_PROGRESS
    f.remember(key, 1, 11.0, 1, MavResult.IN_PROGRESS)
    assert f.original(key, 1, 11.5) is None  # not higher than the last seen confirmation
    f.update_ack(1, MavResult.ACCEPTED)
    assert f.original(key, 2, 12.0).ack is MavResult.ACCEPTED
    assert f.original(key, 0, 12.0) is None  # a fresh request
    assert f.original(key, 3, 16.0) is None  # expired (remembered at 10 s)
    other = RetryFilter.key((255, 191), 21, (0.0,) * 7, False)
    assert other != key
    nan_key = RetryFilter.key((255, 190), 21, (math.nan,) * 7, True)
    f.remember(nan_key, None, 20.0, 2, MavResult.ACCEPTED)
    assert f.original(RetryFilter.key((255, 190), 21, (math.nan,) * 7, True), None, 20.5) is not None


def _snap(stage, landed=LandedState.IN_AIR, **kw):
    return VehicleSnapshot(t=0.0, estimate=None, stage=Stage(*stage), landed=landed, **kw)


def _cmd(kind, **params):
    return GroundCommand(kind, MappingProxyType(params))


def test_stage_policy_verdicts():
    """The default policy's table: safety always, nothing before the first snapshot, stage-dependent rest."""
    p = StagePolicy()
    idle = _snap((0, "IDLE"), LandedState.ON_GROUND)
    inspect = _snap((3, "INSPECT"))
    failsafe = _snap((8, "FAILSAFE"))
    v = lambda kind, snap, **kw: p.verdict(_cmd(kind, **kw), snap).result  # noqa: E731
    assert v(CommandKind.EMERGENCY_STOP, None) is MavResult.IN_PROGRESS  # ACCEPTED once motors are off
    assert v(CommandKind.FLIGHT_TERMINATION, inspect) is MavResult.IN_PROGRESS
    assert not p.effect_seen(_cmd(CommandKind.EMERGENCY_STOP), inspect)
    assert p.effect_seen(_cmd(CommandKind.EMERGENCY_STOP), idle)
    assert v(CommandKind.CALL_TEACHER, inspect) is MavResult.UNSUPPORTED  # no behaviour implements it
    assert StagePolicy(tree_kinds=["call_teacher"]).verdict(_cmd(CommandKind.CALL_TEACHER), inspect).result \
        is MavResult.IN_PROGRESS
    assert v(CommandKind.LAND, None) is MavResult.TEMPORARILY_REJECTED
    assert v(CommandKind.MISSION_START, idle, instrument=0) is MavResult.IN_PROGRESS
    low = _snap((0, "IDLE"), LandedState.ON_GROUND, battery=0.1, battery_low=True)
    assert v(CommandKind.MISSION_START, low, instrument=0) is MavResult.DENIED
    assert v(CommandKind.MISSION_START, inspect, instrument=0) is MavResult.TEMPORARILY_REJECTED
    assert v(CommandKind.RETURN_HOME, idle) is MavResult.DENIED
    assert v(CommandKind.RETURN_HOME, _snap((4, "GO_HOME"))) is MavResult.ACCEPTED
    assert v(CommandKind.LAND, failsafe) is MavResult.IN_PROGRESS  # landing now beats the failsafe return
    teacher = StagePolicy(tree_kinds=["call_teacher"])
    assert teacher.verdict(_cmd(CommandKind.CALL_TEACHER), failsafe).result is MavResult.DENIED
    assert teacher.verdict(_cmd(CommandKind.CALL_TEACHER), _snap((1, "INITIALISE"))).result \
        is MavResult.TEMPORARILY_REJECTED
    assert v(CommandKind.SET_STAGE, inspect, stage=3) is MavResult.ACCEPTED
    assert v(CommandKind.SET_STAGE, inspect, stage=4) is MavResult.IN_PROGRESS
    # Effects read from the snapshot only:
    assert p.effect_seen(_cmd(CommandKind.RETURN_HOME), _snap((5, "FIND_PAD")))
    assert not p.effect_seen(_cmd(CommandKind.RETURN_HOME), inspect)
    started_other = _snap((1, "INITIALISE"), instrument=2)
    assert not p.effect_seen(_cmd(CommandKind.MISSION_START, instrument=1), started_other)
