"""Sign conventions, body-frame rotation, wrapping, gain reduction and hover fallbacks of Autopilot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.autopilot import Autopilot, AutopilotGains, Setpoint
from labdrone.estimation.model import predict_state
from labdrone.drone.types import Command
from labdrone.estimation.params import PredictionParams
from labdrone.estimation.state import StateEstimate

G = AutopilotGains()


def state(position=(0.0, 0.0, 1.0), velocity=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0, *, t=0.0, source="world"):
    x = np.zeros(10)
    x[0:3], x[3:6], x[8], x[9] = position, velocity, yaw, yaw_rate
    return StateEstimate(t=t, x=x, P=np.eye(10) * 1e-3, source=source)


def command_for(target: Setpoint, st: StateEstimate, **kw) -> Command:
    ap = Autopilot()
    ap.set_target(target)
    kw.setdefault("metric", "scale_error" not in kw)
    return ap.update(st, st.t, **kw)


def test_target_ahead_gives_positive_pitch():
    """A target 0.5 m ahead (+x body at yaw 0) gives pitch = kp * 0.5 (nose down) and no roll."""
    cmd = command_for(Setpoint(0.5, 0.0, 1.0, 0.0), state())
    assert cmd.pitch == pytest.approx(G.x.kp * 0.5, abs=1e-12)
    assert cmd.roll == pytest.approx(0.0, abs=1e-12)
    assert not cmd.hover


def test_target_left_gives_negative_roll():
    """A target 0.5 m to the left (+y) needs the left side down: roll = -kp * 0.5."""
    cmd = command_for(Setpoint(0.0, 0.5, 1.0, 0.0), state())
    assert cmd.roll == pytest.approx(-G.y.kp * 0.5, abs=1e-12)
    assert cmd.pitch == pytest.approx(0.0, abs=1e-12)


def test_target_above_gives_positive_gaz_and_below_is_descend_compensated():
    """0.1 m above gives gaz = kp*0.1; 0.1 m below gives -kp*0.1/2 (the model doubles descents)."""
    up = command_for(Setpoint(0.0, 0.0, 1.1, 0.0), state())
    down = command_for(Setpoint(0.0, 0.0, 0.9, 0.0), state())
    assert up.gaz == pytest.approx(G.z.kp * 0.1, abs=1e-12)
    assert down.gaz == pytest.approx(-G.z.kp * 0.1 / PredictionParams().descend_gain, abs=1e-12)


def test_yaw_target_left_gives_positive_yaw():
    """A heading 10 deg to the left gives a positive (turn-left) yaw command kp * 10 deg."""
    cmd = command_for(Setpoint(0.0, 0.0, 1.0, math.radians(10.0)), state())
    assert cmd.yaw == pytest.approx(G.yaw.kp * math.radians(10.0), abs=1e-12)


@pytest.mark.parametrize(
    "yaw_deg, target_xy, pitch_sign, roll_sign",
    [
        (90.0, (0.0, 0.4), +1, 0),  # facing +y, target at +y: ahead
        (180.0, (0.4, 0.0), -1, 0),  # facing -x, target at +x: behind
        (-90.0, (0.4, 0.0), 0, -1),  # facing -y, target at +x: to the left
        (90.0, (0.4, 0.0), 0, +1),  # facing +y, target at +x: to the right
    ],
)
def test_error_rotated_into_body_frame(yaw_deg, target_xy, pitch_sign, roll_sign):
    """World errors are rotated by the estimated yaw: hand-computed cases at 90, 180 and -90 deg."""
    yaw = math.radians(yaw_deg)
    cmd = command_for(Setpoint(target_xy[0], target_xy[1], 1.0, yaw), state(yaw=yaw))
    assert cmd.pitch == pytest.approx(pitch_sign * G.x.kp * 0.4, abs=1e-12)
    assert cmd.roll == pytest.approx(roll_sign * G.y.kp * 0.4, abs=1e-12)


def test_commands_accelerate_towards_the_target_at_any_yaw():
    """Through the prediction model, the commanded tilt accelerates the drone towards the target."""
    rng = np.random.default_rng(4)
    params = PredictionParams()
    for _ in range(50):
        yaw = rng.uniform(-math.pi, math.pi)
        offset = rng.uniform(-1.0, 1.0, size=2)
        st = state(yaw=yaw)
        cmd = command_for(Setpoint(offset[0], offset[1], 1.0, yaw), st)
        x = st.x.copy()
        u = (cmd.roll, cmd.pitch, cmd.gaz, cmd.yaw)
        for _ in range(100):  # 0.5 s of the estimator's model from rest: tilt builds up, then velocity
            x = predict_state(x, u, 0.005, params)
        direction = offset / np.linalg.norm(offset)
        # the velocity points at the target within a few degrees (first-order lags only)
        cos_angle = float(x[3:5] @ direction) / float(np.linalg.norm(x[3:5]))
        assert cos_angle > math.cos(math.radians(3.0))


def test_d_term_acts_on_estimated_velocity_without_setpoint_kick():
    """D = -kd * body velocity: 1 m/s forward at the target brakes; moving the target adds only P."""
    ap = Autopilot()
    ap.set_target(Setpoint(0.0, 0.0, 1.0, 0.0))
    cmd = ap.update(state(velocity=(1.0, 0.0, 0.0)), 0.0, metric=True)
    assert cmd.pitch == pytest.approx(-G.x.kd * 1.0, abs=1e-12)
    assert ap.status.terms["x"].d == pytest.approx(-G.x.kd, abs=1e-12)
    ap.set_target(Setpoint(0.3, 0.0, 1.0, 0.0))
    cmd2 = ap.update(state(velocity=(1.0, 0.0, 0.0), t=1 / 30), 1 / 30, metric=True)
    assert ap.status.terms["x"].d == pytest.approx(-G.x.kd, abs=1e-12)
    assert cmd2.pitch == pytest.approx(G.x.kp * 0.3 - G.x.kd, abs=1e-12)


def test_velocity_is_rotated_into_body_frame():
    """World velocity +y at yaw 90 deg is forward body velocity: it brakes the pitch, not the roll."""
    cmd = command_for(Setpoint(0.0, 0.0, 1.0, math.pi / 2), state(velocity=(0.0, 0.5, 0.0), yaw=math.pi / 2))
    assert cmd.pitch == pytest.approx(-G.x.kd * 0.5, abs=1e-12)
    assert cmd.roll == pytest.approx(0.0, abs=1e-12)


def test_yaw_error_wraps_across_180():
    """At 175 deg a target of -175 deg (= 185 deg) is 10 deg to the left, not 350 deg to the right."""
    for target in (math.radians(-175.0), math.radians(185.0), math.radians(-535.0)):
        cmd = command_for(Setpoint(0.0, 0.0, 1.0, target), state(yaw=math.radians(175.0)))
        assert cmd.yaw == pytest.approx(G.yaw.kp * math.radians(10.0), abs=1e-9)
    cmd = command_for(Setpoint(0.0, 0.0, 1.0, math.radians(175.0)), state(yaw=math.radians(-175.0)))
    assert cmd.yaw == pytest.approx(-G.yaw.kp * math.radians(10.0), abs=1e-9)


def test_outputs_saturate_at_the_limits():
    """Far targets give commands exactly at the configured limits (and a valid Command)."""
    cmd = command_for(Setpoint(100.0, -100.0, 50.0, math.radians(179.0)), state())
    assert cmd.pitch == G.x.output_max and cmd.roll == -G.y.output_min  # target right: roll right
    assert cmd.gaz == G.z.output_max and cmd.yaw == G.yaw.output_max
    cmd = command_for(Setpoint(-100.0, 100.0, -50.0, math.radians(-179.0)), state())
    assert cmd.pitch == G.x.output_min and cmd.roll == -G.y.output_max  # target left
    assert cmd.gaz == G.z.output_min and cmd.yaw == G.yaw.output_min


def test_gains_reduced_while_lost():
    """With no localisation source (or lost=True) every loop's output is scaled by 0.75."""
    target = Setpoint(0.3, -0.2, 1.2, 0.2)  # small enough that no loop saturates
    good = command_for(target, state(velocity=(0.1, 0.1, 0.0), yaw_rate=0.1))
    lost = command_for(target, state(velocity=(0.1, 0.1, 0.0), yaw_rate=0.1, source="none"))
    flagged = command_for(target, state(velocity=(0.1, 0.1, 0.0), yaw_rate=0.1), lost=True)
    for name in ("roll", "pitch", "gaz", "yaw"):
        assert getattr(lost, name) == pytest.approx(0.75 * getattr(good, name), rel=1e-12)
        assert getattr(flagged, name) == pytest.approx(getattr(lost, name), rel=1e-12)
    not_lost = command_for(target, state(source="none"), lost=False)
    assert not_lost.pitch == pytest.approx(G.x.kp * 0.3, rel=1e-12)


def test_scale_error_factor():
    """Scale error <= 3 %: full gains; 16.5 % (midway to 30 %): 0.75; >= 30 % or unknown: 0.5."""
    target = Setpoint(0.3, 0.0, 1.0, 0.0)
    base = command_for(target, state(), metric=True).pitch
    assert command_for(target, state(), scale_error=0.02).pitch == pytest.approx(base, rel=1e-12)
    assert command_for(target, state(), scale_error=0.165).pitch == pytest.approx(0.75 * base, rel=1e-12)
    for poor in (0.3, 2.0, math.inf, math.nan):
        assert command_for(target, state(), scale_error=poor).pitch == pytest.approx(
            G.min_scale_factor * base, rel=1e-12)
    assert command_for(target, state(source="none"), scale_error=0.165).pitch == pytest.approx(
        0.75 * 0.75 * base, rel=1e-12)
    with pytest.raises(ValueError, match="scale_error"):
        command_for(target, state(), scale_error=-0.1)


def test_scale_must_be_vouched_for_to_fly_full_gains():
    """Without scale_error (or with None) the scale counts as unknown: reduced gains; metric=True: full."""
    target = Setpoint(0.3, 0.0, 1.0, 0.0)
    full = command_for(target, state(), metric=True).pitch
    assert full == pytest.approx(G.x.kp * 0.3, rel=1e-12)
    ap = Autopilot()
    ap.set_target(target)
    assert ap.update(state(), 0.0).pitch == pytest.approx(G.min_scale_factor * full, rel=1e-12)
    assert ap.status.factor == pytest.approx(G.min_scale_factor)
    assert command_for(target, state(), scale_error=None).pitch == pytest.approx(G.min_scale_factor * full, rel=1e-12)
    with pytest.raises(ValueError, match="metric=True"):
        command_for(target, state(), metric=True, scale_error=0.1)


def test_hover_without_target_or_fresh_state():
    """Hover when there is no target, no state, a stale, far-future, non-finite or too uncertain state."""
    ap = Autopilot()
    assert ap.update(state(), 0.0, metric=True).hover and ap.status.mode == "idle"
    ap.set_target(Setpoint(1.0, 0.0, 1.0, 0.0))
    assert ap.update(None, 0.0).hover
    assert ap.update(state(t=0.0), 0.2, metric=True).hover and "old" in ap.status.reason
    assert ap.update(state(t=5.0), 0.0, metric=True).hover and "ahead" in ap.status.reason
    bad = state()
    bad.x[3] = math.nan
    assert ap.update(bad, 0.0).hover and ap.status.mode == "stale"
    uncertain = StateEstimate(t=0.0, x=state().x, P=np.diag([2.0**2, 0.1, 0.1] + [0.01] * 7), source="world")
    assert ap.update(uncertain, 0.0).hover and "position std 2.00 m" in ap.status.reason
    # a state predicted to now + 100 ms delay is fresh
    assert not ap.update(state(t=1.1), 1.0, metric=True).hover
    assert ap.status.mode == "active"


def test_set_target_refines_or_resets():
    """A target within 5 cm / 2 deg refines (False, integral kept); a farther one resets it."""
    ap = Autopilot()
    assert ap.set_target(Setpoint(0.0, 0.0, 1.2, 0.0)) is True  # 0.2 m up: inside the integral zone
    for k in range(30):
        ap.update(state(t=k / 30), k / 30, metric=True)
    i_before = ap.status.terms["z"].i
    assert i_before == pytest.approx(G.z.ki * 0.2 * 29 / 30, rel=1e-9)  # 29 integrated steps
    assert ap.set_target(Setpoint(0.02, 0.0, 1.2, math.radians(1.0))) is False
    ap.update(state(t=1.0), 1.0, metric=True)
    assert ap.status.terms["z"].i == pytest.approx(G.z.ki * 0.2 * 30 / 30, rel=1e-9)
    assert ap.set_target(Setpoint(0.0, 0.0, 1.1, 0.0)) is True
    ap.update(state(t=1.0 + 1 / 30), 1.0 + 1 / 30, metric=True)
    # the old integral is gone: only this step's 0.1 m * 1/30 s is in it
    assert ap.status.terms["z"].i == pytest.approx(G.z.ki * 0.1 / 30, rel=1e-9)
    assert ap.target_count == 2
    assert ap.set_target(Setpoint(0.0, 0.0, 1.1, 0.0), force_new=True) is True
    assert ap.target_count == 3


def test_bad_inputs_raise_clear_errors():
    """Non-finite setpoints and clock times raise ValueError naming the field."""
    with pytest.raises(ValueError, match="Setpoint.x"):
        Setpoint(math.nan, 0.0, 1.0)
    ap = Autopilot()
    with pytest.raises(TypeError, match="Setpoint"):
        ap.set_target((1.0, 2.0, 3.0, 0.0))
    with pytest.raises(ValueError, match="clock time"):
        ap.update(state(), math.inf, metric=True)
    with pytest.raises(ValueError, match="max_state_age_s"):
        Autopilot(max_state_age_s=0.0)
