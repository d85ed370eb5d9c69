"""The BehaviorTree.CPP built-in leaves, and the placeholders ``--stub-unknown`` builds.

AlwaysSuccess, AlwaysFailure, Sleep (``msec``, on the executive clock), SetBlackboard
(``value``, ``output_key``), UnsetBlackboard (``key``), Script and ScriptCondition (``code``, in
the language of `script.py`). Placeholders stand for nodes of other projects: they keep the
name, ID and attributes for ``validate``/``show`` and fail if ever ticked.
"""

from __future__ import annotations

import typing

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from .base import Leaf, SupportsNow
from .blackboard import Blackboard
from .ports import Binding, PortSpec, PortValues, Ref
from .script import Script, ScriptError, compile_script
from .script_values import assigned

__all__ = ["AlwaysSuccess", "AlwaysFailure", "Sleep", "SetBlackboard", "UnsetBlackboard", "ScriptAction",
           "ScriptCondition", "PlaceholderLeaf", "PlaceholderDecorator", "PlaceholderControl", "BUILTIN_LEAVES"]


class AlwaysSuccess(Leaf):
    """SUCCESS."""

    NODE_ID = "AlwaysSuccess"
    DESCRIPTION = "Returns SUCCESS"

    def update(self) -> Status:
        return Status.SUCCESS


class AlwaysFailure(Leaf):
    """FAILURE."""

    NODE_ID = "AlwaysFailure"
    DESCRIPTION = "Returns FAILURE"

    def update(self) -> Status:
        return Status.FAILURE


class Sleep(Leaf):
    """RUNNING until ``msec`` have passed on the executive clock, then SUCCESS."""

    NODE_ID = "Sleep"
    PORTS = (PortSpec("msec", "msec", description="how long to wait (ms)"),)
    SERVICES = ("clock",)
    DESCRIPTION = "RUNNING for msec milliseconds, then SUCCESS"

    def __init__(self, name: str, *, ports: PortValues, clock: SupportsNow):
        super().__init__(name, ports=ports)
        self.clock = clock
        self.t_done = 0.0

    def initialise(self) -> None:
        self.t_done = self.clock.now() + self.ports.get("msec")

    def update(self) -> Status:
        remaining = self.t_done - self.clock.now()
        if remaining <= 0:
            self.feedback_message = "done"
            return Status.SUCCESS
        self.feedback_message = f"{remaining:.2f} s to go"
        return Status.RUNNING


def _key_of(binding: Binding, port: str) -> str:
    key = binding.key if isinstance(binding, Ref) else str(binding.value).strip()
    try:
        return Blackboard.check_key(key)
    except ValueError as exc:
        raise ValueError(f"port '{port}': {exc}") from None


class SetBlackboard(Leaf):
    """Write ``value`` (a literal string, or a copy of ``{other_key}``) to the entry ``output_key``.

    A literal written to an existing entry is converted to the entry's type as a script
    assignment would (``"5"`` into an integer entry stores 5; FAILURE if it cannot be); BT.CPP
    leaves such an entry empty."""

    NODE_ID = "SetBlackboard"
    PORTS = (
        PortSpec("value", "any", description="literal to write, or {key} of an entry to copy"),
        PortSpec("output_key", "any", description="name of the entry to write (plain name or {key})"),
    )
    DESCRIPTION = "Writes value into the blackboard entry output_key; SUCCESS"

    def __init__(self, name: str, *, ports: PortValues):
        super().__init__(name, ports=ports)
        self.key = _key_of(ports.binding("output_key"), "output_key")
        value = ports.binding("value")
        self.source_key = value.key if isinstance(value, Ref) else None
        self.value = None if isinstance(value, Ref) else value.value

    def update(self) -> Status:
        bb = self.ports.blackboard
        if self.source_key is None:
            value = self.value
            if bb.contains(self.key):  # an existing entry keeps its type, as a script assignment
                try:
                    value = assigned(self.key, bb.get(self.key), value)
                except ScriptError as exc:
                    self.feedback_message = str(exc)
                    return Status.FAILURE
            bb.set(self.key, value)
        else:
            try:
                bb.set(self.key, bb.get(self.source_key))
            except KeyError:
                self.feedback_message = f"entry '{self.source_key}' has not been written"
                return Status.FAILURE
        return Status.SUCCESS


class UnsetBlackboard(Leaf):
    """Remove the entry ``key`` (SUCCESS whether it existed or not)."""

    NODE_ID = "UnsetBlackboard"
    PORTS = (PortSpec("key", "str", description="name of the entry to remove"),)
    DESCRIPTION = "Removes the blackboard entry key; SUCCESS"

    def __init__(self, name: str, *, ports: PortValues):
        super().__init__(name, ports=ports)
        self.key = _key_of(ports.binding("key"), "key")

    def update(self) -> Status:
        self.ports.blackboard.unset(self.key)
        return Status.SUCCESS


class _ScriptLeaf(Leaf):
    """A leaf over the script of its ``code`` port (compiled when the tree is built): `_run`
    gives the status; a script that fails at run time makes it FAILURE, the error as feedback."""

    def __init__(self, name: str, *, ports: PortValues):
        super().__init__(name, ports=ports)
        self.script = compile_script(ports.get("code"))

    def update(self) -> Status:
        try:
            return self._run(self.script)
        except ScriptError as exc:
            self.feedback_message = str(exc)
            return Status.FAILURE

    def _run(self, script: Script) -> Status:  # pragma: no cover - overridden
        raise NotImplementedError(f"{type(self).__name__}._run")


class ScriptAction(_ScriptLeaf):
    """Run ``code``; SUCCESS, or FAILURE (with the script error as feedback) if it fails."""

    NODE_ID = "Script"
    PORTS = (PortSpec("code", "str", description="statements, e.g. \"count += 1; done := count >= 3\""),)
    DESCRIPTION = "Runs a script over the blackboard; SUCCESS (FAILURE if the script fails)"

    def _run(self, script: Script) -> Status:
        script.run(self.ports.blackboard)
        return Status.SUCCESS


class ScriptCondition(_ScriptLeaf):
    """SUCCESS if ``code`` evaluates true, else FAILURE."""

    NODE_ID = "ScriptCondition"
    KIND = "Condition"
    PORTS = (PortSpec("code", "str", description="boolean expression, e.g. \"battery > 0.3\""),)
    DESCRIPTION = "SUCCESS if the script's value is true"

    def _run(self, script: Script) -> Status:
        return Status.SUCCESS if script.test(self.ports.blackboard) else Status.FAILURE


class _Placeholder:
    """What every placeholder carries: the foreign node's ID and XML attributes."""

    node_id: str
    attributes: dict[str, str]

    def _refuse(self) -> Status:
        message = f"placeholder for the unknown node '{self.node_id}': cannot run"
        self.feedback_message = message  # type: ignore[attr-defined]
        return Status.FAILURE


class PlaceholderLeaf(_Placeholder, py_trees.behaviour.Behaviour):
    """Stands for an unknown leaf (``--stub-unknown``)."""

    def __init__(self, name: str, *, node_id: str, attributes: dict[str, str]):
        py_trees.behaviour.Behaviour.__init__(self, name)
        self.node_id = node_id
        self.attributes = dict(attributes)

    def update(self) -> Status:
        return self._refuse()


class PlaceholderDecorator(_Placeholder, py_trees.decorators.Decorator):
    """Stands for an unknown decorator, its child kept (``--stub-unknown``)."""

    def __init__(self, name: str, child: Behaviour, *, node_id: str, attributes: dict[str, str]):
        py_trees.decorators.Decorator.__init__(self, name=name, child=child)
        self.node_id = node_id
        self.attributes = dict(attributes)

    def tick(self) -> typing.Iterator[Behaviour]:
        self.stop(self._refuse())
        yield self

    def update(self) -> Status:
        return self._refuse()


class PlaceholderControl(_Placeholder, py_trees.composites.Composite):
    """Stands for an unknown control node, its children kept (``--stub-unknown``)."""

    def __init__(self, name: str, children: list[Behaviour], *, node_id: str, attributes: dict[str, str]):
        py_trees.composites.Composite.__init__(self, name, children)
        self.node_id = node_id
        self.attributes = dict(attributes)

    def tick(self) -> typing.Iterator[Behaviour]:
        self.stop(self._refuse())
        yield self


BUILTIN_LEAVES: tuple[type[Leaf], ...] = (AlwaysSuccess, AlwaysFailure, Sleep, SetBlackboard, UnsetBlackboard,
                                          ScriptAction, ScriptCondition)
