"""The student's affective state from head pose, facial cues and lab-session events (thesis §4.6).

"Each video frame is analyzed, all evidences are estimated and are fused using Yager rule of
combination of evidence [...] we take a decision about the affective state of the student only
when we have enough evidence to reason about" (§4.6.2, §4.1).

`AffectEstimator` owns the filtering state: the window of face samples (window means of yaw,
pitch and head speeds, eq. 4.12-4.17), the hold of the last smile and lowered brow (§4.6.1:
"the mass function is maintained for a certain time after detection"), the time since the face
was last seen, and the session events. Who calls it: the executive's affect service, once per
analysed webcam frame with a `CueSample` (converted from perception's face cues: this package does
not import perception), and with `add_event` for each lab-session event. It never reads the wall
clock: every time is the sample's or the event's own ``t`` (s, one session clock).

Each `update` builds all the evidences (`EVIDENCE_NAMES`; an evidence with nothing to say is
vacuous, so the set is the same every time and plots line up), fuses them at once with the
configured rule (`combine`: for Yager's rule the conflict of all the sources goes to Ω, §4.5.3),
and applies the decision rule of eq. 4.21.

Beyond the thesis (see `AffectConfig` and `SessionEvidenceConfig` for the reasons): the facing
mass of the pose evidences goes to every state but bored by default; a face seen without a smile
(without a lowered brow) is weak evidence against delight (confusion); the session events give
evidence for frustration (fast wrong answers), frustration or confusion (repeated failures),
boredom (idle), and, while quiet, weak evidence against frustration.

No face:
- samples without a face are left out of the window; while the window holds no face sample the
  yaw, pitch and speed evidences are vacuous (nothing seen, nothing said);
- after ``no_face_s`` without a face, the "no face" evidence gives m(bored/distracted) =
  1 − ``no_face_gamma``: a student who left the webcam's view is not working on the lab;
- a held smile or lowered brow keeps its evidence for its hold time even if the face is lost;
  the "face seen without a smile" evidences need a face in the current sample.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from labdrone.lab.affect import AffectConfig

from .affect_models import (
    AFFECT_FRAME,
    CONFUSED,
    DELIGHTED,
    absent_expression_mass,
    au4_mass,
    failures_mass,
    fast_wrong_mass,
    idle_mass,
    no_face_mass,
    pitch_mass,
    quiet_session_mass,
    smile_mass,
    speed_mass,
    yaw_mass,
)
from .evidence import MassFunction, TotalConflictError, combine, decide
from .session_events import SessionEvent

__all__ = ["EVIDENCE_NAMES", "AffectError", "CueSample", "AffectResult", "AffectEstimator"]

EVIDENCE_NAMES = ("yaw", "pitch", "speed", "au4", "smile", "no_smile", "no_au4", "no_face",
                  "fast_wrong", "failures", "idle", "quiet")
"""The evidences of every `AffectResult`, in fusion order: eq. 4.13, 4.16, 4.18, 4.19, 4.20, then ours."""


class AffectError(ValueError):
    """A cue sample or event the estimator cannot use (bad value, time going backwards)."""


@dataclass(frozen=True)
class CueSample:
    """The face cues of one analysed webcam frame.

    Angles are the student's head relative to the webcam looking at the student, which sits at the
    student's screen: yaw 0 = facing the screen (either sign = turned away), pitch positive =
    looking down, negative = looking up (the thesis' sign, §4.6.1). When ``face_found`` is false
    the other fields are ignored.

    Attributes
    ----------
    t : float
        Capture time (s, the session clock).
    face_found : bool
    yaw, pitch, roll : float
        Head angles (rad). Roll is not an evidence (§4.6.1 uses yaw and pitch) but is kept.
    translation_speed : float
        Head translation speed (m/s, >= 0).
    rotation_speed : float
        Head rotation speed (rad/s, >= 0).
    au4, smile : bool
        Lowered brow (AU4) and smile detected in this frame.
    """

    t: float
    face_found: bool
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    translation_speed: float = 0.0
    rotation_speed: float = 0.0
    au4: bool = False
    smile: bool = False

    def __post_init__(self) -> None:
        # numpy scalars (what perception computes) are accepted and stored as Python float / bool
        for key in ("t", "yaw", "pitch", "roll", "translation_speed", "rotation_speed"):
            v = getattr(self, key)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v):
                raise AffectError(f"CueSample.{key}: expected a finite number; got {v!r}")
            object.__setattr__(self, key, float(v))
        for key in ("translation_speed", "rotation_speed"):
            if getattr(self, key) < 0.0:
                raise AffectError(f"CueSample.{key}: expected a speed >= 0; got {getattr(self, key)!r}")
        for key in ("face_found", "au4", "smile"):
            v = getattr(self, key)
            if not isinstance(v, (bool, np.bool_)):
                raise AffectError(f"CueSample.{key}: expected True or False; got {v!r}")
            object.__setattr__(self, key, bool(v))


@dataclass(frozen=True, eq=False)
class AffectResult:
    """The estimate after one `AffectEstimator.update`.

    Attributes
    ----------
    t : float
        The sample's time (s).
    evidence : Mapping[str, MassFunction]
        Each evidence's mass function, by name (`EVIDENCE_NAMES`); read-only.
    fused : MassFunction
        The fusion of all of them (``config.fusion``); vacuous if Dempster's rule met total conflict.
    conflict : float
        K of the joint conjunction (for Yager, the mass moved to Ω; 1.0 on Dempster's total conflict).
    decision : str | None
        The state decided by eq. 4.21, or None (no decision; also when A1 is a union of states).
    decided_set : tuple[str, ...] | None
        A1 of eq. 4.21 when its conditions hold, a single state or a union; None otherwise.
    yaw_mean, pitch_mean : float
        Window means Ψ_mean, Θ_mean (rad); nan while the window holds no face.
    translation_speed_mean, rotation_speed_mean : float
        Window means V_t (m/s), V_r (rad/s); nan while the window holds no face.
    face_samples : int
        Face samples in the window.
    no_face_s : float
        Time since the face was last seen (s; 0 when seen in this sample).
    idle_s : float
        Idle time from the session events (s; 0 when active).
    fast_wrong, failures : int
        Fast wrong answers in the session window; consecutive failures since the last success.
    """

    t: float
    evidence: Mapping[str, MassFunction]
    fused: MassFunction
    conflict: float
    decision: str | None
    decided_set: tuple[str, ...] | None
    yaw_mean: float
    pitch_mean: float
    translation_speed_mean: float
    rotation_speed_mean: float
    face_samples: int
    no_face_s: float
    idle_s: float
    fast_wrong: int
    failures: int


class AffectEstimator:
    """Stateful affect estimation: `update` per cue sample, `add_event` per session event.

    Parameters
    ----------
    config
        The ``[affect]`` section (defaults if None).
    """

    def __init__(self, config: AffectConfig | None = None) -> None:
        self._config = config if config is not None else AffectConfig()
        self.reset()

    @property
    def config(self) -> AffectConfig:
        return self._config

    def reset(self) -> None:
        """Forget every sample and event."""
        self._window: deque[tuple[float, float, float, float, float]] = deque()
        self._sums = [0.0, 0.0, 0.0, 0.0]
        self._drops = 0
        self._t_last: float | None = None
        self._t_first: float | None = None
        self._t_face: float | None = None
        self._t_smile: float | None = None
        self._t_au4: float | None = None
        self._events: list[SessionEvent] = []
        self._event_t: list[float] = []

    def add_event(self, event: SessionEvent) -> None:
        """Add a session event; it counts from the first `update` at or after its ``t``."""
        if not isinstance(event, SessionEvent):
            raise AffectError(f"add_event: expected a SessionEvent; got {type(event).__name__}")
        i = bisect.bisect_right(self._event_t, event.t)
        self._events.insert(i, event)
        self._event_t.insert(i, event.t)

    def update(self, sample: CueSample) -> AffectResult:
        """Take one cue sample (time non-decreasing) and return the fused estimate at its time."""
        cfg = self._config
        t = sample.t
        if self._t_last is not None and t < self._t_last:
            raise AffectError(f"CueSample.t: expected a time >= the previous sample's ({self._t_last!r} s); "
                              f"got {t!r}")
        if self._t_first is None:
            self._t_first = t
        self._t_last = t
        if sample.face_found:
            self._t_face = t
            if sample.smile:
                self._t_smile = t
            if sample.au4:
                self._t_au4 = t
            self._push((t, sample.yaw, sample.pitch, sample.translation_speed, sample.rotation_speed))
        self._drop_before(t - cfg.window_s)
        n = len(self._window)
        means = [s / n for s in self._sums] if n else [math.nan] * 4
        yaw_m, pitch_m, vt_m, vr_m = means

        smile_on = self._t_smile is not None and t - self._t_smile <= cfg.smile_hold_s
        au4_on = self._t_au4 is not None and t - self._t_au4 <= cfg.au4_hold_s
        no_face_s = 0.0 if sample.face_found else t - (self._t_face if self._t_face is not None else self._t_first)
        fast_wrong, failures, idle_s = self._session_counts(t)

        vacuous = MassFunction.vacuous(AFFECT_FRAME)
        s = cfg.session
        evidence = {
            "yaw": yaw_mass(yaw_m, cfg) if n else vacuous,
            "pitch": pitch_mass(pitch_m, cfg) if n else vacuous,
            "speed": speed_mass(vt_m, vr_m, cfg) if n else vacuous,
            "au4": au4_mass(au4_on, cfg),
            "smile": smile_mass(smile_on, cfg),
            "no_smile": absent_expression_mass(DELIGHTED, sample.face_found and not smile_on, cfg),
            "no_au4": absent_expression_mass(CONFUSED, sample.face_found and not au4_on, cfg),
            "no_face": no_face_mass(no_face_s, cfg),
            "fast_wrong": fast_wrong_mass(fast_wrong, s),
            "failures": failures_mass(failures, s),
            "idle": idle_mass(idle_s, s),
            "quiet": quiet_session_mass(fast_wrong == 0 and failures == 0, s),
        }
        try:
            fused = combine([evidence[k] for k in EVIDENCE_NAMES], rule=cfg.fusion)
            k = fused.conflict
        except TotalConflictError:  # only Dempster's rule: the sources exclude each other
            fused, k = vacuous, 1.0
        a1 = decide(fused, epsilon1=cfg.epsilon1, epsilon2=cfg.epsilon2)
        decided = AFFECT_FRAME.names_of(a1) if a1 is not None else None
        return AffectResult(
            t=t, evidence=MappingProxyType(evidence), fused=fused, conflict=k,
            decision=decided[0] if decided is not None and len(decided) == 1 else None,
            decided_set=decided, yaw_mean=yaw_m, pitch_mean=pitch_m, translation_speed_mean=vt_m,
            rotation_speed_mean=vr_m, face_samples=n, no_face_s=no_face_s, idle_s=idle_s,
            fast_wrong=fast_wrong, failures=failures,
        )

    def _push(self, item: tuple[float, float, float, float, float]) -> None:
        self._window.append(item)
        for i in range(4):
            self._sums[i] += item[i + 1]

    def _drop_before(self, t_min: float) -> None:
        """Drop samples at or before ``t_min`` from the window and from the running sums."""
        w = self._window
        while w and w[0][0] <= t_min:
            item = w.popleft()
            for i in range(4):
                self._sums[i] -= item[i + 1]
            self._drops += 1
        if self._drops > max(len(w), 32) or not w:
            # re-sum once per window's worth of drops (amortised O(1)): subtracting floats for
            # hours would let the running sums drift
            self._sums = [math.fsum(x[i + 1] for x in w) for i in range(4)]
            self._drops = 0

    def _session_counts(self, t: float) -> tuple[int, int, float]:
        """(fast wrong answers in the window, consecutive failures, idle time) at time ``t``."""
        s = self._config.session
        hi = bisect.bisect_right(self._event_t, t)
        lo = bisect.bisect_left(self._event_t, t - s.window_s)
        # keep the newest event at or before t even when it is older than the window: it says
        # whether the student is idle
        keep = min(lo, hi - 1) if hi > 0 else lo
        if keep > 0:
            del self._events[:keep]
            del self._event_t[:keep]
            hi -= keep
            lo -= keep
        recent = self._events[lo:hi]
        fast_wrong = sum(1 for e in recent if e.kind == "answer" and e.correct is False
                         and e.duration_s is not None and e.duration_s < s.fast_answer_s)
        failures = 0
        for e in reversed(recent):
            if e.is_success:
                break
            if e.kind == "attempt_failed" or (e.kind == "answer" and e.correct is False
                                              and e.duration_s is not None and e.duration_s >= s.fast_answer_s):
                failures += 1
        idle_s = 0.0
        if hi > 0:
            last = self._events[hi - 1]
            if last.kind == "idle" and last.duration_s is not None:
                idle_s = last.duration_s + (t - last.t)
        return fast_wrong, failures, idle_s
