"""The node registry: every node ID the executive can build, with typed ports and services.

Each node is declared once (`NodeDecl`): kind, ports, the services its factory needs, how many
children it takes, and the factory. Leaves declare themselves as class attributes of
`labdrone.behaviours.Leaf` subclasses and are registered with `NodeRegistry.register_leaf`;
control nodes and decorators are declared in `nodes.py`. The services are handed in by
constructor injection from one `Services` container, so a test builds trees against stubs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from labdrone.behaviours.base import Leaf
from labdrone.behaviours.navdata import NavdataCache
from labdrone.behaviours.ports import PortSpec, PortValues

__all__ = ["KINDS", "Services", "NodeDecl", "NodeRegistry", "Factory", "SERVICE_NAMES"]

KINDS: tuple[str, ...] = ("Action", "Condition", "Control", "Decorator")


@dataclass(frozen=True)
class Services:
    """What node factories may ask for by name. Slots later issues fill default to None.

    Attributes
    ----------
    drone : Drone
        The drone flown (``labdrone.drone.interface.Drone``).
    clock : Clock
        The executive clock (``labdrone.executive.clock``).
    navdata : NavdataCache
        Navdata drained by the runner each tick.
    lab, estimator, autopilot, perception, telemetry, recorder : object or None
        Lab description, EKF, autopilot, perception services, MAVLink bridge, flight recorder.
    mission : object or None
        The mission's shared state (``labdrone.executive.mission.MissionContext``: stage,
        landmarks, perception request, ground commands), read and written by mission leaves.
    """

    drone: Any = None
    clock: Any = None
    navdata: NavdataCache | None = None
    lab: Any = None
    estimator: Any = None
    autopilot: Any = None
    perception: Any = None
    telemetry: Any = None
    recorder: Any = None
    mission: Any = None

    def get(self, name: str) -> Any:
        """The service called ``name``, or None when this run has none."""
        return getattr(self, name)

    def provided(self) -> tuple[str, ...]:
        """Names of the services that are present."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name) is not None)


SERVICE_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Services))

# factory(name, children, ports, services, skip) -> Behaviour; ``skip`` is the status standing
# for BT.CPP's SKIPPED under this node's parent (see conditions.skip_status).
Factory = Callable[[str, list[Behaviour], PortValues, Mapping[str, Any], Status], Behaviour]


@dataclass(frozen=True)
class NodeDecl:
    """One node ID: what the XML may say about it and how it is built.

    Attributes
    ----------
    node_id : str
        The XML tag / ``ID``.
    kind : str
        One of `KINDS`.
    ports : tuple of PortSpec
    services : tuple of str
        Names of `Services` fields the factory receives.
    description : str
    factory : Factory
    min_children, max_children : int
        Allowed number of XML children (-1: no upper bound).
    """

    node_id: str
    kind: str
    ports: tuple[PortSpec, ...]
    services: tuple[str, ...]
    description: str
    factory: Factory
    min_children: int = 0
    max_children: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"NodeDecl {self.node_id!r}: kind must be one of {KINDS}; got {self.kind!r}")
        if not self.node_id.isidentifier():
            raise ValueError(f"NodeDecl: node ID must be an identifier; got {self.node_id!r}")
        unknown = [s for s in self.services if s not in SERVICE_NAMES]
        if unknown:
            raise ValueError(f"NodeDecl {self.node_id!r}: unknown services {unknown}; known: {SERVICE_NAMES}")
        names = [p.name for p in self.ports]
        if len(set(names)) != len(names):
            raise ValueError(f"NodeDecl {self.node_id!r}: duplicate port names in {names}")

    @property
    def port_map(self) -> dict[str, PortSpec]:
        return {p.name: p for p in self.ports}


def _leaf_factory(cls: type[Leaf]) -> Factory:
    services = cls.SERVICES

    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Mapping[str, Any],
              skip: Status) -> Behaviour:
        return cls(name, ports=ports, **{s: svc[s] for s in services})
    return build


class NodeRegistry:
    """Node IDs the builder knows, in registration order."""

    def __init__(self) -> None:
        self._decls: dict[str, NodeDecl] = {}

    def register(self, decl: NodeDecl) -> None:
        """Add ``decl``; raises ValueError if its ID is taken."""
        if decl.node_id in self._decls:
            raise ValueError(f"node ID {decl.node_id!r} is already registered")
        self._decls[decl.node_id] = decl

    def register_leaf(self, cls: type[Leaf]) -> NodeDecl:
        """Declare a `Leaf` subclass from its class attributes and register it."""
        if not (isinstance(cls, type) and issubclass(cls, Leaf)):
            raise TypeError(f"register_leaf expects a Leaf subclass; got {cls!r}")
        if cls.KIND not in ("Action", "Condition"):
            raise ValueError(f"{cls.__name__}.KIND must be Action or Condition; got {cls.KIND!r}")
        decl = NodeDecl(node_id=cls.NODE_ID or cls.__name__, kind=cls.KIND, ports=tuple(cls.PORTS),
                        services=tuple(cls.SERVICES), description=cls.DESCRIPTION or (cls.__doc__ or "").strip(),
                        factory=_leaf_factory(cls))
        self.register(decl)
        return decl

    def get(self, node_id: str) -> NodeDecl | None:
        return self._decls.get(node_id)

    def __contains__(self, node_id: object) -> bool:
        return node_id in self._decls

    def __iter__(self) -> Iterator[NodeDecl]:
        return iter(tuple(self._decls.values()))

    def ids(self) -> tuple[str, ...]:
        return tuple(self._decls)

    @classmethod
    def default(cls) -> "NodeRegistry":
        """BT.CPP's built-in controls, decorators and leaves, plus `labdrone.behaviours.LEAVES`."""
        from labdrone.behaviours import LEAVES

        from .leaves import BUILTIN_LEAVES
        from .nodes import BUILTIN_DECLS

        registry = cls()
        for decl in BUILTIN_DECLS:
            registry.register(decl)
        for leaf in BUILTIN_LEAVES + LEAVES:
            registry.register_leaf(leaf)
        return registry
