"""The base of every leaf: declared ports, declared services, py_trees lifecycle.

A leaf class declares, as class attributes, what the node registry (`labdrone.bt.registry`)
needs to build it from XML and to describe it to Groot2:

- ``NODE_ID``: the XML tag (``<TakeOff/>``), ``KIND``: "Action" or "Condition";
- ``PORTS``: a tuple of `PortSpec`;
- ``SERVICES``: the names of the services its constructor takes by keyword (``"clock"``, or an
  application's own: a robot, its estimator...). The builder hands them in from the services
  container (constructor injection) and refuses to build a node whose service is missing;
- ``DESCRIPTION``: one line.

Its constructor is ``__init__(self, name, *, ports, <service>=...)``. The rest is py_trees:
``initialise()`` starts, ``update()`` only looks at services and returns a status with a
``feedback_message``, never blocks; ``terminate()`` cleans up.

Errors never leave a tick as exceptions (docs/bt_mapping.md, "Errors while ticking"):

- a `PortError` (an entry never written, a value of the wrong type) makes the node FAILURE with
  the reason as feedback; `fail_on_port_error` gives control nodes and decorators the same rule;
- any other exception raised by a leaf's ``initialise``/``update`` (a ValueError of a helper, a
  LinAlgError of an estimator...) is logged, counted on the leaf (`Leaf.exceptions`, summed by
  the runner into its result and flight record) and makes the leaf FAILURE, so the tree's own
  failsafe (a Fallback around the mission) handles it.
"""

from __future__ import annotations

import functools
import logging
import traceback
from collections.abc import Callable, Iterator
from typing import ClassVar, Protocol, TypeVar

import py_trees
from py_trees.common import Status

from .ports import PortError, PortSpec, PortValues

__all__ = ["SupportsNow", "Leaf", "fail_on_port_error"]

_STATUSES = frozenset(Status)
_LOG = logging.getLogger("labdrone.bt")

_B = TypeVar("_B", bound=type)


def fail_on_port_error(cls: _B) -> _B:
    """Class decorator: a `PortError` raised while the node ticks makes it FAILURE.

    Wraps ``cls.tick`` (the py_trees generator): the error's text becomes the
    ``feedback_message``, the node is stopped with FAILURE (which halts a running child) and
    yields itself, as a finished tick does. Used on every control node and decorator that reads
    ports while ticking (`labdrone.bt.controls`, `labdrone.bt.decorators`).
    """
    inner: Callable[..., Iterator[py_trees.behaviour.Behaviour]] = cls.tick  # type: ignore[attr-defined]

    @functools.wraps(inner)
    def tick(self: py_trees.behaviour.Behaviour) -> Iterator[py_trees.behaviour.Behaviour]:
        try:
            yield from inner(self)
        except PortError as exc:
            self.feedback_message = f"port error: {exc}"
            for child in self.children:  # Composite.stop(FAILURE) would leave them running
                if child.status == Status.RUNNING:
                    child.stop(Status.INVALID)
            self.stop(Status.FAILURE)
            yield self

    cls.tick = tick  # type: ignore[attr-defined]
    cls.fails_on_port_error = True  # type: ignore[attr-defined]
    return cls


class SupportsNow(Protocol):
    """Anything with a clock's ``now()`` (s), simulated or wall time."""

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

    fails_on_port_error: ClassVar[bool] = True

    def __init__(self, name: str, *, ports: PortValues):
        super().__init__(name)
        self.ports = ports
        #: exceptions other than PortError caught in initialise/update, and the newest one
        self.exceptions = 0
        self.last_exception = ""
        self.last_traceback = ""

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """py_trees' ``Behaviour.tick``, except that errors become FAILURE: a port that cannot be
        read (an entry never written, a value of the wrong type) with the reason as feedback; any
        other exception of ``initialise``/``update`` logged, counted (`exceptions`) and given as
        feedback. In flight a bug is a status the tree's failsafe can handle, not an exception
        that ends the tick before the failsafe runs."""
        try:
            if self.status != Status.RUNNING:
                self.initialise()
            new_status = self.update()
        except PortError as exc:
            self.feedback_message = f"port error: {exc}"
            new_status = Status.FAILURE
        except Exception as exc:  # noqa: BLE001 - any leaf bug must reach the tree's failsafe as FAILURE
            self.exceptions += 1
            self.last_exception = f"{type(exc).__name__}: {exc}"
            self.last_traceback = traceback.format_exc()
            _LOG.error("leaf %r (%s) raised %s", self.name, type(self).__name__, self.last_exception,
                       exc_info=True)
            self.feedback_message = f"exception: {self.last_exception}"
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
