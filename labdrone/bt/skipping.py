"""BehaviorTree.CPP's SKIPPED status on py_trees, which has none: one marker, one reader.

In BT.CPP a node whose ``_skipIf`` holds (or whose ``_while`` is false, a ``Precondition`` with
``else="SKIPPED"``, a ``RunOnce`` that already ran...) returns SKIPPED to its parent and keeps
its own status IDLE. Every control node treats a skipped child as absent (a Sequence or
Fallback moves on; a control node whose children were all skipped is itself skipped), and the
decorators pass SKIPPED up (Inverter, ForceSuccess, ForceFailure, Repeat, RetryUntilSuccessful,
Precondition, SubTree...; KeepRunningUntilFailure alone answers RUNNING).

Here the same: a skipped node ends its tick with the status ``INVALID`` (py_trees' IDLE) and the
attribute ``skipped = True`` (`mark_skipped`); what it returned to its parent is read with one
function, `outcome`, which every control node and decorator of labdrone.bt consults instead of
``child.status``. Nodes that are never skipped themselves (the drone's leaves, any py_trees
behaviour) need nothing: ``outcome`` is their status. A node that did not run this tick because
a parent halted it is INVALID without the marker, and ``outcome`` gives INVALID.
"""

from __future__ import annotations

from typing import Final

from py_trees.behaviour import Behaviour
from py_trees.common import Status

__all__ = ["SKIPPED", "Skipped", "Outcome", "outcome", "mark_skipped", "is_skipped"]


class Skipped:
    """The type of `SKIPPED`, the outcome of a node that was skipped (BT.CPP ``NodeStatus::SKIPPED``)."""

    _instance: "Skipped | None" = None

    def __new__(cls) -> "Skipped":
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "SKIPPED"

    @property
    def name(self) -> str:
        """``"SKIPPED"``, like ``Status.name``."""
        return "SKIPPED"


SKIPPED: Final = Skipped()

Outcome = Status | Skipped


def outcome(node: Behaviour) -> Outcome:
    """What ``node``'s last tick returned to its parent: `SKIPPED`, or its py_trees status."""
    if node.status == Status.INVALID and getattr(node, "skipped", False):
        return SKIPPED
    return node.status


def is_skipped(node: Behaviour) -> bool:
    """True when ``node``'s last tick was skipped."""
    return outcome(node) is SKIPPED


def mark_skipped(node: Behaviour, message: str | None = None) -> None:
    """End ``node``'s tick as skipped: status INVALID (BT.CPP keeps IDLE), ``skipped`` set.

    The node is not halted (``terminate`` is not called): a skipped node did not run. A caller
    whose node was RUNNING and is now skipped (``_while`` turned false) halts it first.
    """
    node.status = Status.INVALID
    node.skipped = True  # type: ignore[attr-defined]
    if message is not None:
        node.feedback_message = message
