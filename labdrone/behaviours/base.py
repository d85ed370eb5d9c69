"""The base of every LabDrone leaf: declared ports, declared services, py_trees lifecycle.

A leaf class declares, as class attributes, what the executive's node registry needs to build it
from XML and to describe it to Groot2:

- ``NODE_ID``: the XML tag (``<TakeOff/>``), ``KIND``: "Action" or "Condition";
- ``PORTS``: a tuple of `PortSpec`;
- ``SERVICES``: the names of the services its constructor takes by keyword (``"drone"``,
  ``"clock"``, ``"navdata"``, later ``"estimator"``, ``"autopilot"``...). The executive hands them
  in (constructor injection) and refuses to build a node whose service is missing;
- ``DESCRIPTION``: one line.

Its constructor is ``__init__(self, name, *, ports, <service>=...)``. The rest is py_trees:
``initialise()`` starts, ``update()`` only looks at services and returns a status with a
``feedback_message``, never blocks; ``terminate()`` cleans up.
"""

from __future__ import annotations

from typing import ClassVar, Protocol

import py_trees

from .ports import PortSpec, PortValues

__all__ = ["SupportsNow", "Leaf"]


class SupportsNow(Protocol):
    """Anything with the executive clock's ``now()`` (s): ``labdrone.executive.clock.Clock``."""

    def now(self) -> float:
        ...


class Leaf(py_trees.behaviour.Behaviour):
    """Base class of the leaves the registry builds from XML.

    Parameters
    ----------
    name : str
        Instance name (the XML ``name`` attribute, or the node ID).
    ports : PortValues
        The node's port bindings in its tree's blackboard scope.
    """

    NODE_ID: ClassVar[str] = ""
    KIND: ClassVar[str] = "Action"
    PORTS: ClassVar[tuple[PortSpec, ...]] = ()
    SERVICES: ClassVar[tuple[str, ...]] = ()
    DESCRIPTION: ClassVar[str] = ""

    def __init__(self, name: str, *, ports: PortValues):
        super().__init__(name)
        self.ports = ports

    def update(self) -> py_trees.common.Status:  # pragma: no cover - every leaf overrides it
        raise NotImplementedError(f"{type(self).__name__}.update")
