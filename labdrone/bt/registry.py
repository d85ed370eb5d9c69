"""The node registry: every node ID the builder can make, with typed ports and services.

Each node is declared once (`NodeDecl`): kind, ports, the services its factory needs, how many
children it takes, and the factory. Leaves declare themselves as class attributes of
`labdrone.bt.base.Leaf` subclasses and are registered with `NodeRegistry.register_leaf`;
BT.CPP's control nodes and decorators are declared in `nodes.py`, its leaves in `leaves.py`
(`NodeRegistry.builtin`). Services are handed to factories by constructor injection from one
container (`Services`, or any object with its ``get``/``provided`` methods), so a test builds
trees against stubs. A registry may name the services its nodes may ask for
(``service_names``): a declaration asking for another one is refused when it is registered.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Protocol

from py_trees.behaviour import Behaviour

from .base import Leaf
from .ports import PortSpec, PortValues

__all__ = ["KINDS", "Services", "ServiceProvider", "NodeDecl", "NodeRegistry", "Factory"]

KINDS: tuple[str, ...] = ("Action", "Condition", "Control", "Decorator")


class ServiceProvider(Protocol):
    """What the builder reads services from: ``get(name)`` (None when absent), ``provided()``."""

    def get(self, name: str) -> Any:
        ...

    def provided(self) -> tuple[str, ...]:
        ...


class Services:
    """An immutable set of named services: ``Services(clock=clock, drone=drone)``.

    ``services.clock`` and ``services.get("clock")`` give the service; ``get`` gives None for a
    name that was not provided, attribute access raises AttributeError naming what was.
    """

    __slots__ = ("_named",)

    def __init__(self, **named: Any) -> None:
        object.__setattr__(self, "_named", MappingProxyType(dict(named)))

    def get(self, name: str) -> Any:
        """The service called ``name``, or None when this run has none."""
        return self._named.get(name)

    def provided(self) -> tuple[str, ...]:
        """Names of the services that are present (not None)."""
        return tuple(k for k, v in self._named.items() if v is not None)

    def __getattr__(self, name: str) -> Any:
        named = object.__getattribute__(self, "_named")
        if name in named:
            return named[name]
        raise AttributeError(f"Services has no service {name!r}; provided: {tuple(named)}")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Services is immutable")

    def __repr__(self) -> str:
        return f"Services({', '.join(self.provided())})"


# factory(name, children, ports, services) -> Behaviour
Factory = Callable[[str, list[Behaviour], PortValues, Mapping[str, Any]], Behaviour]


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
        if not all(isinstance(s, str) and s.isidentifier() for s in self.services):
            raise ValueError(f"NodeDecl {self.node_id!r}: service names must be identifiers; got {self.services}")
        names = [p.name for p in self.ports]
        if len(set(names)) != len(names):
            raise ValueError(f"NodeDecl {self.node_id!r}: duplicate port names in {names}")

    @property
    def port_map(self) -> dict[str, PortSpec]:
        return {p.name: p for p in self.ports}


def _leaf_factory(cls: type[Leaf]) -> Factory:
    services = cls.SERVICES

    def build(name: str, children: list[Behaviour], ports: PortValues, svc: Mapping[str, Any]) -> Behaviour:
        return cls(name, ports=ports, **{s: svc[s] for s in services})
    return build


class NodeRegistry:
    """Node IDs the builder knows, in registration order."""

    def __init__(self, *, service_names: Iterable[str] | None = None) -> None:
        self._decls: dict[str, NodeDecl] = {}
        self.service_names: tuple[str, ...] | None = None if service_names is None else tuple(service_names)

    def register(self, decl: NodeDecl) -> None:
        """Add ``decl``; raises ValueError if its ID is taken or it asks for an unknown service."""
        if decl.node_id in self._decls:
            raise ValueError(f"node ID {decl.node_id!r} is already registered")
        if self.service_names is not None:
            unknown = [s for s in decl.services if s not in self.service_names]
            if unknown:
                raise ValueError(f"NodeDecl {decl.node_id!r}: unknown services {unknown}; "
                                 f"known: {self.service_names}")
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
    def builtin(cls, *, service_names: Iterable[str] | None = None) -> "NodeRegistry":
        """A registry holding BT.CPP's built-in controls, decorators and leaves."""
        from .leaves import BUILTIN_LEAVES
        from .nodes import BUILTIN_DECLS

        registry = cls(service_names=service_names)
        for decl in BUILTIN_DECLS:
            registry.register(decl)
        for leaf in BUILTIN_LEAVES:
            registry.register_leaf(leaf)
        return registry
