"""Errors while ticking never leave the tick as exceptions: port errors of every control node and
decorator, and any exception of a leaf, become FAILURE with the reason, so a Fallback failsafe in
the tree runs (docs/bt_mapping.md, "Errors while ticking")."""

import numpy as np
import pytest
from py_trees.common import Status

from labdrone.behaviours.registry import MissionServices, drone_registry
from labdrone.bt.base import Leaf
from labdrone.bt.registry import NodeRegistry
from labdrone.drone.stub import StubDrone
from labdrone.executive.clock import SimClock
from labdrone.executive.runner import Runner

S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING

# Every control node / decorator reading a port while it ticks, with that port bound to an entry
# the tree never writes. Each sits under a Fallback whose second child is the "failsafe".
UNWRITTEN = {
    "Timeout": '<Timeout msec="{t}"><Scripted name="child" plan="R"/></Timeout>',
    "Delay": '<Delay delay_msec="{t}"><Scripted name="child" plan="S"/></Delay>',
    "Repeat": '<Repeat num_cycles="{n}"><Scripted name="child" plan="S"/></Repeat>',
    "RetryUntilSuccessful": '<RetryUntilSuccessful num_attempts="{n}"><Scripted name="child" plan="F"/>'
                            '</RetryUntilSuccessful>',
    "RunOnce": '<Sequence><RunOnce then_skip="{b}"><Scripted name="child" plan="S"/></RunOnce>'
               '<AlwaysFailure/></Sequence>',
    "Parallel": '<Parallel success_count="{n}"><Scripted name="child" plan="R"/><AlwaysSuccess/></Parallel>',
    "ParallelAll": '<ParallelAll max_failures="{n}"><Scripted name="child" plan="R"/></ParallelAll>',
    "Switch2": '<Switch2 variable="a" case_1="{c}" case_2="b"><Scripted name="child" plan="R"/>'
               '<AlwaysSuccess/><AlwaysSuccess/></Switch2>',
}


@pytest.mark.parametrize("node_id", sorted(UNWRITTEN))
def test_unwritten_port_makes_control_or_decorator_fail_and_fallback_recovers(node_id, build, helpers):
    """A never-written entry read by the node: FAILURE with 'port error' feedback, the Fallback's
    failsafe child runs, no exception leaves the tick."""
    body = UNWRITTEN[node_id]
    t = build(f'<Fallback>{body}<Scripted name="failsafe" plan="S"/></Fallback>')
    status = helpers.tick(t, 1)
    if node_id == "RunOnce":  # the port is read on its second run, after the first completed
        status = helpers.tick(t, 1)
    assert status == S
    assert helpers.find(t, "failsafe").ticks >= 1
    node = next(n for n in t.root.iterate() if type(n).__name__ in (
        node_id.rstrip("23456") if node_id.startswith("Switch") else node_id,
        {"RetryUntilSuccessful": "Retry", "Parallel": "ParallelCounts"}.get(node_id, node_id)))
    assert node.status == F and node.feedback_message.startswith("port error:")
    assert "has not been written" in node.feedback_message


def test_the_reviewed_timeout_case_no_longer_raises(build, helpers):
    """<Fallback><Timeout msec="{t}">...</Timeout><AlwaysSuccess/></Fallback> with t never written:
    SUCCESS through the AlwaysSuccess (it used to end the run with an exception)."""
    t = build('<Fallback><Timeout msec="{t}"><AlwaysSuccess/></Timeout><AlwaysSuccess/></Fallback>')
    assert helpers.tick(t) == S


def test_port_error_halts_the_running_child(build, helpers, services):
    """Switch whose case entry disappears while a child runs: FAILURE and the running child halted."""
    t = build('<Switch2 variable="{v}" case_1="{c}" case_2="b"><Scripted name="x" plan="R"/>'
              '<AlwaysSuccess/><AlwaysSuccess/></Switch2>')
    t.blackboard.set("v", "a")
    t.blackboard.set("c", "a")
    assert helpers.tick(t) == R
    t.blackboard.unset("c")
    assert helpers.tick(t) == F and helpers.find(t, "x").halts == 1


def test_every_registered_ported_control_and_decorator_is_guarded():
    """Every Control/Decorator declared with ports is built from a class that fails on port errors
    (so a new node cannot forget the rule)."""
    reg = drone_registry()
    services = MissionServices(clock=SimClock())
    from labdrone.bt.ports import PortValues

    for decl in reg:
        if decl.kind not in ("Control", "Decorator") or not decl.ports:
            continue
        if decl.node_id == "Precondition":  # its ports are a script and a status, read when built
            continue
        n = max(decl.min_children, 1)
        from labdrone.bt.leaves import AlwaysSuccess

        children = [AlwaysSuccess(f"c{i}", ports=PortValues({}, {}, None)) for i in range(n)]
        from labdrone.bt.blackboard import Blackboard
        from labdrone.bt.ports import parse_binding

        bindings = {p.name: parse_binding(p, p.default if p.has_default else "1") for p in decl.ports}
        node = decl.factory(decl.node_id, children, PortValues(decl.port_map, bindings, Blackboard()),
                            {s: services.get(s) for s in decl.services})
        assert getattr(type(node), "fails_on_port_error", False), decl.node_id


class Exploding(Leaf):
    """Test leaf raising a chosen exception from update()."""

    NODE_ID = "Exploding"

    def update(self) -> Status:
        np.linalg.inv(np.zeros((2, 2)))  # LinAlgError: singular matrix
        return S  # pragma: no cover


class ExplodingStart(Leaf):
    """Test leaf raising KeyError from initialise()."""

    NODE_ID = "ExplodingStart"

    def initialise(self) -> None:
        raise KeyError("no such landmark")

    def update(self) -> Status:  # pragma: no cover
        return S


@pytest.fixture
def exploding_registry(registry):
    registry.register_leaf(Exploding)
    registry.register_leaf(ExplodingStart)
    return registry


def test_leaf_exception_becomes_failure_and_the_failsafe_runs(tmp_path, exploding_registry):
    """A LinAlgError in update and a KeyError in initialise: each leaf FAILURE with the exception as
    feedback, counted; the Fallback's failsafe branch runs and the run ends in SUCCESS, with the
    count in the RunResult and the flight record."""
    from labdrone.behaviours.navdata import NavdataCache
    from labdrone.bt.builder import build_tree
    from labdrone.bt.xmldoc import load_document
    from labdrone.executive.record import FlightRecord

    path = tmp_path / "t.xml"
    path.write_text('<root BTCPP_format="4"><BehaviorTree ID="T"><Fallback>'
                    '<Sequence><ExplodingStart/></Sequence><Exploding/>'
                    '<Scripted name="failsafe" plan="S"/></Fallback></BehaviorTree></root>')
    services = MissionServices(drone=StubDrone(), clock=SimClock(), navdata=NavdataCache())
    tree = build_tree(load_document(path), registry=exploding_registry, services=services)
    record = FlightRecord(tree.root)
    result = Runner(tree.root, services=services, record=record, max_time=1.0).run()
    assert result.reason == "success" and result.leaf_exceptions == 2
    boom = next(n for n in tree.root.iterate() if n.name == "Exploding")
    assert boom.exceptions == 1 and boom.last_exception.startswith("LinAlgError")
    changes = [x for x in record.lines if x.get("node") == "Exploding" and x.get("new") == "FAILURE"]
    assert changes and changes[0]["feedback"].startswith("exception: LinAlgError")
    event = next(x for x in record.lines if x.get("event") == "leaf_exceptions")
    assert {e["node"] for e in event["leaves"]} == {"Exploding", "ExplodingStart"}


def test_exception_escaping_the_root_still_lands(tmp_path, registry):
    """An exception outside any leaf (a hook) ends the run with reason 'exception' and the failsafe
    landing of an airborne drone."""
    from labdrone.behaviours.navdata import NavdataCache
    from labdrone.bt.builder import build_tree
    from labdrone.bt.xmldoc import load_document

    path = tmp_path / "t.xml"
    path.write_text('<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence><TakeOff/>'
                    '<Scripted name="hold" plan="R"/></Sequence></BehaviorTree></root>')
    drone = StubDrone(takeoff_duration=0.5)
    services = MissionServices(drone=drone, clock=SimClock(), navdata=NavdataCache())
    tree = build_tree(load_document(path), registry=registry, services=services)

    def hook(t):
        if t > 1.0:
            raise RuntimeError("estimator diverged")

    result = Runner(tree.root, services=services, before_tick=[hook], max_time=5.0).run()
    assert result.reason.startswith("exception: RuntimeError") and result.landed_by_failsafe
    assert drone.calls("land")
