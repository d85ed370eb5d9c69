"""CommandRequested reads ground requests from the root blackboard; ``consume`` takes them off."""

from py_trees.common import Status

from labdrone.behaviours.failsafe import CommandRequested
from labdrone.bt import Blackboard, Literal, PortValues, check_port_value


def _leaf(bb: Blackboard, **values: str) -> CommandRequested:
    specs = {p.name: p for p in CommandRequested.PORTS}
    bindings = {p.name: Literal(check_port_value(p, p.default)) for p in CommandRequested.PORTS if p.has_default}
    bindings.update({k: Literal(check_port_value(specs[k], v)) for k, v in values.items()})
    return CommandRequested("c", ports=PortValues(specs, bindings, bb), mission=None)


def test_request_stays_unless_consumed():
    """Without consume a request is reported on every tick; with consume once, then it is gone
    until the ground sends another."""
    bb = Blackboard()
    keep = _leaf(bb, kind="land")
    assert keep.update() == Status.FAILURE and keep.feedback_message == "no land request"
    bb.set("ground_land", 3.25)
    assert [keep.update() for _ in range(3)] == [Status.SUCCESS] * 3
    assert keep.feedback_message == "land requested at 3.25 s"
    once = _leaf(bb, kind="mission_start", consume="true")
    bb.set("ground_mission_start", 7.0)
    assert once.update() == Status.SUCCESS
    assert once.update() == Status.FAILURE and not bb.contains("ground_mission_start")
    bb.set("ground_mission_start", 9.0)
    assert once.update() == Status.SUCCESS
