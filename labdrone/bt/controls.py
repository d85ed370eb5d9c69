"""py_trees composites for the BehaviorTree.CPP control nodes whose semantics py_trees lacks.

Sequence, ReactiveSequence, Fallback and ReactiveFallback map straight onto
``py_trees.composites.Sequence``/``Selector`` (memory True/False) and are built in `nodes.py`;
the classes here are the ones that need their own tick (docs/bt_mapping.md has the table):

- `SequenceWithMemory`: after a FAILURE, the next tick resumes at the child that failed;
- `ParallelCounts`: BT.CPP ``Parallel(success_count, failure_count)``, children that finished
  are not ticked again, -1 means "all", -2 "all but one"...;
- `ParallelAll`: BT.CPP ``ParallelAll(max_failures)``, runs every child to completion;
- `IfThenElse`, `WhileDoElse`;
- `Switch` (BT.CPP ``Switch2``..``Switch6``): the child whose ``case_i`` equals ``variable``,
  else the last (default) child.

A port that cannot be read while ticking (a ``case_i`` or count bound to an entry never
written, a wrong type) makes the node FAILURE with the reason as feedback, halting its running
children (`labdrone.bt.base.fail_on_port_error`), as it does a leaf.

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

__all__ = ["SequenceWithMemory", "ParallelCounts", "ParallelAll", "IfThenElse", "WhileDoElse", "Switch",
           "resolve_threshold", "switch_values_equal"]


def resolve_threshold(value: int, n_children: int, *, what: str) -> int:
    """BT.CPP's threshold rule: ``value >= 0`` as is, negative counts from the end (-1 = all),
    clamped at 0.

    Raises
    ------
    ValueError
        If the threshold exceeds the number of children (it could never be met).
    """
    threshold = value if value >= 0 else max(n_children + value + 1, 0)
    if threshold > n_children:
        raise ValueError(f"{what}={value} can never be met by {n_children} children")
    return threshold


def _halt_running(children: typing.Iterable[Behaviour]) -> None:
    for child in children:
        if child.status == Status.RUNNING:
            child.stop(Status.INVALID)


def _tick_and_follow(node: py_trees.composites.Composite, child: Behaviour) -> typing.Iterator[Behaviour]:
    """Tick ``child`` as ``node``'s current child, then give ``node`` the child's status: RUNNING
    stays RUNNING, SUCCESS or FAILURE stops ``node`` with it. Yields what the child's tick yields;
    the caller yields ``node`` itself."""
    node.current_child = child
    yield from child.tick()
    if child.status == Status.RUNNING:
        node.status = Status.RUNNING
    else:
        node.stop(child.status)


class SequenceWithMemory(py_trees.composites.Composite):
    """Ticks children in order; RUNNING resumes at the running child, and so does FAILURE.

    BT.CPP ``SequenceWithMemory``: a failed child is ticked again first on the next tick, the
    children that already succeeded are not (py_trees' ``Sequence(memory=True)`` restarts from the
    first child after a failure). The index survives a halt, as in BT.CPP.
    """

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None = None):
        super().__init__(name, children)
        self.index = 0

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        n = len(self.children)
        if self.index >= n:
            self.index = 0
        while self.index < n:
            child = self.children[self.index]
            self.current_child = child
            yield from child.tick()
            if child.status == Status.RUNNING:
                self.status = Status.RUNNING
                yield self
                return
            if child.status == Status.FAILURE:
                self.stop(Status.FAILURE)
                yield self
                return
            self.index += 1
        self.index = 0
        self.stop(Status.SUCCESS)
        yield self


class _Counted(py_trees.composites.Composite):
    """Common part of the two parallels: children that finished are remembered, not re-ticked.

    ``tick`` reads the thresholds when the node starts (`_read_thresholds`; a threshold that can
    never be met fails the node at once), ticks every unfinished child in order, asks
    `_verdict_after_child` after each child and `_verdict_after_pass` after all of them; a
    verdict (SUCCESS or FAILURE) finishes the node, halting the running children, None leaves
    it RUNNING.
    """

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None, ports: PortValues):
        super().__init__(name, children)
        self.ports = ports
        self.finished: dict[int, Status] = {}
        self.failure_threshold = 1

    def _read_thresholds(self, n: int) -> None:  # pragma: no cover - overridden
        """Read the count ports for ``n`` children (a `PortError` propagates: `fail_on_port_error`);
        ValueError if a threshold can never be met (`resolve_threshold`)."""
        raise NotImplementedError

    def _verdict_after_child(self, n: int) -> Status | None:
        """SUCCESS/FAILURE if the counts decide the node after a child's tick, else None."""
        return None

    def _verdict_after_pass(self, n: int) -> Status | None:
        """SUCCESS/FAILURE if the counts decide the node once every child was ticked, else None."""
        return None

    def tick(self) -> typing.Iterator[Behaviour]:
        n = len(self.children)
        if self.status != Status.RUNNING:
            self._start()
            try:
                self._read_thresholds(n)
            except PortError:
                raise  # a subclass of ValueError: `fail_on_port_error` reports it as such
            except ValueError as exc:
                self.feedback_message = str(exc)
                self._finish(Status.FAILURE)
                yield self
                return
        for i in range(n):
            if i not in self.finished:
                yield from self._tick_child(i)
            verdict = self._verdict_after_child(n)
            if verdict is not None:
                self._finish(verdict)
                yield self
                return
        verdict = self._verdict_after_pass(n)
        if verdict is None:
            self.status = Status.RUNNING
        else:
            self._finish(verdict)
        yield self

    def _start(self) -> None:
        for child in self.children:
            if child.status != Status.INVALID:
                child.stop(Status.INVALID)
        self.finished = {}
        self.initialise()

    def _tick_child(self, i: int) -> typing.Iterator[Behaviour]:
        child = self.children[i]
        self.current_child = child
        yield from child.tick()
        if child.status in (Status.SUCCESS, Status.FAILURE):
            self.finished[i] = child.status

    def _finish(self, status: Status) -> None:
        _halt_running(self.children)
        self.finished = {}
        self.stop(status)

    def _counts(self) -> tuple[int, int]:
        successes = sum(1 for s in self.finished.values() if s == Status.SUCCESS)
        return successes, len(self.finished) - successes

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID:
            self.finished = {}
        super().stop(new_status)


@fail_on_port_error
class ParallelCounts(_Counted):
    """BT.CPP ``Parallel``: SUCCESS once ``success_count`` children succeeded, FAILURE once
    ``failure_count`` failed or success became impossible; finished children are not re-ticked.

    As in BT.CPP the counts are checked after each child, so a decided parallel does not tick
    the children after the deciding one. Ports ``success_count`` (default -1: all) and
    ``failure_count`` (default 1) are read when the node starts.
    """

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None, ports: PortValues):
        super().__init__(name, children, ports)
        self.success_threshold = len(self.children)

    def _read_thresholds(self, n: int) -> None:
        success_count = self.ports.get("success_count")
        failure_count = self.ports.get("failure_count")
        self.success_threshold = resolve_threshold(success_count, n, what="success_count")
        self.failure_threshold = resolve_threshold(failure_count, n, what="failure_count")

    def _verdict_after_child(self, n: int) -> Status | None:
        successes, failures = self._counts()
        if successes >= self.success_threshold:
            self.feedback_message = f"{successes} of {n} succeeded"
            return Status.SUCCESS
        if failures >= self.failure_threshold or n - failures < self.success_threshold:
            self.feedback_message = f"{failures} of {n} failed"
            return Status.FAILURE
        return None

    def _verdict_after_pass(self, n: int) -> Status | None:
        successes, failures = self._counts()
        self.feedback_message = f"{successes} succeeded, {failures} failed, {n - len(self.finished)} running"
        return None


@fail_on_port_error
class ParallelAll(_Counted):
    """BT.CPP ``ParallelAll``: every child runs to completion; FAILURE if at least
    ``max_failures`` of them failed (default 1; negative counts from the end), else SUCCESS."""

    def _read_thresholds(self, n: int) -> None:
        self.failure_threshold = resolve_threshold(self.ports.get("max_failures"), n, what="max_failures")

    def _verdict_after_pass(self, n: int) -> Status | None:
        if len(self.finished) < n:
            return None
        _, failures = self._counts()
        self.feedback_message = f"{failures} of {n} failed (max_failures {self.failure_threshold})"
        return Status.FAILURE if failures >= self.failure_threshold else Status.SUCCESS


class IfThenElse(py_trees.composites.Composite):
    """BT.CPP ``IfThenElse``: tick the first child until it finishes, then the second (on
    SUCCESS) or the third (on FAILURE; FAILURE if there is none) until that one finishes.
    The condition is not re-ticked while a branch runs."""

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None = None):
        super().__init__(name, children)
        self.branch = 0

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.branch = 0
            self.initialise()
        if self.branch == 0:
            condition = self.children[0]
            self.current_child = condition
            yield from condition.tick()
            if condition.status == Status.RUNNING:
                self.status = Status.RUNNING
                yield self
                return
            if condition.status == Status.SUCCESS:
                self.branch = 1
            elif len(self.children) == 3:
                self.branch = 2
            else:
                self.stop(Status.FAILURE)
                yield self
                return
        yield from _tick_and_follow(self, self.children[self.branch])
        yield self


class WhileDoElse(py_trees.composites.Composite):
    """BT.CPP ``WhileDoElse``: the condition is ticked every tick; SUCCESS ticks the second child
    (halting the third), FAILURE the third (halting the second; FAILURE if there is none)."""

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        condition = self.children[0]
        yield from condition.tick()
        if condition.status == Status.RUNNING:
            self.current_child = condition
            self.status = Status.RUNNING
            yield self
            return
        if condition.status == Status.SUCCESS:
            active, other = 1, 2
        else:
            active, other = 2, 1
        if other < len(self.children) and self.children[other].status == Status.RUNNING:
            self.children[other].stop(Status.INVALID)
        if active >= len(self.children):
            self.current_child = condition
            self.stop(Status.FAILURE)
            yield self
            return
        yield from _tick_and_follow(self, self.children[active])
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
    child when none matches or the entry is unset); a running child of another case is halted."""

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None, ports: PortValues, *,
                 n_cases: int):
        super().__init__(name, children)
        self.ports = ports
        self.n_cases = n_cases
        self.running: int | None = None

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
        if self.status != Status.RUNNING:
            self.initialise()
        match = self._match()
        if self.running is not None and self.running != match:
            self.children[self.running].stop(Status.INVALID)
        child = self.children[match]
        yield from _tick_and_follow(self, child)
        self.running = match if child.status == Status.RUNNING else None
        yield self

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID:
            self.running = None
        super().stop(new_status)
