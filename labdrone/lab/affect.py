"""The ``[affect]`` section of the lab description: every parameter of the student-affect evidence.

Thesis §4.6 models five evidences (mean yaw eq. 4.12-4.13, mean pitch eq. 4.14-4.16, head speed
eq. 4.17-4.18, AU4 eq. 4.19, smile eq. 4.20), fuses them with Yager's rule and decides with
eq. 4.21. The thesis gives the averaging window ("t is a parameter between 3 and 20 seconds") but no
value for the other parameters; the defaults below are ours, each with its reason. The session-event
evidence (``[affect.session]``) goes beyond the thesis (its §4.6 and conclusion: frustration shows in
how the student uses the lab, not on the face).

Units: TOML keys carry their unit (``psi_min_deg``, ``vr_max_deg_s``, ``window_s``); the dataclass
fields keep the key names, and properties give the radian / SI values the estimator uses
(``psi_min``, ``vr_max``), as in `labdrone.lab`.

Sign of the pitch: positive when the student looks down, negative when looking up (the thesis'
sign: "Θ_mean < Θ_Thresh corresponds to the part where the student is looking up").

`parse_affect` reads the table through a `TableReader` (so a wrong type, a bound or an unknown key
is refused with file, dotted key, expected and got); an absent ``[affect]`` table gives the
defaults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from labdrone.config_reader import TableReader

__all__ = [
    "AFFECT_STATES",
    "FUSION_RULES",
    "GAMMA_OVERRIDES",
    "AffectConfigError",
    "SessionEvidenceConfig",
    "AffectConfig",
    "parse_affect",
]

AFFECT_STATES = ("flow", "bored", "frustrated", "confused", "delighted")
"""The frame of §4.6, in hypothesis order H1..H5 (bored stands for bored/distracted)."""

FUSION_RULES = ("yager", "dempster")

GAMMA_OVERRIDES = ("yaw_gamma", "pitch_gamma", "au4_gamma", "smile_gamma")


class AffectConfigError(ValueError):
    """An inconsistent affect configuration: ``key`` (a field name), ``expected``, ``got``."""

    def __init__(self, key: str, expected: str, got: object) -> None:
        super().__init__(f"affect.{key}: expected {expected}; got {got!r}")
        self.key = key
        self.expected = expected
        self.got = got


@dataclass(frozen=True)
class SessionEvidenceConfig:
    """The lab session's own events as evidence (``[affect.session]``; beyond the thesis).

    - Fast wrong answers (an ``answer`` event, ``correct`` false, ``duration_s`` below
      ``fast_answer_s``) within the last ``window_s``: m(frustrated) = (1 − gamma) min(n /
      ``fast_wrong_count``, 1) — "answering questions extremely fast ... he is frustrated and is
      trying to game the system" (thesis, conclusion).
    - Consecutive failures (``attempt_failed`` events and slower wrong answers, since the last
      success, within ``window_s``): m(frustrated ∪ confused) = (1 − gamma) min(n /
      ``failures_count``, 1).
    - Idle (an ``idle`` event's ``duration_s`` plus the time since it, until the next activity):
      m(bored) = (1 − gamma) clip((idle − ``idle_min_s``) / (``idle_max_s`` − ``idle_min_s``), 0, 1).
    - Quiet (no fast wrong answer and no failure in the window, including a lab server that sends
      no events at all): m(Ω \\ {frustrated}) = 1 − ``quiet_gamma``. The thesis decides flow for a
      student facing the screen although it cannot see frustration; this is that assumption made
      explicit, and withdrawn as soon as the session shows a sign of frustration. 1.0 turns it off.

    Defaults: a two-minute memory (a lab step takes minutes); five seconds is too short to read a
    question and compute an answer; three repetitions make a pattern; a minute without touching
    the lab starts to say "away", five minutes say it fully.
    """

    window_s: float = 120.0
    gamma: float = 0.2
    fast_answer_s: float = 5.0
    fast_wrong_count: int = 3
    failures_count: int = 3
    idle_min_s: float = 60.0
    idle_max_s: float = 300.0
    quiet_gamma: float = 0.2

    def __post_init__(self) -> None:
        _check_range("session.window_s", self.window_s, 1.0, 3600.0)
        _check_range("session.gamma", self.gamma, 0.0, 1.0)
        _check_range("session.quiet_gamma", self.quiet_gamma, 0.0, 1.0)
        _check_range("session.fast_answer_s", self.fast_answer_s, 0.0, 600.0)
        for key in ("fast_wrong_count", "failures_count"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100:
                raise AffectConfigError(f"session.{key}", "an integer in [1, 100]", v)
        _check_range("session.idle_min_s", self.idle_min_s, 0.0, 86400.0)
        _check_range("session.idle_max_s", self.idle_max_s, 0.0, 86400.0)
        if not self.idle_max_s > self.idle_min_s:
            raise AffectConfigError("session.idle_max_s", f"a duration above idle_min_s ({self.idle_min_s})",
                                    self.idle_max_s)


@dataclass(frozen=True)
class AffectConfig:
    """Parameters of the affect evidences (thesis §4.6), their fusion and the decision (eq. 4.21).

    Window and pose (eq. 4.12-4.16):

    - ``window_s``: the averaging window t of the pose and speed signals (thesis: 3 to 20 s; 10 s
      lets a student glance away for a few seconds, "thinking about the given task", without
      losing the flow evidence).
    - ``gamma``: γ, the mass always left on Ω by the yaw, pitch, AU4 and smile evidences (the
      thesis uses one γ; 0.2, no value given); ``yaw_gamma`` ... ``smile_gamma`` override it per
      evidence (None: γ; a float after construction).
    - ``psi_min_deg`` / ``psi_max_deg``: Ψ_min, Ψ_max of eq. 4.12. Head yaw within 15° is the
      screen (a 24" screen at 60 cm spans about ±24° of gaze, of which the head turns about two
      thirds); 30°, fifteen degrees past the screen's edge, is fully looking away.
    - ``theta_max_deg`` / ``theta_thresh_deg``: Θ_max and Θ_Thresh of eq. 4.14-4.16, against the
      neutral head (the face pipeline's zero of pitch is the head looking at the screen). A head
      raised more than 5° starts the looking-up evidence; 15° (above the screen's top edge,
      where the webcam sits) saturates it.

      Both saturations lie where a frontal-face detector still sees the face. Under Yager's rule
      the yaw and the pitch evidence each put their "facing" mass into conflict with the other's
      "bored", so bored/distracted is decided only when both are nearly saturated: with Ψ_max 45°
      and Θ_max 30° that took a head turned 40° and raised 25° at once, where dlib loses the face
      (on the synthetic student: found in 100 % of the frames at 25° of yaw and 20° up, in
      0-68 % at 30° and 20-25° up), so a student still in view could not be called bored. When
      the head is also turned, the measured pitch is 2-5° less "up" than the truth.
    - ``vt_max_m_s`` / ``vr_max_deg_s``: V_t max, V_r max of eq. 4.17 for the window-mean speeds.
      A seated student's head drifts at a few cm/s; a mean of 10 cm/s or 30°/s over the window
      is a head that "keeps moving".
    - ``smile_hold_s`` / ``au4_hold_s``: how long a detected expression keeps its evidence
      ("the mass function is maintained for a certain time after detection", §4.6.1).

    Decision and fusion:

    - ``epsilon1``, ``epsilon2``: ε1 (margin of A1 over A2) and ε2 (largest m(Ω)) of eq. 4.21.
    - ``fusion``: "yager" (the thesis, §4.6.2) or "dempster".

    Our readings (see docs/thesis.md):

    - ``facing_states``: the set the pose evidences give their "looking at the screen" mass to.
      The thesis gives it to flow alone, and then no smile, lowered brow or session event can
      ever be decided while the student faces the screen (m(delighted) ≤ γ_yaw γ_pitch under any
      conjunctive rule). Default: every state but bored/distracted — looking at the screen says
      "working on the lab", in flow, frustrated, confused or delighted — and the other evidences
      pick among them. ``("flow",)`` is the thesis.
    - ``expression_absent_gamma``: while the face is seen with no smile (no lowered brow), a simple
      support m(Ω \\ {delighted}) = 1 − this (resp. Ω \\ {confused}); with the session's "quiet"
      evidence (`SessionEvidenceConfig.quiet_gamma`) this is what singles flow out of the facing
      set. 1.0 turns it off (the thesis).
    - ``no_face_s`` / ``no_face_gamma``: no face for ``no_face_s`` gives m(bored) = 1 −
      ``no_face_gamma`` (a student away from the webcam is not working); the pose evidences are
      vacuous while the window holds no face.
    """

    window_s: float = 10.0
    gamma: float = 0.2
    yaw_gamma: float | None = None
    pitch_gamma: float | None = None
    au4_gamma: float | None = None
    smile_gamma: float | None = None
    psi_min_deg: float = 15.0
    psi_max_deg: float = 30.0
    theta_max_deg: float = 15.0
    theta_thresh_deg: float = -5.0
    vt_max_m_s: float = 0.10
    vr_max_deg_s: float = 30.0
    smile_hold_s: float = 5.0
    au4_hold_s: float = 5.0
    epsilon1: float = 0.2
    epsilon2: float = 0.3
    fusion: str = "yager"
    facing_states: tuple[str, ...] = ("flow", "frustrated", "confused", "delighted")
    expression_absent_gamma: float = 0.2
    no_face_s: float = 5.0
    no_face_gamma: float = 0.3
    session: SessionEvidenceConfig = field(default_factory=SessionEvidenceConfig)

    def __post_init__(self) -> None:
        _check_range("gamma", self.gamma, 0.0, 1.0)
        for key in GAMMA_OVERRIDES:
            if getattr(self, key) is None:  # the thesis' single γ unless overridden
                object.__setattr__(self, key, self.gamma)
        _check_range("window_s", self.window_s, 3.0, 20.0)
        for key in ("gamma", "yaw_gamma", "pitch_gamma", "au4_gamma", "smile_gamma", "epsilon1", "epsilon2",
                    "expression_absent_gamma", "no_face_gamma"):
            _check_range(key, getattr(self, key), 0.0, 1.0)
        _check_range("psi_min_deg", self.psi_min_deg, 0.0, 90.0)
        _check_range("psi_max_deg", self.psi_max_deg, 0.0, 90.0, lo_open=True)
        if not self.psi_min_deg < self.psi_max_deg:
            raise AffectConfigError("psi_max_deg", f"an angle above psi_min_deg ({self.psi_min_deg})",
                                    self.psi_max_deg)
        _check_range("theta_max_deg", self.theta_max_deg, 0.0, 90.0, lo_open=True)
        if not -self.theta_max_deg < self.theta_thresh_deg < self.theta_max_deg:
            raise AffectConfigError("theta_thresh_deg", f"an angle in (-theta_max_deg, theta_max_deg) = "
                                    f"({-self.theta_max_deg}, {self.theta_max_deg})", self.theta_thresh_deg)
        _check_range("vt_max_m_s", self.vt_max_m_s, 0.0, 10.0, lo_open=True)
        _check_range("vr_max_deg_s", self.vr_max_deg_s, 0.0, 1000.0, lo_open=True)
        _check_range("smile_hold_s", self.smile_hold_s, 0.0, 600.0)
        _check_range("au4_hold_s", self.au4_hold_s, 0.0, 600.0)
        _check_range("no_face_s", self.no_face_s, 0.0, 3600.0)
        if self.fusion not in FUSION_RULES:
            raise AffectConfigError("fusion", f"one of {', '.join(FUSION_RULES)}", self.fusion)
        states = self.facing_states
        if (not isinstance(states, tuple) or not states or any(s not in AFFECT_STATES for s in states)
                or len(set(states)) != len(states) or "bored" in states):
            raise AffectConfigError("facing_states", f"distinct states among {', '.join(AFFECT_STATES)} "
                                    f"without 'bored' (looking at the screen is no evidence of boredom)", states)
        if not isinstance(self.session, SessionEvidenceConfig):
            raise AffectConfigError("session", "a SessionEvidenceConfig", self.session)

    @property
    def psi_min(self) -> float:
        """Ψ_min (rad)."""
        return math.radians(self.psi_min_deg)

    @property
    def psi_max(self) -> float:
        """Ψ_max (rad)."""
        return math.radians(self.psi_max_deg)

    @property
    def theta_max(self) -> float:
        """Θ_max (rad)."""
        return math.radians(self.theta_max_deg)

    @property
    def theta_thresh(self) -> float:
        """Θ_Thresh (rad); negative is above the camera axis (looking up)."""
        return math.radians(self.theta_thresh_deg)

    @property
    def vt_max(self) -> float:
        """V_t max (m/s)."""
        return self.vt_max_m_s

    @property
    def vr_max(self) -> float:
        """V_r max (rad/s)."""
        return math.radians(self.vr_max_deg_s)

    @classmethod
    def thesis(cls, **overrides: object) -> AffectConfig:
        """The models exactly as §4.6 states them: facing mass on flow only, no absence evidence."""
        params: dict[str, object] = {"facing_states": ("flow",), "expression_absent_gamma": 1.0,
                                     "session": SessionEvidenceConfig(quiet_gamma=1.0)}
        params.update(overrides)
        return cls(**params)  # type: ignore[arg-type]


def _check_range(key: str, v: object, lo: float, hi: float, *, lo_open: bool = False) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise AffectConfigError(key, "a number", v)
    if v < lo or v > hi or (lo_open and v == lo):
        raise AffectConfigError(key, f"a number in {'(' if lo_open else '['}{lo}, {hi}]", v)


_FLOAT_BOUNDS: dict[str, tuple[float, float, bool]] = {
    "window_s": (3.0, 20.0, False),
    "psi_min_deg": (0.0, 90.0, False),
    "psi_max_deg": (0.0, 90.0, True),
    "theta_max_deg": (0.0, 90.0, True),
    "theta_thresh_deg": (-90.0, 90.0, False),
    "vt_max_m_s": (0.0, 10.0, True),
    "vr_max_deg_s": (0.0, 1000.0, True),
    "smile_hold_s": (0.0, 600.0, False),
    "au4_hold_s": (0.0, 600.0, False),
    "epsilon1": (0.0, 1.0, False),
    "epsilon2": (0.0, 1.0, False),
    "expression_absent_gamma": (0.0, 1.0, False),
    "no_face_s": (0.0, 3600.0, False),
    "no_face_gamma": (0.0, 1.0, False),
}


def parse_affect(r: TableReader) -> AffectConfig:
    """Read an ``[affect]`` table (possibly empty: the defaults) and refuse unknown keys.

    Raises
    ------
    LabConfigError
        A key of the wrong type or out of its range, an inconsistent pair (``psi_max_deg`` not
        above ``psi_min_deg``, ...), an unknown state in ``facing_states`` or an unknown key; the
        message names the file, the dotted key (``affect.psi_min_deg``), what was expected and
        what came.
    """
    d = AffectConfig()
    values: dict[str, object] = {}
    gamma = r.float("gamma", d.gamma, lo=0.0, hi=1.0)
    values["gamma"] = gamma
    for key in GAMMA_OVERRIDES:
        values[key] = r.float(key, gamma, lo=0.0, hi=1.0)  # the thesis' single γ unless overridden
    for key, (lo, hi, lo_open) in _FLOAT_BOUNDS.items():
        values[key] = r.float(key, getattr(d, key), lo=lo, hi=hi, lo_open=lo_open)
    values["fusion"] = r.str("fusion", d.fusion, choices=FUSION_RULES)
    if r.has("facing_states"):
        values["facing_states"] = _parse_states(r, r.str("facing_states"))
    values["session"] = _parse_session(r.table("session", required=False))
    r.finish()
    try:
        return AffectConfig(**values)  # type: ignore[arg-type]
    except AffectConfigError as exc:  # a relation between keys (psi_max_deg > psi_min_deg, ...)
        raise r.error(exc.key, exc.expected, exc.got) from None


def _parse_states(r: TableReader, text: str) -> tuple[str, ...]:
    """``"flow, confused, delighted"`` → a tuple of state names (a TOML string: the reader has no
    array-of-strings getter)."""
    states = tuple(s.strip() for s in text.split(","))
    expected = (f"comma-separated states among {', '.join(AFFECT_STATES)}, without 'bored', "
                f"each once (e.g. \"flow, confused, delighted\")")
    if any(s not in AFFECT_STATES for s in states) or len(set(states)) != len(states) or "bored" in states:
        raise r.error("facing_states", expected, text)
    return states


def _parse_session(r: TableReader) -> SessionEvidenceConfig:
    d = SessionEvidenceConfig()
    values = {
        "window_s": r.float("window_s", d.window_s, lo=1.0, hi=3600.0),
        "gamma": r.float("gamma", d.gamma, lo=0.0, hi=1.0),
        "fast_answer_s": r.float("fast_answer_s", d.fast_answer_s, lo=0.0, hi=600.0),
        "fast_wrong_count": r.int("fast_wrong_count", d.fast_wrong_count, lo=1, hi=100),
        "failures_count": r.int("failures_count", d.failures_count, lo=1, hi=100),
        "idle_min_s": r.float("idle_min_s", d.idle_min_s, lo=0.0, hi=86400.0),
        "idle_max_s": r.float("idle_max_s", d.idle_max_s, lo=0.0, hi=86400.0),
        "quiet_gamma": r.float("quiet_gamma", d.quiet_gamma, lo=0.0, hi=1.0),
    }
    r.finish()
    try:
        return SessionEvidenceConfig(**values)  # type: ignore[arg-type]
    except AffectConfigError as exc:
        raise r.error(exc.key.removeprefix("session."), exc.expected, exc.got) from None
