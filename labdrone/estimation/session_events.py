"""Lab-session events as JSON lines: the student's answers, attempts and idle periods.

The thesis (§4.6, conclusion) notes that frustration does not show on the face but in how the
student uses the lab: "if he is answering questions extremely fast without even taking some time
to think about it ... he is frustrated". The lab server writes one JSON object per line; the affect
estimator turns them into evidence (`labdrone.estimation.affect_models`).

Schema (every key checked; unknown keys refused so a typo is not silently ignored):

======================  ===============================================================
``t``                   session time, s (number >= 0), the same clock as the cue samples
``event``               one of ``answer``, ``attempt_failed``, ``attempt_succeeded``,
                        ``idle``, ``activity``
``correct``             ``answer`` only, required: true / false
``duration_s``          ``answer``: the time the student took (s, >= 0), required;
                        ``idle``: how long the student has been idle at ``t`` (s, >= 0), required
``task``                optional, any event: a label (string) kept for the record
======================  ===============================================================

e.g. ``{"t": 12.5, "event": "answer", "correct": false, "duration_s": 2.1}``,
``{"t": 30, "event": "attempt_failed", "task": "rc-filter"}``, ``{"t": 95, "event": "idle",
"duration_s": 60}``.

`read_session_events` never raises on a bad line: it keeps the good events and reports each bad
line with its number, text and reason (`SessionEventLog.bad_lines`). Blank lines are skipped.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "EVENT_KINDS",
    "SessionEventError",
    "SessionEvent",
    "BadLine",
    "SessionEventLog",
    "session_event_from_dict",
    "parse_session_event",
    "read_session_events",
    "load_session_events",
]

EVENT_KINDS = ("answer", "attempt_failed", "attempt_succeeded", "idle", "activity")

_REQUIRED = {"answer": ("correct", "duration_s"), "idle": ("duration_s",)}
_COMMON = ("t", "event", "task")


class SessionEventError(ValueError):
    """A session event that does not follow the schema; the message names the key and the value."""


@dataclass(frozen=True)
class SessionEvent:
    """One event of the lab session.

    ``correct`` is set for ``answer`` events only; ``duration_s`` (s) for ``answer`` (time taken)
    and ``idle`` (idle so far) events only.
    """

    t: float
    kind: str
    correct: bool | None = None
    duration_s: float | None = None
    task: str | None = None

    def __post_init__(self) -> None:
        _check_time("t", self.t)
        if self.kind not in EVENT_KINDS:
            raise SessionEventError(f"event: expected one of {', '.join(EVENT_KINDS)}; got {self.kind!r}")
        needs = _REQUIRED.get(self.kind, ())
        if ("correct" in needs) != (self.correct is not None):
            raise SessionEventError(f"correct: expected {'true or false' if 'correct' in needs else 'no value'} "
                                    f"for a {self.kind!r} event; got {self.correct!r}")
        if self.correct is not None and not isinstance(self.correct, bool):
            raise SessionEventError(f"correct: expected true or false; got {self.correct!r}")
        if ("duration_s" in needs) != (self.duration_s is not None):
            raise SessionEventError(f"duration_s: expected {'a duration' if 'duration_s' in needs else 'no value'} "
                                    f"for a {self.kind!r} event; got {self.duration_s!r}")
        if self.duration_s is not None:
            _check_time("duration_s", self.duration_s)
        if self.task is not None and not isinstance(self.task, str):
            raise SessionEventError(f"task: expected a string; got {self.task!r}")

    @property
    def is_success(self) -> bool:
        """A correct answer or a succeeded attempt."""
        return self.kind == "attempt_succeeded" or (self.kind == "answer" and self.correct is True)


def _check_time(key: str, v: object) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise SessionEventError(f"{key}: expected a finite number of seconds >= 0; got {v!r}")


@dataclass(frozen=True)
class BadLine:
    """A line that could not be read: its 1-based number, its text (cut to 200 characters), why."""

    line_number: int
    text: str
    reason: str


@dataclass(frozen=True)
class SessionEventLog:
    """The events read from a stream (in line order) and the lines refused."""

    events: tuple[SessionEvent, ...]
    bad_lines: tuple[BadLine, ...]

    @property
    def n_bad(self) -> int:
        return len(self.bad_lines)

    def report(self) -> str:
        """One line per refused line: ``line 3: <reason>``; empty if none."""
        return "\n".join(f"line {b.line_number}: {b.reason} ({b.text!r})" for b in self.bad_lines)


def session_event_from_dict(d: Mapping[str, object]) -> SessionEvent:
    """A `SessionEvent` from a decoded JSON object.

    Raises
    ------
    SessionEventError
        A missing or unknown key, or a value of the wrong type or range.
    """
    if not isinstance(d, Mapping):
        raise SessionEventError(f"expected a JSON object; got {type(d).__name__}")
    for key in ("t", "event"):
        if key not in d:
            raise SessionEventError(f"{key}: missing; expected an event with 't' and 'event'")
    kind = d["event"]
    if kind not in EVENT_KINDS:
        raise SessionEventError(f"event: expected one of {', '.join(EVENT_KINDS)}; got {kind!r}")
    allowed = _COMMON + _REQUIRED.get(kind, ())  # type: ignore[arg-type]
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise SessionEventError(f"{unknown[0]}: unknown key for a {kind!r} event; expected keys among "
                                f"{', '.join(allowed)}")
    for key in _REQUIRED.get(kind, ()):  # type: ignore[arg-type]
        if key not in d:
            raise SessionEventError(f"{key}: missing; a {kind!r} event needs {', '.join(_REQUIRED[kind])}")  # type: ignore[index]
    duration = d.get("duration_s")
    if duration is not None:
        _check_time("duration_s", duration)
    _check_time("t", d["t"])
    return SessionEvent(
        t=float(d["t"]), kind=str(kind), correct=d.get("correct"),  # type: ignore[arg-type]
        duration_s=None if duration is None else float(duration), task=d.get("task"),  # type: ignore[arg-type]
    )


def parse_session_event(line: str) -> SessionEvent:
    """One JSON line → a `SessionEvent`; `SessionEventError` if it is not JSON or not the schema."""
    try:
        d = json.loads(line)
    except json.JSONDecodeError as exc:
        raise SessionEventError(f"not JSON: {exc.msg} at column {exc.colno}") from None
    return session_event_from_dict(d)


def read_session_events(lines: Iterable[str]) -> SessionEventLog:
    """Read JSON lines from any iterable of strings (an open text file, ``io.StringIO``, a list).

    Never raises on content: each bad line is kept in ``bad_lines`` with its number and reason.
    """
    events: list[SessionEvent] = []
    bad: list[BadLine] = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text:
            continue
        try:
            events.append(parse_session_event(text))
        except SessionEventError as exc:
            bad.append(BadLine(line_number=number, text=text[:200], reason=str(exc)))
    return SessionEventLog(events=tuple(events), bad_lines=tuple(bad))


def load_session_events(path: str | Path) -> SessionEventLog:
    """`read_session_events` on a UTF-8 file.

    Raises
    ------
    SessionEventError
        The file cannot be opened (the message names it).
    """
    p = Path(path)
    try:
        with p.open(encoding="utf-8", errors="replace") as f:
            return read_session_events(f)
    except OSError as exc:
        raise SessionEventError(f"{p}: cannot read the session events ({exc.strerror})") from None
