"""Interventions from the student's decided state over time (thesis §4.7).

Thesis §4.7: "Many different interventions can be taken, for example giving hint to the student
having difficulties and that has been in confusion state for a certain amount of time, or changing
the difficulty level of the lab with students in frustration state. Another interesting and
appropriate intervention [...] is to allow the student to communicate remotely with a teacher".

`InterventionPolicy` turns the decision of eq. 4.21 (a state name, or None when the evidence does
not allow one), sampled by the caller at its own times, into `Intervention` s:

- an *episode* of a watched state (``confused``, ``frustrated``) starts at the first sample that
  decides it and lasts while it is decided, bridging gaps (no decision, another state) shorter
  than ``release_s``; once the state has been absent for ``release_s`` the episode ends (the
  hysteresis: a flickering decision neither ends an episode nor starts a new one). Its
  *sustained* time is from its first to its newest sample deciding the state;
- a confusion sustained ``hint_confused_s`` earns a ``hint``; persisting past ``call_confused_s``
  it calls the teacher (``call_teacher``); a frustration sustained ``easier_frustrated_s``
  lowers the difficulty (``easier``); each at most once per episode;
- no two automatic actions closer than ``min_interval_s``: a due action waits, and when several
  are due at once the strongest goes (call > easier > hint; a hint still waiting when the call is
  due is dropped: the teacher gives it);
- the student's own request (`InterventionPolicy.student_asks`) calls the teacher at once when
  ``call_on_request``; it is not held back by the interval, and it counts as the newest action.

A plain library: no clock is read (every call passes its time), nothing but the configuration and
the episodes is kept. Times are seconds on the caller's clock, non-decreasing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from labdrone.lab.interventions import InterventionsConfig

__all__ = ["InterventionKind", "Intervention", "Episode", "InterventionPolicy", "WATCHED_STATES"]

WATCHED_STATES: tuple[str, ...] = ("confused", "frustrated")
"""The states whose episodes the policy tracks (names of `labdrone.estimation.affect_models.AFFECT_FRAME`)."""


class InterventionKind(str, Enum):
    """What the policy asks for (the blackboard entry is ``intervention_<value>``)."""

    HINT = "hint"
    EASIER = "easier"
    CALL_TEACHER = "call_teacher"


_STRENGTH = {InterventionKind.HINT: 0, InterventionKind.EASIER: 1, InterventionKind.CALL_TEACHER: 2}


@dataclass(frozen=True)
class Intervention:
    """One action of the policy.

    Attributes
    ----------
    t : float
        When it was decided (s, the caller's clock).
    kind : InterventionKind
    state : str
        The state that earned it (``"confused"``, ``"frustrated"``), or ``"request"`` (the
        student asked).
    sustained_s : float
        How long that state had been sustained (s; 0 for a request).
    reason : str
        A sentence for the ground station and the lab server.
    """

    t: float
    kind: InterventionKind
    state: str
    sustained_s: float
    reason: str

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields."""
        return {"t": self.t, "kind": self.kind.value, "state": self.state,
                "sustained_s": round(self.sustained_s, 3), "reason": self.reason}


@dataclass
class Episode:
    """A run of one decided state: first and newest sample deciding it (s), actions given."""

    state: str
    t_start: float
    t_last: float
    given: set[InterventionKind]

    @property
    def sustained_s(self) -> float:
        return self.t_last - self.t_start


class InterventionPolicy:
    """The decided state over time -> interventions (module docstring).

    Parameters
    ----------
    config : InterventionsConfig
        The thresholds (``[interventions]`` of the lab description).
    """

    def __init__(self, config: InterventionsConfig) -> None:
        if not isinstance(config, InterventionsConfig):
            raise TypeError(f"InterventionPolicy: config must be an InterventionsConfig; got {type(config).__name__}")
        self.config = config
        self.episodes: dict[str, Episode] = {}
        self.t_last_action = -math.inf
        self.history: list[Intervention] = []
        self._t = -math.inf

    # ------------------------------------------------------------------ state
    @property
    def needs_help(self) -> bool:
        """Whether an episode of confusion or frustration is on."""
        return bool(self.episodes)

    def sustained_s(self, state: str) -> float:
        """How long ``state`` has been sustained in its current episode (s; 0 without one)."""
        ep = self.episodes.get(state)
        return 0.0 if ep is None else ep.sustained_s

    def _check_time(self, where: str, t: float) -> float:
        t = float(t)
        if not math.isfinite(t) or t < self._t:
            raise ValueError(f"InterventionPolicy.{where}: t must be finite and not decrease (s); "
                             f"got {t!r} after {self._t!r}")
        self._t = t
        return t

    # ------------------------------------------------------------------ inputs
    def update(self, t: float, state: str | None) -> list[Intervention]:
        """The decision at ``t`` (s): a state name, or None / ``"none"`` (no decision); returns the
        actions decided now (zero or one)."""
        t = self._check_time("update", t)
        decided = None if state in (None, "none") else str(state)
        for name in WATCHED_STATES:
            ep = self.episodes.get(name)
            if decided == name:
                if ep is None:
                    self.episodes[name] = Episode(name, t, t, set())
                else:
                    ep.t_last = t
            elif ep is not None and t - ep.t_last >= self.config.release_s:
                del self.episodes[name]  # absent for release_s: the episode is over
        if not self.config.enabled:
            return []
        return self._due(t)

    def student_asks(self, t: float) -> list[Intervention]:
        """The student asked for the teacher at ``t`` (s): the call, unless ``call_on_request`` is
        off (then nothing)."""
        t = self._check_time("student_asks", t)
        if not self.config.call_on_request:
            return []
        action = Intervention(t, InterventionKind.CALL_TEACHER, "request", 0.0, "the student asked for the teacher")
        for ep in self.episodes.values():
            ep.given.add(InterventionKind.CALL_TEACHER)  # the call this episode would have earned
        return self._give(action)

    # ------------------------------------------------------------------ internals
    def _wanted(self) -> list[tuple[InterventionKind, Episode, float]]:
        c = self.config
        out = []
        confused = self.episodes.get("confused")
        if confused is not None:
            if confused.sustained_s >= c.hint_confused_s:
                out.append((InterventionKind.HINT, confused, c.hint_confused_s))
            if confused.sustained_s >= c.call_confused_s:
                out.append((InterventionKind.CALL_TEACHER, confused, c.call_confused_s))
        frustrated = self.episodes.get("frustrated")
        if frustrated is not None and frustrated.sustained_s >= c.easier_frustrated_s:
            out.append((InterventionKind.EASIER, frustrated, c.easier_frustrated_s))
        return [w for w in out if w[0] not in w[1].given]

    def _due(self, t: float) -> list[Intervention]:
        wanted = self._wanted()
        if not wanted or t - self.t_last_action < self.config.min_interval_s:
            return []
        kind, ep, limit = max(wanted, key=lambda w: _STRENGTH[w[0]])
        if kind is InterventionKind.CALL_TEACHER:
            ep.given.add(InterventionKind.HINT)  # a hint still waiting is the teacher's to give now
        ep.given.add(kind)
        reason = {InterventionKind.HINT: f"{ep.state} for {ep.sustained_s:.0f} s (>= {limit:.0f} s): a hint",
                  InterventionKind.EASIER: f"{ep.state} for {ep.sustained_s:.0f} s (>= {limit:.0f} s): "
                                           "a lower difficulty",
                  InterventionKind.CALL_TEACHER: f"{ep.state} for {ep.sustained_s:.0f} s (>= {limit:.0f} s): "
                                                 "calling the teacher"}[kind]
        return self._give(Intervention(t, kind, ep.state, ep.sustained_s, reason))

    def _give(self, action: Intervention) -> list[Intervention]:
        self.t_last_action = action.t
        self.history.append(action)
        return [action]
