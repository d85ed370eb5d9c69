"""The teacher-call conditions read the root blackboard and the stage; the levelled face frame."""

import math

import numpy as np
import pytest
from py_trees.common import Status

from labdrone.behaviours.teacher import (InterventionRequested, StudentNeedsHelp, TeacherCallAllowed,
                                         level_face_frame)
from labdrone.bt import Blackboard, Literal, PortValues, check_port_value
from labdrone.geometry import euler_to_matrix, make_transform


def _leaf(cls, bb: Blackboard, mission=None, **values: str):
    specs = {p.name: p for p in cls.PORTS}
    bindings = {p.name: Literal(check_port_value(p, p.default)) for p in cls.PORTS if p.has_default}
    bindings.update({k: Literal(check_port_value(specs[k], v)) for k, v in values.items()})
    return cls("c", ports=PortValues(specs, bindings, bb), mission=mission)


def test_intervention_requested_stays_unless_consumed():
    """A policy request is reported each tick; with consume once."""
    bb = Blackboard()
    keep = _leaf(InterventionRequested, bb, kind="call_teacher")
    assert keep.update() == Status.FAILURE
    bb.set("intervention_call_teacher", 33.5)
    assert [keep.update() for _ in range(2)] == [Status.SUCCESS] * 2
    assert keep.feedback_message == "call_teacher asked at 33.50 s"
    once = _leaf(InterventionRequested, bb, kind="hint", consume="true")
    bb.set("intervention_hint", 18.5)
    assert once.update() == Status.SUCCESS and once.update() == Status.FAILURE
    bb.set("intervention_call_teacher", "true")  # `labdrone run --set intervention_call_teacher=true`
    assert keep.update() == Status.SUCCESS and keep.feedback_message == "call_teacher asked ('true')"


def test_student_needs_help_reads_the_policys_flag():
    """FAILURE before the policy wrote anything and while it says no; SUCCESS while it says yes."""
    bb = Blackboard()
    leaf = _leaf(StudentNeedsHelp, bb)
    assert leaf.update() == Status.FAILURE
    bb.set("student_needs_help", True)
    assert leaf.update() == Status.SUCCESS
    bb.set("student_needs_help", False)
    assert leaf.update() == Status.FAILURE


class _Stage:
    def __init__(self, stage):
        self.stage = stage


@pytest.mark.parametrize("stage, ok", [("INITIALISE", False), ("DETECT", True), ("INSPECT", True),
                                       ("GO_HOME", True), ("FIND_PAD", True), ("LAND", False),
                                       ("TEACHER_CALL", True), ("FAILSAFE", False), ("IDLE", False)])
def test_a_call_waits_for_a_stage_it_may_pre_empt(stage, ok):
    """Not during take-off and localisation, not during the landing or a failsafe."""
    leaf = _leaf(TeacherCallAllowed, Blackboard(), mission=_Stage(stage))
    assert leaf.update() == (Status.SUCCESS if ok else Status.FAILURE)


def test_level_face_frame_keeps_origin_and_heading():
    """A head pitched 18 deg down and rolled 5 deg, turned 30 deg: the levelled frame has the same
    origin, its z horizontal along the head's heading, y straight down, and is a rotation."""
    # head frame axes in the world for a face looking along -x (into-head z = +x) ...
    base = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    tilt = euler_to_matrix(math.radians(5.0), math.radians(18.0), math.radians(30.0))
    h2w = make_transform(tilt @ base, np.array([2.5, -2.7, 1.27]))
    lv = level_face_frame(h2w)
    r = lv[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(lv[:3, 3], h2w[:3, 3])
    np.testing.assert_allclose(r[:, 1], [0.0, 0.0, -1.0], atol=1e-12)
    assert r[2, 2] == pytest.approx(0.0, abs=1e-12)
    z = h2w[:3, 2]
    assert math.atan2(r[1, 2], r[0, 2]) == pytest.approx(math.atan2(z[1], z[0]))
    with pytest.raises(ValueError, match="no heading"):
        level_face_frame(np.eye(4))  # z straight up: a head looking at the ceiling
