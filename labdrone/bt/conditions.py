"""Pre- and post-conditions of any node (BT.CPP v4 ``_skipIf``, ``_while``, ``_onSuccess``...).

BT.CPP evaluates them inside every node's ``executeTick``; here a node that has any is wrapped
in one `Conditioned` decorator (it shows in ``labdrone show`` as ``name [conditions]``), which
does what ``executeTick`` does:

- when the node starts (it was not RUNNING): ``_failureIf`` true -> FAILURE, else
  ``_successIf`` true -> SUCCESS, else ``_skipIf`` true -> skipped, else ``_while`` false ->
  skipped, without ticking the node;
- while it runs: ``_while`` false -> the node is halted (``_onHalted`` runs) and skipped;
- whenever it finishes with SUCCESS or FAILURE, whether it ran or a pre-condition decided:
  ``_onSuccess`` or ``_onFailure``, then ``_post``. A skipped node runs none of them;
  ``_onHalted`` runs when it is halted while running.

Skipped is BT.CPP's SKIPPED status (`labdrone.bt.skipping`): the parent sees the node as
absent. A script that fails while it runs (a missing entry, a wrong type) makes the node FAILURE
with the script error as feedback, never an exception in the tick (BT.CPP throws).
"""

from __future__ import annotations

import typing
from dataclasses import dataclass

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from .blackboard import Blackboard
from .decorators import Decorator
from .script import Script, ScriptError
from .skipping import SKIPPED, Outcome, mark_skipped, outcome

__all__ = ["PRE_CONDITIONS", "POST_CONDITIONS", "Conditions", "Conditioned"]

PRE_CONDITIONS: tuple[str, ...] = ("_failureIf", "_successIf", "_skipIf", "_while")
POST_CONDITIONS: tuple[str, ...] = ("_onSuccess", "_onFailure", "_onHalted", "_post")


@dataclass(frozen=True)
class Conditions:
    """Compiled condition scripts of one node (None where the attribute is absent)."""

    failure_if: Script | None = None
    success_if: Script | None = None
    skip_if: Script | None = None
    while_: Script | None = None
    on_success: Script | None = None
    on_failure: Script | None = None
    on_halted: Script | None = None
    post: Script | None = None

    @classmethod
    def from_scripts(cls, scripts: dict[str, Script]) -> "Conditions":
        return cls(scripts.get("_failureIf"), scripts.get("_successIf"), scripts.get("_skipIf"),
                   scripts.get("_while"), scripts.get("_onSuccess"), scripts.get("_onFailure"),
                   scripts.get("_onHalted"), scripts.get("_post"))


class Conditioned(Decorator):
    """Applies `Conditions` around its child, in the tree scope ``blackboard``."""

    def __init__(self, name: str, child: Behaviour, *, conditions: Conditions, blackboard: Blackboard):
        super().__init__(name, child)
        self.conditions = conditions
        self.blackboard = blackboard

    def _pre(self) -> tuple[Outcome | None, str]:
        """The result the pre-conditions decide (None: tick the node) and why."""
        c = self.conditions
        bb = self.blackboard
        if self.status != Status.RUNNING:
            if c.failure_if is not None and c.failure_if.test(bb):
                return Status.FAILURE, f"_failureIf: {c.failure_if.source}"
            if c.success_if is not None and c.success_if.test(bb):
                return Status.SUCCESS, f"_successIf: {c.success_if.source}"
            if c.skip_if is not None and c.skip_if.test(bb):
                return SKIPPED, f"skipped (_skipIf: {c.skip_if.source})"
        if c.while_ is not None and not c.while_.test(bb):
            return SKIPPED, f"skipped (_while false: {c.while_.source})"
        return None, ""

    def tick(self) -> typing.Iterator[Behaviour]:
        self.skipped = False
        try:
            decided, message = self._pre()
        except ScriptError as exc:
            self.feedback_message = f"condition script failed: {exc}"
            self.stop(Status.FAILURE)
            yield self
            return
        if decided is None:
            yield from self.decorated.tick()
            result = outcome(self.decorated)
        else:
            self.feedback_message = message
            result = decided
            if self.decorated.status == Status.RUNNING:  # _while turned false: halt the node
                self.decorated.stop(Status.INVALID)
                self._on_halted()
        if result is SKIPPED:
            mark_skipped(self)
        elif result == Status.RUNNING:
            self.status = Status.RUNNING
        else:
            self.stop(self._post(typing.cast(Status, result)))
        yield self

    def _post(self, status: Status) -> Status:
        """Run the post-conditions of a node that finished with ``status``; FAILURE if one fails."""
        c = self.conditions
        try:
            if status == Status.SUCCESS and c.on_success is not None:
                c.on_success.run(self.blackboard)
            elif status == Status.FAILURE and c.on_failure is not None:
                c.on_failure.run(self.blackboard)
            if c.post is not None:
                c.post.run(self.blackboard)
        except ScriptError as exc:
            self.feedback_message = f"post-condition script failed: {exc}"
            return Status.FAILURE
        return status

    def _on_halted(self) -> None:
        if self.conditions.on_halted is not None:
            try:
                self.conditions.on_halted.run(self.blackboard)
            except ScriptError as exc:
                self.feedback_message = f"_onHalted script failed: {exc}"

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID and self.decorated.status == Status.RUNNING:
            super().stop(new_status)  # halts the node
            self._on_halted()
            return
        super().stop(new_status)
