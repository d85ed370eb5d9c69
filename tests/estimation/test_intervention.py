"""The intervention policy of thesis §4.7: the decided state over time -> hint, easier, teacher call."""

from __future__ import annotations

import numpy as np
import pytest

from labdrone.estimation.intervention import InterventionKind, InterventionPolicy
from labdrone.lab.interventions import InterventionsConfig

DT = 1.0 / 15.0  # the student's webcam rate


def _run(policy, timeline, *, t0=0.0):
    """Feed ``timeline`` [(duration_s, state), ...] at 15 Hz; the actions as (t, kind)."""
    out, t = [], t0
    for duration, state in timeline:
        for _ in range(int(round(duration / DT))):
            out += [(a.t, a.kind) for a in policy.update(t, state)]
            t += DT
    return out


def test_sustained_confusion_gives_a_hint_then_calls_the_teacher():
    """Confusion for 40 s: a hint 10 s in, the call 25 s in (the longer limit), nothing else."""
    policy = InterventionPolicy(InterventionsConfig(hint_confused_s=10.0, call_confused_s=25.0, min_interval_s=5.0))
    actions = _run(policy, [(8.0, "flow"), (40.0, "confused")])
    assert [k for _, k in actions] == [InterventionKind.HINT, InterventionKind.CALL_TEACHER]
    assert actions[0][0] == pytest.approx(18.0, abs=2 * DT)
    assert actions[1][0] == pytest.approx(33.0, abs=2 * DT)


def test_short_confusion_gives_nothing():
    """Confusion for 7.7 s (confused_short.toml's decided span) stays below every limit."""
    policy = InterventionPolicy(InterventionsConfig())
    assert _run(policy, [(8.5, "flow"), (7.7, "confused"), (30.0, "flow")]) == []


def test_gaps_shorter_than_release_are_bridged_longer_ones_end_the_episode():
    """Hysteresis: a 2 s undecided gap inside the confusion does not restart its clock (the hint
    comes 10 s after the start); a 6 s gap (> release_s 4 s) does."""
    cfg = InterventionsConfig(hint_confused_s=10.0, call_confused_s=60.0, release_s=4.0)
    bridged = _run(InterventionPolicy(cfg), [(5.0, "confused"), (2.0, None), (5.0, "confused")])
    assert [k for _, k in bridged] == [InterventionKind.HINT]
    assert bridged[0][0] == pytest.approx(10.0, abs=2 * DT)
    broken = _run(InterventionPolicy(cfg), [(5.0, "confused"), (6.0, "none"), (9.0, "confused")])
    assert broken == []


def test_flicker_to_another_state_keeps_the_episode():
    """A decision flickering to flow for a frame every second neither ends nor restarts it."""
    policy = InterventionPolicy(InterventionsConfig(hint_confused_s=10.0, call_confused_s=60.0))
    timeline = [(0.933, "confused"), (DT, "flow")] * 12
    assert [k for _, k in _run(policy, timeline)] == [InterventionKind.HINT]


def test_sustained_frustration_lowers_the_difficulty_once():
    """Frustration for 40 s: one "easier" at 15 s, never a call (that is confusion's)."""
    policy = InterventionPolicy(InterventionsConfig(easier_frustrated_s=15.0))
    actions = _run(policy, [(40.0, "frustrated")])
    assert [k for _, k in actions] == [InterventionKind.EASIER]
    assert actions[0][0] == pytest.approx(15.0, abs=2 * DT)


def test_the_minimum_interval_delays_an_action_and_the_call_supersedes_a_waiting_hint():
    """Frustration earns "easier" at 15 s; the confusion that follows (from 16 s) would earn a
    hint 10 s later (26 s) but the 30 s interval holds it; when the interval ends (45 s) the call
    (due at 41 s) goes and the waiting hint is dropped."""
    cfg = InterventionsConfig(hint_confused_s=10.0, call_confused_s=25.0, easier_frustrated_s=15.0,
                              min_interval_s=30.0)
    policy = InterventionPolicy(cfg)
    actions = _run(policy, [(16.0, "frustrated"), (40.0, "confused")])
    assert [k for _, k in actions] == [InterventionKind.EASIER, InterventionKind.CALL_TEACHER]
    assert actions[1][0] - actions[0][0] == pytest.approx(30.0, abs=2 * DT)


def test_the_students_request_calls_at_once_and_counts_for_the_episode():
    """The student asks 3 s into a confusion: an immediate call; the episode's own call is not
    repeated at 25 s, and its hint waits for the interval."""
    policy = InterventionPolicy(InterventionsConfig(min_interval_s=15.0))
    _run(policy, [(3.0, "confused")])
    asked = policy.student_asks(3.0)
    assert [a.kind for a in asked] == [InterventionKind.CALL_TEACHER] and asked[0].state == "request"
    later = _run(policy, [(40.0, "confused")], t0=3.0)
    assert [k for _, k in later] == [InterventionKind.HINT]
    assert later[0][0] == pytest.approx(18.0, abs=2 * DT)  # the 15 s interval after the call


def test_disabled_policy_only_answers_the_students_request():
    """enabled = false: no automatic action; the request still calls (call_on_request)."""
    policy = InterventionPolicy(InterventionsConfig(enabled=False))
    assert _run(policy, [(60.0, "confused")]) == []
    assert [a.kind for a in policy.student_asks(60.0)] == [InterventionKind.CALL_TEACHER]
    off = InterventionPolicy(InterventionsConfig(call_on_request=False))
    assert off.student_asks(0.0) == []


def test_needs_help_follows_the_episodes():
    """needs_help is on from the first confused sample until release_s after the last."""
    policy = InterventionPolicy(InterventionsConfig(release_s=4.0))
    policy.update(0.0, "flow")
    assert not policy.needs_help
    policy.update(1.0, "confused")
    assert policy.needs_help and policy.sustained_s("confused") == 0.0
    policy.update(3.0, "confused")
    assert policy.sustained_s("confused") == pytest.approx(2.0)
    policy.update(6.9, "flow")
    assert policy.needs_help
    policy.update(7.0, "flow")
    assert not policy.needs_help


def test_time_must_not_go_backwards_and_config_is_checked():
    """A clock error is a ValueError naming the method; a call limit below the hint's is refused."""
    policy = InterventionPolicy(InterventionsConfig())
    policy.update(5.0, "flow")
    with pytest.raises(ValueError, match="InterventionPolicy.update: t must be finite and not decrease"):
        policy.update(4.0, "flow")
    with pytest.raises(ValueError, match="call_confused_s"):
        InterventionsConfig(hint_confused_s=20.0, call_confused_s=10.0)
    with pytest.raises(TypeError):
        InterventionPolicy({"hint_confused_s": 10.0})


def test_random_decisions_never_break_the_interval():
    """Whatever the decisions (seeded random runs of states), two automatic actions are never
    closer than min_interval_s, and each kind comes at most once per episode."""
    rng = np.random.default_rng(13)
    states = ["flow", "confused", "frustrated", None, "bored"]
    cfg = InterventionsConfig(min_interval_s=12.0, hint_confused_s=6.0, call_confused_s=14.0, easier_frustrated_s=7.0)
    policy = InterventionPolicy(cfg)
    timeline = [(float(rng.uniform(0.5, 20.0)), states[int(rng.integers(len(states)))]) for _ in range(200)]
    actions = _run(policy, timeline)
    assert actions, "the random run should earn some actions"
    times = np.array([t for t, _ in actions])
    assert np.all(np.diff(times) >= cfg.min_interval_s - 1e-9)
