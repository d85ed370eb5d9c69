"""Pre- and post-conditions of any node (BT.CPP v4 ``_skipIf``, ``_while``, ``_onSuccess``...).

BT.CPP evaluates them inside every node; here a node that has any is wrapped in one
`Conditioned` decorator (it shows in ``labdrone show`` as ``name [conditions]``):

- when the node starts (it was not RUNNING): ``_failureIf`` true -> FAILURE, else
  ``_successIf`` true -> SUCCESS, else ``_skipIf`` true -> skipped, without ticking the node;
- every tick, ``_while`` false -> skipped (halting the node if it was running);
- after the node finished: ``_onSuccess`` or ``_onFailure``, then ``_post``; ``_onHalted`` when
  it is halted while running.

py_trees has no SKIPPED status. A skipped node returns the status that lets its parent carry
on as BT.CPP's parent would skip it: FAILURE under a Fallback/ReactiveFallback, SUCCESS
elsewhere (`skip_status`). A script that fails while it runs (a missing entry, a wrong type)
makes the node FAILURE with the script error as feedback, never an exception in the tick.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from .blackboard import Blackboard
from .script import Script, ScriptError

__all__ = ["PRE_CONDITIONS", "POST_CONDITIONS", "Conditions", "Conditioned", "skip_status"]

PRE_CONDITIONS: tuple[str, ...] = ("_failureIf", "_successIf", "_skipIf", "_while")
POST_CONDITIONS: tuple[str, ...] = ("_onSuccess", "_onFailure", "_onHalted", "_post")


def skip_status(parent_is_fallback: bool) -> Status:
    """The status standing for BT.CPP's SKIPPED under a parent of that kind."""
    return Status.FAILURE if parent_is_fallback else Status.SUCCESS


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


class Conditioned(py_trees.decorators.Decorator):
    """Applies `Conditions` around its child, in the tree scope ``blackboard``."""

    def __init__(self, name: str, child: Behaviour, *, conditions: Conditions, blackboard: Blackboard,
                 skip: Status):
        super().__init__(name=name, child=child)
        self.conditions = conditions
        self.blackboard = blackboard
        self.skip = skip

    def _finish(self, status: Status, message: str) -> typing.Iterator[Behaviour]:
        self.feedback_message = message
        if self.decorated.status == Status.RUNNING and self.conditions.on_halted is not None:
            try:  # _while turned false: the child is halted
                self.conditions.on_halted.run(self.blackboard)
            except ScriptError as exc:
                status, message = Status.FAILURE, f"_onHalted script failed: {exc}"
        self.feedback_message = message
        self.stop(status)
        yield self

    def tick(self) -> typing.Iterator[Behaviour]:
        c = self.conditions
        bb = self.blackboard
        try:
            if self.status != Status.RUNNING:
                if c.failure_if is not None and c.failure_if.test(bb):
                    yield from self._finish(Status.FAILURE, f"_failureIf: {c.failure_if.source}")
                    return
                if c.success_if is not None and c.success_if.test(bb):
                    yield from self._finish(Status.SUCCESS, f"_successIf: {c.success_if.source}")
                    return
                if c.skip_if is not None and c.skip_if.test(bb):
                    yield from self._finish(self.skip, f"skipped (_skipIf: {c.skip_if.source})")
                    return
            if c.while_ is not None and not c.while_.test(bb):
                yield from self._finish(self.skip, f"skipped (_while false: {c.while_.source})")
                return
        except ScriptError as exc:
            yield from self._finish(Status.FAILURE, f"condition script failed: {exc}")
            return
        yield from super().tick()

    def update(self) -> Status:
        status = self.decorated.status
        c = self.conditions
        try:
            if status == Status.SUCCESS and c.on_success is not None:
                c.on_success.run(self.blackboard)
            elif status == Status.FAILURE and c.on_failure is not None:
                c.on_failure.run(self.blackboard)
            if status in (Status.SUCCESS, Status.FAILURE) and c.post is not None:
                c.post.run(self.blackboard)
        except ScriptError as exc:
            self.feedback_message = f"post-condition script failed: {exc}"
            return Status.FAILURE
        return status

    def terminate(self, new_status: Status) -> None:
        if (new_status == Status.INVALID and self.decorated.status == Status.RUNNING
                and self.conditions.on_halted is not None):
            try:
                self.conditions.on_halted.run(self.blackboard)
            except ScriptError as exc:
                self.feedback_message = f"_onHalted script failed: {exc}"
