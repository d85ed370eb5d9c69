"""py_trees decorators for the BehaviorTree.CPP decorators that count, wait or remember.

Inverter, ForceSuccess, ForceFailure and KeepRunningUntilFailure map straight onto py_trees'
Inverter, FailureIsSuccess, SuccessIsFailure and SuccessIsRunning (built in `nodes.py`). The
classes here read their ports when they start and take the executive's clock instead of
``time.monotonic`` (py_trees' own Timeout reads the wall clock, which a simulated mission
cannot use):

- `Repeat` (``num_cycles``, -1 = forever) and `Retry` (``num_attempts``, -1 = forever), both
  a `_Counting` decorator (one counts successes, the other failures): one child run per tick
  (BT.CPP loops within one tick when the child finishes at once; a non-blocking tick loop
  should not, so this is an intended difference);
- `Timeout` (``msec``): FAILURE, halting the child, once the time has passed;
- `Delay` (``delay_msec``): RUNNING for that long, then the child's own status;
- `RunOnce` (``then_skip``): runs the child to completion once; afterwards returns the
  "skipped" status (see `conditions.skip_status`) or repeats the child's final status.
- `Precondition` (``if``, ``else``): ticks the child while the script is true when it starts;
  not re-checked while the child runs (as BT.CPP 4);
- `SubTree`: marks a SubTree instance in the py_trees tree (its child has its own blackboard).

A port that cannot be read while ticking (an entry never written, a wrong type) makes the node
FAILURE with the reason as feedback (`fail_on_port_error`), as it does a leaf.
"""

from __future__ import annotations

import typing
from types import MappingProxyType

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from .base import SupportsNow, fail_on_port_error
from .blackboard import Blackboard
from .ports import PortValues
from .script import ScriptError, compile_script

__all__ = ["Repeat", "Retry", "Timeout", "Delay", "RunOnce", "Precondition", "SubTree"]


class _Counting(py_trees.decorators.Decorator):
    """One child run per tick, counting the runs that ended in ``COUNTED``.

    The node finishes with ``COUNTED`` once ``LIMIT_PORT`` runs have ended so (-1: never), and
    with the other status as soon as a run ends in it; a limit of 0 finishes at once with
    ``ZERO_STATUS`` without ticking the child (as BT.CPP). `Repeat` counts successes, `Retry`
    failures; the subclasses give the port, the statuses and the wording of the feedback: the
    ``*_MESSAGE`` templates are formatted with ``count`` (runs counted so far), ``next``
    (``count + 1``) and ``total`` (the limit, or ``UNLIMITED`` for -1).
    """

    LIMIT_PORT: typing.ClassVar[str] = ""
    COUNTED: typing.ClassVar[Status] = Status.SUCCESS
    ZERO_STATUS: typing.ClassVar[Status] = Status.SUCCESS
    ZERO_MESSAGE: typing.ClassVar[str] = ""  # the limit is 0: the child is not ticked
    OTHER_MESSAGE: typing.ClassVar[str] = ""  # a run ended in the status not counted
    DONE_MESSAGE: typing.ClassVar[str] = ""  # the limit is reached
    PROGRESS_MESSAGE: typing.ClassVar[str] = ""  # RUNNING: a run is going on or about to
    UNLIMITED: typing.ClassVar[str] = ""

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues):
        super().__init__(name=name, child=child)
        self.ports = ports
        self.limit = 0
        self.count = 0

    def initialise(self) -> None:
        self.limit = self.ports.get(self.LIMIT_PORT)
        self.count = 0

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.status != Status.RUNNING and self.ports.get(self.LIMIT_PORT) == 0:
            self.feedback_message = self.ZERO_MESSAGE  # BT.CPP does not tick the child
            self.stop(self.ZERO_STATUS)
            yield self
            return
        yield from super().tick()

    def update(self) -> Status:
        status = self.decorated.status
        if status in (Status.SUCCESS, Status.FAILURE) and status != self.COUNTED:
            self.feedback_message = self._message(self.OTHER_MESSAGE)
            return status
        if status == self.COUNTED:
            self.count += 1
            if 0 <= self.limit <= self.count:
                self.feedback_message = self._message(self.DONE_MESSAGE)
                return self.COUNTED
        self.feedback_message = self._message(self.PROGRESS_MESSAGE)
        return Status.RUNNING

    def _message(self, template: str) -> str:
        total = self.UNLIMITED if self.limit < 0 else str(self.limit)
        return template.format(count=self.count, next=self.count + 1, total=total)


@fail_on_port_error
class Repeat(_Counting):
    """SUCCESS after the child succeeded ``num_cycles`` times (RUNNING in between; -1: never);
    FAILURE as soon as the child fails."""

    LIMIT_PORT = "num_cycles"
    COUNTED = Status.SUCCESS
    ZERO_STATUS = Status.SUCCESS
    ZERO_MESSAGE = "num_cycles=0: nothing to repeat"
    OTHER_MESSAGE = "child failed after {count} successful cycles"
    DONE_MESSAGE = "{count} cycles done"
    PROGRESS_MESSAGE = "cycle {next} of {total}"
    UNLIMITED = "forever"

    @property
    def num_cycles(self) -> int:
        return self.limit

    @property
    def successes(self) -> int:
        return self.count


@fail_on_port_error
class Retry(_Counting):
    """BT.CPP ``RetryUntilSuccessful``: SUCCESS when the child succeeds; a failed child is run
    again (next tick) until ``num_attempts`` runs have failed (-1: forever), then FAILURE."""

    LIMIT_PORT = "num_attempts"
    COUNTED = Status.FAILURE
    ZERO_STATUS = Status.FAILURE
    ZERO_MESSAGE = "num_attempts=0: no attempt allowed"
    OTHER_MESSAGE = "succeeded after {count} failed attempts"
    DONE_MESSAGE = "all {count} attempts failed"
    PROGRESS_MESSAGE = "attempt {next} of {total}"
    UNLIMITED = "unlimited"

    @property
    def num_attempts(self) -> int:
        return self.limit

    @property
    def failures(self) -> int:
        return self.count


@fail_on_port_error
class Timeout(py_trees.decorators.Decorator):
    """FAILURE (halting the child) once ``msec`` have passed since the node started and the
    child is still running; otherwise the child's status."""

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues, clock: SupportsNow):
        super().__init__(name=name, child=child)
        self.ports = ports
        self.clock = clock
        self.deadline = 0.0

    def initialise(self) -> None:
        self.deadline = self.clock.now() + self.ports.get("msec")

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.status == Status.RUNNING and self.clock.now() >= self.deadline:
            # Time is up before the child is ticked again: halt it, do not give it one more tick.
            self.feedback_message = "timed out"
            self.stop(Status.FAILURE)
            yield self
            return
        yield from super().tick()

    def update(self) -> Status:
        status = self.decorated.status
        if status == Status.RUNNING and self.clock.now() >= self.deadline:
            self.feedback_message = "timed out"
            return Status.FAILURE
        return status


@fail_on_port_error
class Delay(py_trees.decorators.Decorator):
    """RUNNING for ``delay_msec`` after the node starts, then ticks the child and returns its
    status."""

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues, clock: SupportsNow):
        super().__init__(name=name, child=child)
        self.ports = ports
        self.clock = clock
        self.t_release = 0.0

    def initialise(self) -> None:
        self.t_release = self.clock.now() + self.ports.get("delay_msec")

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        if self.clock.now() < self.t_release:
            self.feedback_message = f"delaying {self.t_release - self.clock.now():.2f} s more"
            self.status = Status.RUNNING
            yield self
            return
        yield from self.decorated.tick()
        new_status = self.decorated.status
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def update(self) -> Status:
        return self.decorated.status


@fail_on_port_error
class RunOnce(py_trees.decorators.Decorator):
    """Run the child to completion once; later ticks do not tick it and return ``skip`` (when
    ``then_skip`` is true, BT.CPP's SKIPPED) or the child's final status."""

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues, skip: Status):
        super().__init__(name=name, child=child)
        self.ports = ports
        self.skip = skip
        self.final_status: Status | None = None

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.final_status is not None:
            self.feedback_message = "already ran"
            # read when used (a {key} may be written by the tree after it was built)
            self.status = self.skip if self.ports.get("then_skip") else self.final_status
            yield self
            return
        yield from super().tick()

    def update(self) -> Status:
        status = self.decorated.status
        if status in (Status.SUCCESS, Status.FAILURE):
            self.final_status = status
        return status


class Precondition(py_trees.decorators.Decorator):
    """BT.CPP ``Precondition``: when the node starts, tick the child if the script ``if`` is true,
    else return ``else`` (FAILURE by default) without ticking it; a running child is not re-checked."""

    _ELSE = MappingProxyType({"SUCCESS": Status.SUCCESS, "FAILURE": Status.FAILURE, "RUNNING": Status.RUNNING})

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues, skip: Status):
        super().__init__(name=name, child=child)
        self.condition = compile_script(ports.get("if"))
        otherwise = ports.get("else")
        self.otherwise = skip if otherwise == "SKIPPED" else self._ELSE[otherwise]
        self.blackboard = ports.blackboard

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.decorated.status != Status.RUNNING:
            try:
                allowed = self.condition.test(self.blackboard)
            except ScriptError as exc:
                self.feedback_message = f"condition script failed: {exc}"
                self.stop(Status.FAILURE)
                yield self
                return
            if not allowed:
                self.feedback_message = f"'{self.condition.source}' is false"
                if self.otherwise == Status.RUNNING:
                    self.status = Status.RUNNING
                else:
                    self.stop(self.otherwise)
                yield self
                return
        yield from super().tick()

    def update(self) -> Status:
        return self.decorated.status


class SubTree(py_trees.decorators.Decorator):
    """A SubTree instance: passes its child's status through; ``blackboard`` is the child's scope."""

    def __init__(self, name: str, child: Behaviour, *, tree_id: str, blackboard: Blackboard):
        super().__init__(name=name, child=child)
        self.tree_id = tree_id
        self.blackboard = blackboard

    def update(self) -> Status:
        return self.decorated.status
