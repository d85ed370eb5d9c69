"""py_trees decorators with the tick of BehaviorTree.CPP's decorators (docs/bt_mapping.md).

Every decorator here is a `Decorator`: it ticks its child, reads what the child returned with
`labdrone.bt.skipping.outcome` and maps it (`Decorator.result`); a skipped child skips the
decorator too (BT.CPP passes SKIPPED up), except in KeepRunningUntilFailure, which answers
RUNNING as BT.CPP's does. Halting a decorator halts its child only when the child is running.

- `Inverter`, `ForceSuccess`, `ForceFailure`, `KeepRunningUntilFailure`;
- `Repeat` (``num_cycles``, -1 = forever) and `Retry` (``num_attempts``, -1 = forever), both
  a `_Counting` decorator (one counts successes, the other failures): a run that started in
  this tick and finished ends the tick (RUNNING, the next run starts on the next tick); a run
  resumed from an earlier tick that finishes is followed at once by the next run, as BT.CPP's
  loop does (with its wake-up signal, ``tickExactlyOnce``);
- `Timeout` (``msec``): FAILURE, halting the child, once the time has passed;
- `Delay` (``delay_msec``): RUNNING for that long, then the child's own result;
- `RunOnce` (``then_skip``): runs the child to completion once; afterwards skipped, or the
  child's final status;
- `Precondition` (``if``, ``else``): ticks the child while the script is true when it starts;
  not re-checked while the child runs; ``else`` may be SKIPPED;
- `SubTree`: marks a SubTree instance in the py_trees tree (its child has its own blackboard).

The timers take the executive's clock instead of ``time.monotonic`` (py_trees' own Timeout
reads the wall clock, which a simulated mission cannot use). A port that cannot be read while
ticking makes the node FAILURE with the reason as feedback (`fail_on_port_error`), as a leaf.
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
from .skipping import SKIPPED, Outcome, mark_skipped, outcome

__all__ = ["Decorator", "Inverter", "ForceSuccess", "ForceFailure", "KeepRunningUntilFailure", "Repeat", "Retry",
           "Timeout", "Delay", "RunOnce", "Precondition", "SubTree"]


class Decorator(py_trees.decorators.Decorator):
    """A decorator that maps its child's outcome (`result`), SKIPPED included.

    ``tick`` initialises when the node starts, ticks the child and ends with ``result(child)``
    (`end`): RUNNING, SKIPPED (`mark_skipped`), or SUCCESS/FAILURE (``stop``).
    """

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)
        self.skipped = False

    def result(self, child: Outcome) -> Outcome:
        """What the decorator returns for the child's outcome (default: the same)."""
        return child

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        yield from self.decorated.tick()
        self.end(self.result(outcome(self.decorated)))
        yield self

    def end(self, result: Outcome) -> None:
        """Finish this tick with ``result``."""
        if result is SKIPPED:
            mark_skipped(self)
        elif result == Status.RUNNING:
            self.status = Status.RUNNING
        else:
            self.stop(result)

    def update(self) -> Status:  # py_trees' abstract hook; `tick` does the work
        return self.decorated.status

    def stop(self, new_status: Status = Status.INVALID) -> None:
        """``terminate``, then halt the child if it is running (BT.CPP ``haltChild``)."""
        self.terminate(new_status)
        if self.decorated.status == Status.RUNNING:
            self.decorated.stop(Status.INVALID)
        self.status = new_status
        self.iterator = self.tick()


class Inverter(Decorator):
    """BT.CPP ``Inverter``: SUCCESS <-> FAILURE; RUNNING and SKIPPED unchanged."""

    def result(self, child: Outcome) -> Outcome:
        if child == Status.SUCCESS:
            return Status.FAILURE
        if child == Status.FAILURE:
            return Status.SUCCESS
        return child


class ForceSuccess(Decorator):
    """BT.CPP ``ForceSuccess``: a finished child gives SUCCESS; RUNNING and SKIPPED unchanged."""

    def result(self, child: Outcome) -> Outcome:
        return Status.SUCCESS if child in (Status.SUCCESS, Status.FAILURE) else child


class ForceFailure(Decorator):
    """BT.CPP ``ForceFailure``: a finished child gives FAILURE; RUNNING and SKIPPED unchanged."""

    def result(self, child: Outcome) -> Outcome:
        return Status.FAILURE if child in (Status.SUCCESS, Status.FAILURE) else child


class KeepRunningUntilFailure(Decorator):
    """BT.CPP ``KeepRunningUntilFailure``: FAILURE ends it; SUCCESS (the child restarts next
    tick), RUNNING and SKIPPED give RUNNING."""

    def result(self, child: Outcome) -> Outcome:
        return Status.FAILURE if child == Status.FAILURE else Status.RUNNING


class _Counting(Decorator):
    """Runs of the child, counting the runs that ended in ``COUNTED``.

    The node finishes with ``COUNTED`` once ``LIMIT_PORT`` runs have ended so (-1: never), and
    with the other status as soon as a run ends in it; a limit of 0 finishes at once with
    ``ZERO_STATUS`` without ticking the child (as BT.CPP). A run that started in this tick ends
    the tick when it is counted (RUNNING); a run resumed from an earlier tick is followed by the
    next run within the tick, as in BT.CPP. A skipped child skips the node. `Repeat` counts
    successes, `Retry` failures; the ``*_MESSAGE`` templates are formatted with ``count`` (runs
    counted so far), ``next`` (``count + 1``) and ``total`` (the limit, or ``UNLIMITED``).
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
        super().__init__(name, child)
        self.ports = ports
        self.limit = 0
        self.count = 0

    def initialise(self) -> None:
        self.limit = self.ports.get(self.LIMIT_PORT)
        self.count = 0

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
            if self.limit == 0:
                self.feedback_message = self.ZERO_MESSAGE  # BT.CPP does not tick the child
                self.stop(self.ZERO_STATUS)
                yield self
                return
        while True:
            resumed = self.decorated.status == Status.RUNNING
            yield from self.decorated.tick()
            result = outcome(self.decorated)
            if result is SKIPPED or result == Status.RUNNING:
                self.feedback_message = self._message(self.PROGRESS_MESSAGE)
                self.end(result)
                break
            if result != self.COUNTED:
                self.feedback_message = self._message(self.OTHER_MESSAGE)
                self.end(result)
                break
            self.count += 1
            if 0 <= self.limit <= self.count:
                self.feedback_message = self._message(self.DONE_MESSAGE)
                self.end(self.COUNTED)
                break
            if not resumed:
                self.feedback_message = self._message(self.PROGRESS_MESSAGE)
                self.end(Status.RUNNING)
                break
        yield self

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
    again until ``num_attempts`` runs have failed (-1: forever), then FAILURE."""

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
class Timeout(Decorator):
    """FAILURE (halting the child) once ``msec`` have passed since the node started and the
    child is still running; otherwise the child's result."""

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues, clock: SupportsNow):
        super().__init__(name, child)
        self.ports = ports
        self.clock = clock
        self.deadline = 0.0

    def initialise(self) -> None:
        self.deadline = self.clock.now() + self.ports.get("msec")

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.status == Status.RUNNING and self.clock.now() >= self.deadline:
            # Time is up before the child is ticked again: halt it, do not give it one more tick.
            self.skipped = False
            self.feedback_message = "timed out"
            self.stop(Status.FAILURE)
            yield self
            return
        yield from super().tick()

    def result(self, child: Outcome) -> Outcome:
        if child == Status.RUNNING and self.clock.now() >= self.deadline:
            self.feedback_message = "timed out"
            return Status.FAILURE
        return child


@fail_on_port_error
class Delay(Decorator):
    """RUNNING for ``delay_msec`` after the node starts, then ticks the child and returns its
    result."""

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues, clock: SupportsNow):
        super().__init__(name, child)
        self.ports = ports
        self.clock = clock
        self.t_release = 0.0

    def initialise(self) -> None:
        self.t_release = self.clock.now() + self.ports.get("delay_msec")

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        if self.clock.now() < self.t_release:
            self.feedback_message = f"delaying {self.t_release - self.clock.now():.2f} s more"
            self.status = Status.RUNNING
            yield self
            return
        yield from self.decorated.tick()
        self.end(outcome(self.decorated))
        yield self


@fail_on_port_error
class RunOnce(Decorator):
    """Run the child to completion once; later ticks do not tick it and are skipped (when
    ``then_skip`` is true) or return the child's final status."""

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues):
        super().__init__(name, child)
        self.ports = ports
        self.final_status: Status | None = None

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.final_status is not None:
            self.skipped = False
            self.feedback_message = "already ran"
            # read when used (a {key} may be written by the tree after it was built)
            self.end(SKIPPED if self.ports.get("then_skip") else self.final_status)
            yield self
            return
        yield from super().tick()

    def result(self, child: Outcome) -> Outcome:
        if child in (Status.SUCCESS, Status.FAILURE):
            self.final_status = typing.cast(Status, child)
        return child


class Precondition(Decorator):
    """BT.CPP ``Precondition``: when the node starts, tick the child if the script ``if`` is true,
    else return ``else`` (FAILURE by default; SKIPPED skips the node) without ticking it; a
    running child is not re-checked."""

    _ELSE: typing.ClassVar[typing.Mapping[str, Outcome]] = MappingProxyType(
        {"SUCCESS": Status.SUCCESS, "FAILURE": Status.FAILURE, "RUNNING": Status.RUNNING, "SKIPPED": SKIPPED})

    def __init__(self, name: str, child: Behaviour, *, ports: PortValues):
        super().__init__(name, child)
        self.condition = compile_script(ports.get("if"))
        self.otherwise = self._ELSE[ports.get("else")]
        self.blackboard = ports.blackboard

    def tick(self) -> typing.Iterator[Behaviour]:
        if self.decorated.status != Status.RUNNING:
            self.skipped = False
            try:
                allowed = self.condition.test(self.blackboard)
            except ScriptError as exc:
                self.feedback_message = f"condition script failed: {exc}"
                self.stop(Status.FAILURE)
                yield self
                return
            if not allowed:
                self.feedback_message = f"'{self.condition.source}' is false"
                self.end(self.otherwise)
                yield self
                return
        yield from super().tick()


class SubTree(Decorator):
    """A SubTree instance: passes its child's result through; ``blackboard`` is the child's scope."""

    def __init__(self, name: str, child: Behaviour, *, tree_id: str, blackboard: Blackboard):
        super().__init__(name, child)
        self.tree_id = tree_id
        self.blackboard = blackboard
