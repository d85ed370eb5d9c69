"""The flight record: every status change of every node, as JSON lines.

After each tick the runner compares every node's status with the previous tick's and writes one
line per change::

    {"t": 2.1, "tick": 63, "path": "/Demo/demo_flight/TakeOff", "node": "TakeOff",
     "old": "RUNNING", "new": "SUCCESS", "feedback": "airborne at 1.00 m"}

and one line per run event (``{"t": 0.0, "event": "start", ...}``, ``"stop"``, ``"failsafe"``).
Paths join node names from the root; siblings that share a name get ``[index]``. A node that
changes twice within one tick shows its end-of-tick status only.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping
from typing import Any, TextIO

from py_trees.behaviour import Behaviour

__all__ = ["node_paths", "FlightRecord"]


def node_paths(root: Behaviour) -> list[tuple[Behaviour, str]]:
    """Every node under ``root`` (pre-order) with its unique path."""
    out: list[tuple[Behaviour, str]] = []

    def visit(node: Behaviour, path: str) -> None:
        out.append((node, path))
        counts = Counter(c.name for c in node.children)
        for i, child in enumerate(node.children):
            label = child.name.replace("/", "_")
            if counts[child.name] > 1:
                label = f"{label}[{i}]"
            visit(child, f"{path}/{label}")

    visit(root, "/" + root.name.replace("/", "_"))
    return out


class FlightRecord:
    """Writes status changes of one tree to a text stream (JSON lines) and keeps them in memory.

    Parameters
    ----------
    root : py_trees.behaviour.Behaviour
    stream : text file or None
        Where the lines go (flushed after each tick); None keeps them in `lines` only.
    keep : bool
        Also keep every line in `lines` (tests; the CLI does not).
    node_ids : mapping, optional
        ``Behaviour.id`` -> the XML node ID, written as ``"node"`` (the py_trees class otherwise).
    """

    def __init__(self, root: Behaviour, *, stream: TextIO | None = None, keep: bool = True,
                 node_ids: Mapping[Any, str] | None = None):
        self.nodes = node_paths(root)
        ids = node_ids or {}
        self._ids = [ids.get(node.id, type(node).__name__) for node, _ in self.nodes]
        self._last = [node.status for node, _ in self.nodes]
        self.stream = stream
        self.keep = keep
        self.lines: list[dict[str, Any]] = []
        self.changes = 0

    def _write(self, line: dict[str, Any]) -> None:
        if self.keep:
            self.lines.append(line)
        if self.stream is not None:
            self.stream.write(json.dumps(line) + "\n")

    def event(self, t: float, event: str, **info: Any) -> None:
        """Record a run event (start, stop, failsafe...) with JSON-serialisable details."""
        self._write({"t": t, "event": event, **info})
        if self.stream is not None:
            self.stream.flush()

    def after_tick(self, t: float, tick: int) -> None:
        """Record every node whose status differs from the previous call."""
        last = self._last
        for i, (node, path) in enumerate(self.nodes):
            status = node.status
            if status is not last[i]:
                self._write({"t": t, "tick": tick, "path": path, "node": self._ids[i],
                             "old": last[i].name, "new": status.name, "feedback": node.feedback_message})
                last[i] = status
                self.changes += 1
        if self.stream is not None:
            self.stream.flush()
