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

from collections.abc import Iterator
from typing import ClassVar, Protocol

import py_trees
from py_trees.common import Status

from .ports import PortError, PortSpec, PortValues

__all__ = ["SupportsNow", "Leaf"]

_STATUSES = frozenset(Status)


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

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """py_trees' ``Behaviour.tick``, except that a port that cannot be read (an entry never
        written, a value of the wrong type) makes the node FAILURE with the reason as feedback:
        in flight a tree bug is a status the tree can handle, not an exception out of the tick."""
        try:
            if self.status != Status.RUNNING:
                self.initialise()
            new_status = self.update()
        except PortError as exc:
            self.feedback_message = f"port error: {exc}"
            new_status = Status.FAILURE
        if new_status not in _STATUSES:
            self.feedback_message = f"update() returned {new_status!r}, not a Status"
            new_status = Status.FAILURE
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def update(self) -> Status:  # pragma: no cover - every leaf overrides it
        raise NotImplementedError(f"{type(self).__name__}.update")
