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
from collections.abc import Callable, Mapping
from typing import Any, TextIO

from py_trees.behaviour import Behaviour

from labdrone.bt.skipping import outcome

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
    echo : callable, optional
        Called with a one-line human-readable text of each change and event (``--trace``).
    """

    def __init__(self, root: Behaviour, *, stream: TextIO | None = None, keep: bool = True,
                 node_ids: Mapping[Any, str] | None = None, echo: Callable[[str], None] | None = None):
        self.echo = echo
        self.nodes = node_paths(root)
        ids = node_ids or {}
        self._ids = [ids.get(node.id, type(node).__name__) for node, _ in self.nodes]
        self._last = [node.status for node, _ in self.nodes]
        self.stream = stream
        self.keep = keep
        self.lines: list[dict[str, Any]] = []
        self.changes = 0
        #: why a sink stopped (I/O errors are recorded here, never raised into the tick loop)
        self.sink_errors: list[str] = []

    def _write(self, line: dict[str, Any]) -> None:
        if self.keep:
            self.lines.append(line)
        if self.stream is not None:
            try:
                self.stream.write(json.dumps(line) + "\n")
            except OSError as exc:
                self._drop_stream(exc)

    def _drop_stream(self, exc: OSError) -> None:
        # A full disk or a closed pipe must not take the flight down with it: stop writing, remember why.
        self.sink_errors.append(f"flight record stream: {exc}")
        self.stream = None

    def _echo(self, text: str) -> None:
        if self.echo is None:
            return
        try:
            self.echo(text)
        except OSError as exc:
            self.sink_errors.append(f"trace output: {exc}")
            self.echo = None

    def _flush(self) -> None:
        if self.stream is not None:
            try:
                self.stream.flush()
            except OSError as exc:
                self._drop_stream(exc)

    def event(self, t: float, event: str, **info: Any) -> None:
        """Record a run event (start, stop, failsafe...) with JSON-serialisable details."""
        self._write({"t": t, "event": event, **info})
        if self.echo is not None:
            details = " ".join(f"{k}={v}" for k, v in info.items() if k != "traceback")
            self._echo(f"{t:8.3f}  [{event}] {details}")
        self._flush()

    def after_tick(self, t: float, tick: int) -> None:
        """Record every node whose status differs from the previous call."""
        last = self._last
        for i, (node, path) in enumerate(self.nodes):
            status = outcome(node)  # SKIPPED shows as such (labdrone.bt.skipping)
            if status is not last[i]:
                self._write({"t": t, "tick": tick, "path": path, "node": self._ids[i],
                             "old": last[i].name, "new": status.name, "feedback": node.feedback_message})
                if self.echo is not None:
                    note = f"  {node.feedback_message}" if node.feedback_message else ""
                    self._echo(f"{t:8.3f}  {path}: {last[i].name} -> {status.name}{note}")
                last[i] = status
                self.changes += 1
        self._flush()
