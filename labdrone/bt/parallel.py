"""BehaviorTree.CPP's ``Parallel`` and ``ParallelAll`` on py_trees (docs/bt_mapping.md).

Both tick every child that has not finished yet, in order, within one tick; children that
finished are remembered and not ticked again until the node finishes or is halted. A skipped
child (`labdrone.bt.skipping.outcome`) is not finished: it is ticked again on the next tick;
a tick in which every child was skipped skips the node.

- `ParallelCounts` (``Parallel``): SUCCESS once ``success_count`` children succeeded (a negative
  count counts from the end, -1 = all; with a negative count the skipped children of this tick
  count as successes, as in BT.CPP), FAILURE once ``failure_count`` failed or success became
  impossible; checked after each child, so a decided parallel does not tick the rest;
- `ParallelAll`: every child runs to completion; FAILURE if at least ``max_failures`` failed.

A threshold larger than the number of children can never be met: a literal one is refused when
the tree is built (`check_thresholds`, called by the node declarations), one bound to an entry
makes the node FAILURE with the reason as feedback when it starts (BT.CPP throws in both cases).
"""

from __future__ import annotations

import typing

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from .base import fail_on_port_error
from .controls import halt_running
from .ports import Literal, PortError, PortValues
from .skipping import SKIPPED, mark_skipped, outcome

__all__ = ["ParallelCounts", "ParallelAll", "resolve_threshold", "check_thresholds"]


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


def check_thresholds(ports: PortValues, names: tuple[str, ...], n_children: int) -> None:
    """Refuse, when the tree is built, a literal threshold that can never be met.

    Raises
    ------
    ValueError
        Naming the port, its value and the number of children.
    """
    for name in names:
        binding = ports.binding(name)
        if isinstance(binding, Literal):
            resolve_threshold(binding.value, n_children, what=name)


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
        self.skipped_now = 0
        self.skipped = False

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
        self.skipped = False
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
        self.skipped_now = 0
        for i in range(n):
            if i not in self.finished:
                yield from self._tick_child(i)
            verdict = self._verdict_after_child(n)
            if verdict is not None:
                self._finish(verdict)
                yield self
                return
        if self.skipped_now == n:
            halt_running(self.children)
            self.finished = {}
            mark_skipped(self, "every child skipped")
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
        result = outcome(child)
        if result is SKIPPED:
            self.skipped_now += 1
        elif result in (Status.SUCCESS, Status.FAILURE):
            self.finished[i] = result

    def _finish(self, status: Status) -> None:
        halt_running(self.children)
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
    the children after the deciding one; with a negative ``success_count`` the children skipped
    in this tick count as successes. Ports ``success_count`` (default -1: all) and
    ``failure_count`` (default 1) are read when the node starts.
    """

    THRESHOLD_PORTS = ("success_count", "failure_count")

    def __init__(self, name: str, children: typing.Sequence[Behaviour] | None, ports: PortValues):
        super().__init__(name, children, ports)
        self.success_threshold = len(self.children)
        self.success_count_port = -1

    def _read_thresholds(self, n: int) -> None:
        self.success_count_port = self.ports.get("success_count")
        failure_count = self.ports.get("failure_count")
        self.success_threshold = resolve_threshold(self.success_count_port, n, what="success_count")
        self.failure_threshold = resolve_threshold(failure_count, n, what="failure_count")

    def _verdict_after_child(self, n: int) -> Status | None:
        successes, failures = self._counts()
        counted = successes + (self.skipped_now if self.success_count_port < 0 else 0)
        if successes >= self.success_threshold or counted >= self.success_threshold:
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
    ``max_failures`` of them failed (default 1; negative counts from the end), else SUCCESS.
    The children skipped in the last tick count as done."""

    THRESHOLD_PORTS = ("max_failures",)

    def _read_thresholds(self, n: int) -> None:
        self.failure_threshold = resolve_threshold(self.ports.get("max_failures"), n, what="max_failures")

    def _verdict_after_pass(self, n: int) -> Status | None:
        if len(self.finished) + self.skipped_now < n:
            return None
        _, failures = self._counts()
        self.feedback_message = f"{failures} of {n} failed (max_failures {self.failure_threshold})"
        return Status.FAILURE if failures >= self.failure_threshold else Status.SUCCESS
