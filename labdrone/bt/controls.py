"""py_trees composites with the tick of BehaviorTree.CPP's control nodes (docs/bt_mapping.md).

Every class reads its children's results with `labdrone.bt.skipping.outcome`, so a skipped
child is absent as in BT.CPP, and a control node whose children were all skipped is skipped:

- `Sequence` (BT.CPP ``Sequence`` with ``memory=True``: resumes at a RUNNING child, FAILURE
  restarts it; ``ReactiveSequence`` with ``memory=False``: every tick from the first child, a
  RUNNING child halts the others), named and flagged like py_trees' own;
- `SequenceWithMemory`: like Sequence, but after a FAILURE resumes at the child that failed;
- `Selector` (BT.CPP ``Fallback``, ``ReactiveFallback``): the same with SUCCESS and FAILURE
  swapped;
- `IfThenElse`, `WhileDoElse`;
- `Switch` (BT.CPP ``Switch2``..``Switch6``): the child whose ``case_i`` equals ``variable``,
  else the last (default) child.

The two parallels are in `labdrone.bt.parallel`. A port that cannot be read while ticking makes
the node FAILURE with the reason as feedback, halting its running children
(`labdrone.bt.base.fail_on_port_error`), as it does a leaf.

Each follows the py_trees composite contract: ``tick()`` is a generator yielding every ticked
node and finally itself; ``stop(INVALID)`` halts running children (``Composite.stop``).
"""

from __future__ import annotations

import typing

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from .base import fail_on_port_error
from .ports import PortError, PortValues
from .skipping import SKIPPED, mark_skipped, outcome

__all__ = ["Sequence", "SequenceWithMemory", "Selector", "IfThenElse", "WhileDoElse", "Switch", "halt_running",
           "switch_values_equal"]


def halt_running(children: typing.Iterable[Behaviour], *, except_: Behaviour | None = None) -> None:
    """Halt (``stop(INVALID)``) every RUNNING child but ``except_`` (BT.CPP ``haltChild``)."""
    for child in children:
        if child is not except_ and child.status == Status.RUNNING:
            child.stop(Status.INVALID)


def _finish(node: py_trees.composites.Composite, result: typing.Any) -> None:
    """End ``node``'s tick with ``result``: RUNNING, SKIPPED, or SUCCESS/FAILURE (``stop``)."""
    if result is SKIPPED:
        halt_running(node.children)
        mark_skipped(node)
    elif result == Status.RUNNING:
        node.status = Status.RUNNING
    else:
        halt_running(node.children)
        node.stop(result)


class _Ordered(py_trees.composites.Composite):
    """Sequence and Selector (BT.CPP Fallback): children in order.

    ``STOP_ON`` is the child result that ends the node with that result (FAILURE for a
    Sequence, SUCCESS for a Selector); the other one moves on; a skipped child moves on and is
    counted; past the last child the node returns the other result, or is skipped when every
    child was. With ``memory`` (BT.CPP ``Sequence``/``Fallback``) a RUNNING child is resumed at
    the next tick; without (``ReactiveSequence``/``ReactiveFallback``) every tick starts at the
    first child and a RUNNING child halts the others. ``RESUME_FAILED`` (SequenceWithMemory)
    keeps the index after a FAILURE and over a halt.
    """

    STOP_ON: typing.ClassVar[Status] = Status.FAILURE
    RESUME_FAILED: typing.ClassVar[bool] = False

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None = None, *, memory: bool = True):
        super().__init__(name, children)
        self.memory = memory
        self.index = 0
        self.skipped_count = 0
        self.skipped = False

    @property
    def _other(self) -> Status:
        return Status.SUCCESS if self.STOP_ON == Status.FAILURE else Status.FAILURE

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.skipped_count = 0
            if not self.RESUME_FAILED:
                self.index = 0
            self.initialise()
        if self.memory:
            yield from self._tick_from_index()
        else:
            yield from self._tick_reactive()
        yield self

    def _tick_from_index(self) -> typing.Iterator[Behaviour]:
        n = len(self.children)
        if self.index >= n:
            self.index = 0
        while self.index < n:
            child = self.children[self.index]
            self.current_child = child
            yield from child.tick()
            result = outcome(child)
            if result == Status.RUNNING:
                self.status = Status.RUNNING
                return
            if result == self.STOP_ON:
                halt_running(self.children[self.index:])
                if not (self.RESUME_FAILED and result == Status.FAILURE):
                    self.index = 0
                self.stop(result)
                return
            if result is SKIPPED:
                self.skipped_count += 1
            self.index += 1
        all_skipped = self.skipped_count == n
        self.index = 0
        self.skipped_count = 0
        _finish(self, SKIPPED if all_skipped else self._other)

    def _tick_reactive(self) -> typing.Iterator[Behaviour]:
        all_skipped = True
        for child in self.children:
            self.current_child = child
            yield from child.tick()
            result = outcome(child)
            all_skipped = all_skipped and result is SKIPPED
            if result == Status.RUNNING:
                halt_running(self.children, except_=child)
                self.status = Status.RUNNING
                return
            if result == self.STOP_ON:
                _finish(self, result)
                return
        _finish(self, SKIPPED if all_skipped else self._other)

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID and not self.RESUME_FAILED:
            self.index = 0  # BT.CPP halt(); SequenceWithMemory keeps its index over a halt
        super().stop(new_status)


class Sequence(_Ordered):
    """BT.CPP ``Sequence`` (``memory=True``): children in order; a RUNNING child is resumed next
    tick; FAILURE ends it (the next run starts again at the first child). BT.CPP
    ``ReactiveSequence`` (``memory=False``): every tick from the first child."""


class SequenceWithMemory(_Ordered):
    """BT.CPP ``SequenceWithMemory``: a failed child is ticked again first on the next tick, the
    children that already succeeded are not. The index survives a halt, as in BT.CPP."""

    RESUME_FAILED = True


class Selector(_Ordered):
    """BT.CPP ``Fallback`` (``memory=True``): children in order until one does not fail; resumes
    at a RUNNING child. BT.CPP ``ReactiveFallback`` (``memory=False``): every tick from the first."""

    STOP_ON = Status.SUCCESS


class IfThenElse(py_trees.composites.Composite):
    """BT.CPP ``IfThenElse``: tick the first child until it finishes, then the second (on
    SUCCESS) or the third (on FAILURE; FAILURE if there is none) until that one finishes.
    The condition is not re-ticked while a branch runs. A skipped branch skips the node; a
    skipped condition skips it too (BT.CPP throws a logic error there)."""

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None = None):
        super().__init__(name, children)
        self.branch = 0
        self.skipped = False

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.branch = 0
            self.initialise()
        if self.branch == 0:
            condition = self.children[0]
            self.current_child = condition
            yield from condition.tick()
            result = outcome(condition)
            if result == Status.RUNNING:
                self.status = Status.RUNNING
                yield self
                return
            if result == Status.SUCCESS:
                self.branch = 1
            elif result == Status.FAILURE and len(self.children) == 3:
                self.branch = 2
            else:
                if result is SKIPPED:
                    self.feedback_message = "condition skipped"
                _finish(self, result)
                yield self
                return
        branch = self.children[self.branch]
        self.current_child = branch
        yield from branch.tick()
        result = outcome(branch)
        if result != Status.RUNNING:
            self.branch = 0
        _finish(self, result)
        yield self

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID:
            self.branch = 0
        super().stop(new_status)


class WhileDoElse(py_trees.composites.Composite):
    """BT.CPP ``WhileDoElse``: the condition is ticked every tick; SUCCESS ticks the second child
    (halting the third), FAILURE the third (halting the second; FAILURE if there is none). A
    skipped branch skips the node; a skipped condition halts the branches and skips it (BT.CPP
    throws there)."""

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None = None):
        super().__init__(name, children)
        self.skipped = False

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        condition = self.children[0]
        self.current_child = condition
        yield from condition.tick()
        result = outcome(condition)
        if result == Status.RUNNING:
            self.status = Status.RUNNING
            yield self
            return
        if result is SKIPPED:
            self.feedback_message = "condition skipped"
            _finish(self, SKIPPED)
            yield self
            return
        active, other = (1, 2) if result == Status.SUCCESS else (2, 1)
        if other < len(self.children):
            halt_running(self.children[other:other + 1])
        if active >= len(self.children):
            _finish(self, Status.FAILURE)
            yield self
            return
        branch = self.children[active]
        self.current_child = branch
        yield from branch.tick()
        _finish(self, outcome(branch))
        yield self


_FLOAT_EPS = 1.1920929e-07  # BT.CPP compares numeric case values to float epsilon


def switch_values_equal(variable: object, case: object) -> bool:
    """BT.CPP's Switch comparison: equal as text, or both numbers within float epsilon."""
    a, b = str(variable).strip(), str(case).strip()
    if a == b:
        return True
    try:
        return abs(float(a) - float(b)) <= _FLOAT_EPS
    except ValueError:
        return False


@fail_on_port_error
class Switch(py_trees.composites.Composite):
    """BT.CPP ``SwitchN``: tick the child of the first ``case_i`` equal to ``variable`` (the last
    child when none matches or the entry is unset); a running child of another case is halted;
    a skipped case skips the node."""

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None, ports: PortValues, *,
                 n_cases: int):
        super().__init__(name, children)
        self.ports = ports
        self.n_cases = n_cases
        self.running: int | None = None
        self.skipped = False

    def _match(self) -> int:
        try:
            variable = self.ports.get("variable")
        except PortError as exc:
            self.feedback_message = f"default case ({exc})"
            return self.n_cases
        for i in range(self.n_cases):
            if switch_values_equal(variable, self.ports.get(f"case_{i + 1}")):
                self.feedback_message = f"case_{i + 1} ({variable!r})"
                return i
        self.feedback_message = f"default case ({variable!r} matches no case)"
        return self.n_cases

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        match = self._match()
        if self.running is not None and self.running != match:
            self.children[self.running].stop(Status.INVALID)
        child = self.children[match]
        self.current_child = child
        yield from child.tick()
        result = outcome(child)
        self.running = match if result == Status.RUNNING else None
        _finish(self, result)
        yield self

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID:
            self.running = None
        super().stop(new_status)
