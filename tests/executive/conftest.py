"""Fixtures of the executive tests: a scripted leaf, XML builders, stub services."""

from __future__ import annotations

import pytest
from py_trees.common import Status

from labdrone.behaviours.navdata import NavdataCache
from labdrone.behaviours.registry import MissionServices, drone_registry
from labdrone.bt.base import Leaf
from labdrone.bt.builder import BuiltTree, build_tree
from labdrone.bt.ports import PortSpec, PortValues
from labdrone.bt.registry import NodeRegistry
from labdrone.bt.xmldoc import load_document
from labdrone.drone.stub import StubDrone
from labdrone.executive.clock import SimClock

_CODES = {"S": Status.SUCCESS, "F": Status.FAILURE, "R": Status.RUNNING}


class Scripted(Leaf):
    """Test leaf: returns the statuses spelled by ``plan`` ("RRS": RUNNING, RUNNING, SUCCESS), one
    per tick of the current run, repeating the last; counts its ticks, starts and halts."""

    NODE_ID = "Scripted"
    PORTS = (PortSpec("plan", "str", description="status letters S/F/R, one per tick"),)

    def __init__(self, name: str, *, ports: PortValues):
        super().__init__(name, ports=ports)
        self.plan = ports.get("plan")
        self.ticks = 0
        self.starts = 0
        self.halts = 0
        self.step = 0

    def initialise(self) -> None:
        self.starts += 1
        self.step = 0

    def update(self) -> Status:
        self.ticks += 1
        letter = self.plan[min(self.step, len(self.plan) - 1)]
        self.step += 1
        return _CODES[letter]

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.halts += 1


@pytest.fixture
def registry() -> NodeRegistry:
    reg = drone_registry()
    reg.register_leaf(Scripted)
    return reg


@pytest.fixture
def services() -> MissionServices:
    return MissionServices(drone=StubDrone(), clock=SimClock(), navdata=NavdataCache())


@pytest.fixture
def build(tmp_path, registry, services):
    """build(body, **kw) -> BuiltTree from a <BehaviorTree ID="T"> body (or a whole document)."""
    counter = [0]

    def _build(body: str, *, tree_id: str | None = None, stub_unknown: bool = False,
               services_: MissionServices | None = None) -> BuiltTree:
        text = body if body.lstrip().startswith("<root") else (
            f'<root BTCPP_format="4">\n<BehaviorTree ID="T">\n{body}\n</BehaviorTree>\n</root>\n')
        counter[0] += 1
        path = tmp_path / f"tree{counter[0]}.xml"
        path.write_text(text)
        return build_tree(load_document(path), registry=registry, services=services_ or services,
                          tree_id=tree_id, stub_unknown=stub_unknown)
    return _build


def find(tree: BuiltTree, name: str):
    """The node called ``name`` (exactly one)."""
    hits = [n for n in tree.root.iterate() if n.name == name]
    assert len(hits) == 1, f"{len(hits)} nodes named {name!r}"
    return hits[0]


def tick(tree: BuiltTree, n: int = 1, *, clock: SimClock | None = None, dt: float = 0.1) -> Status:
    """Tick ``n`` times (advancing ``clock`` by ``dt`` before each tick); the root's status."""
    for _ in range(n):
        if clock is not None:
            clock.advance_to(clock.now() + dt)
        tree.root.tick_once()
    return tree.root.status


@pytest.fixture
def helpers():
    class H:
        pass
    H.find = staticmethod(find)
    H.tick = staticmethod(tick)
    return H
