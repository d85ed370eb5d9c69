"""Student affect (thesis §4.6): the evidence models, the estimator, session events, the [affect] config."""

from __future__ import annotations

import io
import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from labdrone.config_reader import LabConfigError, TableReader
from labdrone.estimation.affect import (
    EVIDENCE_NAMES,
    AffectError,
    AffectEstimator,
    CueSample,
)
from labdrone.estimation.affect_models import (
    ACTIVE,
    AFFECT_FRAME,
    BORED,
    CONFUSED,
    DELIGHTED,
    FLOW,
    FRUSTRATED,
    au4_mass,
    fast_wrong_mass,
    idle_mass,
    pitch_mass,
    smile_mass,
    speed_mass,
    yaw_mass,
)
from labdrone.estimation.session_events import (
    SessionEvent,
    SessionEventError,
    load_session_events,
    read_session_events,
)
from labdrone.lab.affect import AffectConfig, SessionEvidenceConfig, parse_affect

# The models are a few products and sums of the config's decimals: 1e-12 is rounding only.
ATOL = 1e-12
D = math.radians
OMEGA = AFFECT_FRAME.omega
THESIS = AffectConfig.thesis()
RATE_HZ = 10.0  # cue samples per second in the sequences below (the estimator is rate-agnostic)


def still(t: float, *, yaw_deg: float = 0.0, pitch_deg: float = 0.0, **cues) -> CueSample:
    return CueSample(t=t, face_found=True, yaw=D(yaw_deg), pitch=D(pitch_deg), **cues)


def run(est: AffectEstimator, t0: float, t1: float, make) -> list:
    """Feed samples at RATE_HZ for t in [t0, t1); ``make(t)`` builds each sample."""
    n = round((t1 - t0) * RATE_HZ)
    return [est.update(make(t0 + i / RATE_HZ)) for i in range(n)]


# --------------------------------------------------------------------------------------------
# Evidence models (eq. 4.12-4.20)
# --------------------------------------------------------------------------------------------


def test_facing_the_screen_without_speed_gives_the_largest_flow_mass():
    """Thesis models: yaw 0 and pitch 0 give flow its maximum 1 − γ, and no speed gives a vacuous speed evidence."""
    g = THESIS.gamma
    assert yaw_mass(0.0, THESIS)[FLOW] == pytest.approx(1.0 - g, abs=ATOL)
    assert yaw_mass(0.0, THESIS)[OMEGA] == pytest.approx(g, abs=ATOL)
    assert pitch_mass(THESIS.theta_thresh, THESIS)[FLOW] == pytest.approx(1.0 - g, abs=ATOL)
    for psi in np.linspace(-THESIS.psi_max, THESIS.psi_max, 41):
        assert yaw_mass(psi, THESIS)[FLOW] <= 1.0 - g + ATOL
    assert speed_mass(0.0, 0.0, THESIS)[OMEGA] == 1.0


def test_yaw_mass_thresholds_and_saturates_eq_4_13():
    """Eq. 4.12-4.13: flat below Ψ_min, linear in |Ψ| up to Ψ_max, saturated above, same on both sides."""
    c, g = THESIS, THESIS.gamma
    below = yaw_mass(D(c.psi_min_deg - 1.0), c)
    assert below[FLOW] == pytest.approx(1.0 - g, abs=ATOL)
    mid = yaw_mass(-D(30.0), c)  # looking to the other side: our |Ψ| reading
    assert mid[BORED] == pytest.approx((1.0 - g) * 30.0 / c.psi_max_deg, abs=ATOL)
    assert mid[FLOW] == pytest.approx((1.0 - g) * (1.0 - 30.0 / c.psi_max_deg), abs=ATOL)
    far = yaw_mass(D(80.0), c)
    assert far[BORED] == pytest.approx(1.0 - g, abs=ATOL) and far[FLOW] == pytest.approx(0.0, abs=ATOL)


def test_pitch_looking_up_moves_flow_to_bored_eq_4_16():
    """Looking fully up (Θ <= −Θ_max): flow 0, Ω γ/2, bored 1 − γ/2; continuous at Θ_Thresh (our reading)."""
    c, g = THESIS, THESIS.gamma
    up = pitch_mass(-D(c.theta_max_deg + 10.0), c)
    assert up[FLOW] == pytest.approx(0.0, abs=ATOL)
    assert up[OMEGA] == pytest.approx(g / 2.0, abs=ATOL)
    assert up[BORED] == pytest.approx(1.0 - g / 2.0, abs=ATOL)
    just_up = pitch_mass(c.theta_thresh - 1e-9, c)
    at = pitch_mass(c.theta_thresh, c)
    assert just_up.allclose(at, atol=1e-8)
    half = pitch_mass(0.5 * (c.theta_thresh - c.theta_max), c)  # halfway to the clip
    assert half[FLOW] == pytest.approx((1.0 - g) * 0.5, abs=ATOL)
    assert half[OMEGA] == pytest.approx(g * 0.75, abs=ATOL)


def test_pitch_looking_down_moves_flow_to_omega_eq_4_16():
    """Looking fully down: m(Ω) = γ + γ/4 and flow takes the rest; no bored mass."""
    c, g = THESIS, THESIS.gamma
    down = pitch_mass(D(c.theta_max_deg + 20.0), c)
    assert down[OMEGA] == pytest.approx(1.25 * g, abs=ATOL)
    assert down[FLOW] == pytest.approx(1.0 - 1.25 * g, abs=ATOL)
    assert down[BORED] == 0.0


def test_speed_mass_uses_saturated_speeds_eq_4_17():
    """V uses S(V): a very fast head gives m(H3∪H4∪H5) = 1, m(Ω) = 0 (never negative); half V_r,max gives 0.5."""
    c = THESIS
    fast = speed_mass(10.0 * c.vt_max, 0.0, c)
    assert fast[ACTIVE] == pytest.approx(1.0, abs=ATOL) and fast[OMEGA] == pytest.approx(0.0, abs=ATOL)
    half = speed_mass(0.1 * c.vt_max, 0.5 * c.vr_max, c)
    assert half[ACTIVE] == pytest.approx(0.5, abs=ATOL)


def test_expression_masses_eq_4_19_4_20():
    """A held AU4 gives m(confused) = 1 − γ, a held smile m(delighted) = 1 − γ; not held, both are vacuous."""
    c = AffectConfig(au4_gamma=0.3, smile_gamma=0.1)
    assert au4_mass(True, c)[CONFUSED] == pytest.approx(0.7, abs=ATOL)
    assert smile_mass(True, c)[DELIGHTED] == pytest.approx(0.9, abs=ATOL)
    assert au4_mass(False, c)[OMEGA] == 1.0 and smile_mass(False, c)[OMEGA] == 1.0


def test_session_masses_ramp_and_saturate():
    """Fast wrong answers ramp m(frustrated) to 1 − γ at fast_wrong_count; idle ramps m(bored) between its bounds."""
    s = SessionEvidenceConfig(gamma=0.2, fast_wrong_count=4, idle_min_s=60.0, idle_max_s=180.0)
    assert fast_wrong_mass(1, s)[FRUSTRATED] == pytest.approx(0.2, abs=ATOL)
    assert fast_wrong_mass(9, s)[FRUSTRATED] == pytest.approx(0.8, abs=ATOL)
    assert idle_mass(30.0, s)[OMEGA] == 1.0
    assert idle_mass(120.0, s)[BORED] == pytest.approx(0.4, abs=ATOL)
    assert idle_mass(1000.0, s)[BORED] == pytest.approx(0.8, abs=ATOL)


# --------------------------------------------------------------------------------------------
# The estimator
# --------------------------------------------------------------------------------------------


def test_long_look_away_gives_bored_after_the_window():
    """Facing the screen gives flow; 30 s looking 40° aside and up gives bored, not at once (window latency)."""
    est = AffectEstimator()
    face = run(est, 0.0, 20.0, lambda t: still(t))
    assert all(r.decision == "flow" for r in face)
    away = run(est, 20.0, 50.0, lambda t: still(t, yaw_deg=40.0, pitch_deg=-28.0))
    assert away[5].decision == "flow"  # half a second later the window mean is still near 0
    assert all(r.decision == "bored" for r in away[-200:])
    assert away[-1].yaw_mean == pytest.approx(D(40.0), abs=1e-9)
    assert away[-1].pitch_mean == pytest.approx(D(-28.0), abs=1e-9)


def test_looking_aside_with_the_head_level_is_a_conflict():
    """As printed, a level pitch says flow while a 50° yaw says bored: Yager leaves the conflict on Ω, no decision."""
    est = AffectEstimator()
    r = run(est, 0.0, 30.0, lambda t: still(t, yaw_deg=50.0))[-1]
    assert r.evidence["yaw"][BORED] == pytest.approx(1.0 - est.config.yaw_gamma, abs=ATOL)
    assert r.evidence["pitch"][BORED] == 0.0
    assert r.conflict > 0.5 and r.decision is None


def test_a_short_glance_away_keeps_flow():
    """A 2-s glance at 40° inside a 10-s window keeps the mean below Ψ_min: the decision stays flow (§4.6.1)."""
    est = AffectEstimator()
    out = run(est, 0.0, 20.0, lambda t: still(t, yaw_deg=40.0 if 10.0 <= t < 12.0 else 0.0))
    assert all(r.decision == "flow" for r in out)


def test_smile_gives_delight_then_decays_after_the_hold():
    """One smiling frame facing the screen gives delighted for smile_hold_s, then the smile evidence is vacuous again."""
    cfg = AffectConfig(smile_hold_s=4.0)
    est = AffectEstimator(cfg)
    run(est, 0.0, 10.0, lambda t: still(t))
    smiling = run(est, 10.0, 20.0, lambda t: still(t, smile=abs(t - 10.0) < 1e-9))
    held = [r for r in smiling if r.t <= 14.0 + 1e-9]
    after = [r for r in smiling if r.t > 14.0 + 1e-9]
    assert all(r.decision == "delighted" for r in held)
    assert held[0].evidence["smile"][DELIGHTED] == pytest.approx(1.0 - cfg.smile_gamma, abs=ATOL)
    assert all(r.evidence["smile"][OMEGA] == 1.0 for r in after)
    assert all(r.decision == "flow" for r in after)


def test_look_away_with_smile_is_conflict_and_no_decision_under_yager():
    """Looking away and up with a smile: Yager puts the conflict on Ω (m(Ω) > 0.5, no decision); Dempster says bored."""
    def sequence(est):
        run(est, 0.0, 30.0, lambda t: still(t, yaw_deg=40.0, pitch_deg=-28.0))
        return est.update(still(30.0, yaw_deg=40.0, pitch_deg=-28.0, smile=True))

    y = sequence(AffectEstimator(AffectConfig(fusion="yager")))
    assert y.fused[OMEGA] > 0.5 and y.conflict > 0.5
    assert y.fused[OMEGA] == pytest.approx(y.conflict + 0.0, abs=0.05)  # Ω is almost all conflict
    assert y.decision is None
    d = sequence(AffectEstimator(AffectConfig(fusion="dempster")))
    assert d.decision == "bored" and d.fused[0] == 0.0


def test_estimator_epsilons_gate_the_decision():
    """Eq. 4.21 in the estimator: a margin ε1 above flow's or an ε2 below its m(Ω) leaves no decision."""
    base = AffectEstimator().update(still(0.0))
    assert base.decision == "flow"
    masses = sorted(base.fused.masses[1:OMEGA], reverse=True)
    margin, omega = masses[0] - masses[1], base.fused[OMEGA]
    assert AffectEstimator(AffectConfig(epsilon1=margin + 0.01)).update(still(0.0)).decision is None
    assert AffectEstimator(AffectConfig(epsilon1=margin - 0.01)).update(still(0.0)).decision == "flow"
    assert AffectEstimator(AffectConfig(epsilon2=omega)).update(still(0.0)).decision is None


def test_no_face_turns_pose_vacuous_and_then_says_bored():
    """Without a face: after no_face_s the no-face evidence says bored; once the window is empty the pose is vacuous."""
    cfg = AffectConfig(window_s=8.0, no_face_s=3.0)
    est = AffectEstimator(cfg)
    run(est, 0.0, 10.0, lambda t: still(t))
    gone = run(est, 10.0, 30.0, lambda t: CueSample(t=t, face_found=False))
    early = [r for r in gone if r.t < 12.9]
    late = [r for r in gone if r.t > 18.5]
    assert all(r.evidence["no_face"][OMEGA] == 1.0 for r in early)
    assert all(r.evidence["no_face"][BORED] == pytest.approx(1.0 - cfg.no_face_gamma, abs=ATOL) for r in late)
    assert all(r.evidence["yaw"][OMEGA] == 1.0 and math.isnan(r.yaw_mean) for r in late)
    assert late[-1].decision == "bored" and late[-1].no_face_s == pytest.approx(20.0, abs=1e-9)  # last face at 9.9 s


def test_failed_attempts_say_frustrated_or_confused_with_the_face():
    """Three failed attempts while facing the screen: frustrated; with lowered brows: confused; a success resets."""
    def decide_after(events, **cues):
        est = AffectEstimator()
        for e in events:
            est.add_event(e)
        return run(est, 0.0, 10.0, lambda t: still(t, **cues))[-1]

    fails = [SessionEvent(t=1.0 + i, kind="attempt_failed") for i in range(3)]
    r = decide_after(fails)
    assert r.failures == 3 and r.decision == "frustrated"
    assert decide_after(fails, au4=True).decision == "confused"
    r = decide_after(fails + [SessionEvent(t=5.0, kind="attempt_succeeded")])
    assert r.failures == 0 and r.decision == "flow"


def test_fast_wrong_answers_say_frustrated_and_leave_the_window():
    """Three answers wrong in 2 s: frustrated; after the session window they no longer count."""
    cfg = AffectConfig(session=SessionEvidenceConfig(window_s=20.0))
    est = AffectEstimator(cfg)
    for i in range(3):
        est.add_event(SessionEvent(t=1.0 + i, kind="answer", correct=False, duration_s=2.0))
    est.add_event(SessionEvent(t=4.0, kind="answer", correct=False, duration_s=30.0))  # slow: a failure, not fast
    out = run(est, 0.0, 40.0, lambda t: still(t))
    at_10 = next(r for r in out if r.t >= 10.0)
    assert at_10.fast_wrong == 3 and at_10.failures == 1 and at_10.decision == "frustrated"
    assert out[-1].fast_wrong == 0 and out[-1].decision == "flow"


def test_idle_events_grow_until_activity():
    """An idle event's time grows with the clock until an activity event ends it."""
    est = AffectEstimator()
    est.add_event(SessionEvent(t=2.0, kind="idle", duration_s=100.0))
    est.add_event(SessionEvent(t=30.0, kind="activity"))
    out = run(est, 0.0, 35.0, lambda t: CueSample(t=t, face_found=False))
    at_20 = next(r for r in out if r.t >= 20.0)
    assert at_20.idle_s == pytest.approx(118.0, abs=1e-9)
    assert at_20.evidence["idle"][BORED] > 0.0
    assert out[-1].idle_s == 0.0 and out[-1].evidence["idle"][OMEGA] == 1.0


def test_dempster_total_conflict_gives_vacuous_no_decision():
    """Under Dempster, certain smile and certain AU4 exclude each other: fused vacuous, conflict 1, no decision."""
    cfg = AffectConfig(fusion="dempster", gamma=0.0)
    r = AffectEstimator(cfg).update(still(0.0, smile=True, au4=True))
    assert r.conflict == 1.0 and r.fused[OMEGA] == 1.0 and r.decision is None


def test_every_result_carries_every_evidence():
    """Each result names the same evidences, in EVIDENCE_NAMES order, each a mass function on the affect frame."""
    r = AffectEstimator().update(CueSample(t=0.0, face_found=False))
    assert tuple(r.evidence) == EVIDENCE_NAMES
    assert all(m.frame == AFFECT_FRAME for m in r.evidence.values())
    with pytest.raises(TypeError):
        r.evidence["yaw"] = r.fused  # type: ignore[index]


def test_bad_samples_and_time_going_back_are_refused():
    """A negative speed, a non-finite angle and a sample older than the previous one raise AffectError naming the field."""
    with pytest.raises(AffectError, match=r"rotation_speed: expected a speed >= 0"):
        CueSample(t=0.0, face_found=True, rotation_speed=-1.0)
    with pytest.raises(AffectError, match=r"CueSample.yaw: expected a finite number; got nan"):
        CueSample(t=0.0, face_found=True, yaw=math.nan)
    with pytest.raises(AffectError, match=r"CueSample.smile: expected True or False; got 1"):
        CueSample(t=0.0, face_found=True, smile=1)  # type: ignore[arg-type]
    s = CueSample(t=np.float32(1.5), face_found=np.bool_(True), yaw=np.float64(0.1))  # type: ignore[arg-type]
    assert type(s.t) is float and s.t == 1.5 and s.face_found is True
    est = AffectEstimator()
    est.update(still(5.0))
    with pytest.raises(AffectError, match=r"CueSample.t: expected a time >= the previous sample's \(5.0 s\); got 4.0"):
        est.update(still(4.0))


def test_thesis_models_never_decide_delight_for_a_student_facing_the_screen():
    """With the thesis' facing mass on flow only, facing + smile conflicts: m(delighted) <= γ_yaw γ_pitch, no decision."""
    est = AffectEstimator(THESIS)
    run(est, 0.0, 20.0, lambda t: still(t))
    r = est.update(still(20.0, smile=True))
    assert r.fused[DELIGHTED] <= THESIS.yaw_gamma * THESIS.pitch_gamma * 1.25 + ATOL  # pitch Ω <= 1.25 γ
    assert r.decision is None


def scenario_4_6_2(t: float, rng: np.random.Generator) -> CueSample:
    """The §4.6.2 video at cue level: facing until 70 s, away and up (false smile at 78 s) until
    115 s, facing again, real smile at 125 s; head-pose noise 3° (the landmark + PnP accuracy)."""
    away = 70.0 <= t < 115.0
    return CueSample(
        t=t, face_found=True, yaw=D(40.0 if away else 0.0) + rng.normal(0.0, D(3.0)),
        pitch=D(-28.0 if away else 0.0) + rng.normal(0.0, D(3.0)),
        translation_speed=abs(rng.normal(0.01, 0.005)), rotation_speed=abs(rng.normal(D(3.0), D(1.0))),
        smile=78.0 <= t < 79.0 or 125.0 <= t < 126.0,
    )


def test_replay_of_the_4_6_2_scenario_gives_the_thesis_timeline():
    """§4.6.2 replay: flow on [0, 70], no decision through the false smile, bored, delighted at 125 s, flow again."""
    rng = np.random.default_rng(462)
    est = AffectEstimator()
    out = run(est, 0.0, 140.0, lambda t: scenario_4_6_2(t, rng))

    def decisions(t0: float, t1: float) -> set:
        return {r.decision for r in out if t0 <= r.t <= t1}

    assert decisions(0.0, 70.0) == {"flow"}
    assert decisions(78.0, 83.5) == {None}  # the false smile while looking away: conflict, §4.6.2
    assert all(r.fused[OMEGA] > 0.5 for r in out if 78.0 <= r.t < 79.0)
    assert decisions(90.0, 114.0) == {"bored"}
    assert decisions(123.0, 124.9) == {"flow"}
    assert decisions(125.0, 129.9) == {"delighted"}
    assert decisions(132.0, 140.0) == {"flow"}


# --------------------------------------------------------------------------------------------
# Session events
# --------------------------------------------------------------------------------------------

GOOD_AND_BAD = """\
{"t": 12.5, "event": "answer", "correct": false, "duration_s": 2.1}
{"t": 13, "event": "attempt_failed", "task": "rc-filter"}

not json
{"t": 14, "event": "answer", "correct": 1, "duration_s": 3}
{"t": 15, "event": "dance"}
{"t": -1, "event": "activity"}
{"t": 16, "event": "idle"}
{"t": 17, "event": "activity", "mood": "happy"}
[1, 2]
{"t": 18, "event": "idle", "duration_s": 75}
"""


def test_session_event_reader_keeps_good_lines_and_reports_bad_ones_by_number():
    """Good lines become events; each bad line is reported with its number and reason; blank lines are skipped."""
    log = read_session_events(io.StringIO(GOOD_AND_BAD))
    assert [(e.t, e.kind) for e in log.events] == [(12.5, "answer"), (13.0, "attempt_failed"), (18.0, "idle")]
    assert log.events[0].correct is False and log.events[0].duration_s == 2.1
    assert log.events[1].task == "rc-filter" and log.events[2].duration_s == 75.0
    bad = {b.line_number: b.reason for b in log.bad_lines}
    assert sorted(bad) == [4, 5, 6, 7, 8, 9, 10]
    assert bad[4].startswith("not JSON")
    assert "correct: expected true or false" in bad[5]
    assert "event: expected one of answer" in bad[6]
    assert "t: expected a finite number of seconds >= 0; got -1" in bad[7]
    assert "duration_s: missing" in bad[8]
    assert "mood: unknown key" in bad[9]
    assert "expected a JSON object" in bad[10]
    assert log.n_bad == 7 and "line 6:" in log.report()


def test_session_events_load_from_a_file_and_name_a_missing_one(tmp_path: Path):
    """load_session_events reads a file; a missing file is a SessionEventError naming it."""
    p = tmp_path / "session.jsonl"
    p.write_text('{"t": 1, "event": "activity"}\n{"t": 2, "event": "attempt_succeeded"}\n', encoding="utf-8")
    log = load_session_events(p)
    assert [e.kind for e in log.events] == ["activity", "attempt_succeeded"] and log.n_bad == 0
    with pytest.raises(SessionEventError, match=r"nope\.jsonl: cannot read"):
        load_session_events(tmp_path / "nope.jsonl")
    with pytest.raises(SessionEventError, match=r"duration_s: expected no value"):
        SessionEvent(t=1.0, kind="activity", duration_s=3.0)


# --------------------------------------------------------------------------------------------
# [affect] configuration
# --------------------------------------------------------------------------------------------


def reader(table: dict) -> TableReader:
    return TableReader(table, file=Path("/labs/lab.toml"), path="affect")


def test_parse_affect_refuses_a_wrong_typed_key_naming_it():
    """A string for psi_min_deg is refused: the message names the file, affect.psi_min_deg, expected and got."""
    with pytest.raises(LabConfigError, match=r"/labs/lab\.toml: affect\.psi_min_deg: expected a number.*got '10'"):
        parse_affect(reader({"psi_min_deg": "10"}))
    with pytest.raises(LabConfigError, match=r"affect\.session\.failures_count: expected an integer"):
        parse_affect(reader({"session": {"failures_count": 2.5}}))


def test_parse_affect_refuses_unknown_keys_and_inconsistent_pairs():
    """A typo, Ψ_max below Ψ_min, a window outside the thesis' 3-20 s and an unknown state are refused."""
    with pytest.raises(LabConfigError, match=r"affect\.psi_mni_deg: unknown key"):
        parse_affect(reader({"psi_mni_deg": 10.0}))
    with pytest.raises(LabConfigError, match=r"affect\.psi_max_deg: expected an angle above psi_min_deg \(20\.0\)"):
        parse_affect(reader({"psi_min_deg": 20.0, "psi_max_deg": 10.0}))
    with pytest.raises(LabConfigError, match=r"affect\.window_s: expected a number in \[3\.0, 20\.0\]"):
        parse_affect(reader({"window_s": 30.0}))
    with pytest.raises(LabConfigError, match=r"affect\.facing_states: expected comma-separated states"):
        parse_affect(reader({"facing_states": "flow, happy"}))
    with pytest.raises(LabConfigError, match=r"affect\.fusion: expected one of 'yager', 'dempster'"):
        parse_affect(reader({"fusion": "average"}))


def test_parse_affect_reads_every_field_and_converts_degrees():
    """Every AffectConfig field is read from its key (none silently left at its default); degrees become radians."""
    defaults = AffectConfig()
    table = {
        "window_s": 12.0, "gamma": 0.3, "yaw_gamma": 0.25, "pitch_gamma": 0.35, "au4_gamma": 0.15,
        "smile_gamma": 0.05, "psi_min_deg": 12.0, "psi_max_deg": 50.0, "theta_max_deg": 35.0,
        "theta_thresh_deg": -8.0, "vt_max_m_s": 0.2, "vr_max_deg_s": 45.0, "smile_hold_s": 6.0,
        "au4_hold_s": 7.0, "epsilon1": 0.25, "epsilon2": 0.35, "fusion": "dempster",
        "facing_states": "flow, confused", "expression_absent_gamma": 0.4, "no_face_s": 8.0,
        "no_face_gamma": 0.5,
        "session": {"window_s": 90.0, "gamma": 0.1, "fast_answer_s": 4.0, "fast_wrong_count": 5,
                    "failures_count": 4, "idle_min_s": 30.0, "idle_max_s": 200.0, "quiet_gamma": 0.6},
    }
    c = parse_affect(reader(table))
    for f in fields(AffectConfig):
        if f.name != "session":
            assert getattr(c, f.name) != getattr(defaults, f.name), f.name
    for f in fields(SessionEvidenceConfig):
        assert getattr(c.session, f.name) != getattr(defaults.session, f.name), f.name
    assert c.facing_states == ("flow", "confused")
    assert c.psi_min == pytest.approx(D(12.0), abs=ATOL) and c.vr_max == pytest.approx(D(45.0), abs=ATOL)
    assert parse_affect(reader({"gamma": 0.3})).smile_gamma == 0.3  # the single γ unless overridden
    assert parse_affect(reader({})) == defaults
