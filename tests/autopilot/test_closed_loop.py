"""Closed-loop simulation of the autopilot on the prediction model with a true command delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.autopilot import Autopilot, AutopilotGains, Setpoint, simulate_closed_loop, step_figures
from labdrone.geometry import wrap_angle
from labdrone.estimation.params import PredictionParams


def start(yaw=0.0, z=1.0):
    x0 = np.zeros(10)
    x0[2], x0[8] = z, yaw
    return x0


@pytest.mark.parametrize("yaw0_deg", [-179.0, 0.0, 90.0, 135.0])
def test_goto_converges_from_several_headings_with_100ms_delay(yaw0_deg):
    """A 2.2 m goto with a yaw change converges to < 2 cm / 0.5 deg and completes (100 ms delay)."""
    ap = Autopilot()
    target = Setpoint(2.0, -1.0, 1.5, math.radians(30.0))
    ap.set_target(target)
    run = simulate_closed_loop(ap, start(math.radians(yaw0_deg)), duration_s=20.0, delay_s=0.1)
    final = run.x[-1]
    assert np.linalg.norm(final[0:3] - target.position) < 0.02
    assert abs(wrap_angle(final[8] - target.yaw)) < math.radians(0.5)
    assert run.first_reached_s < 12.0
    assert np.all(np.abs(run.u) <= 0.8 + 1e-12)  # the gaz limit is the largest one


def test_yaw_target_past_180_turns_the_short_way_and_completes():
    """From 170 deg to 190 deg (= -170): the heading crosses ±180 and never swings back the long way."""
    ap = Autopilot()
    ap.set_target(Setpoint(0.0, 0.0, 1.0, math.radians(190.0)))
    run = simulate_closed_loop(ap, start(math.radians(170.0)), duration_s=6.0, delay_s=0.1)
    yaw = run.x[:, 8]
    assert np.all(np.abs(yaw) > math.radians(165.0))  # stayed near ±180: the short way
    assert abs(wrap_angle(yaw[-1] - math.radians(190.0))) < math.radians(0.5)
    assert not math.isnan(run.first_reached_s)


def test_still_stable_at_200ms():
    """At 200 ms command delay (no compensation) a 1 m step still settles within 1 cm."""
    ap = Autopilot()
    ap.set_target(Setpoint(1.0, 0.0, 1.0, 0.0))
    run = simulate_closed_loop(ap, start(), duration_s=20.0, delay_s=0.2)
    assert np.all(np.abs(run.x[-150:, 0] - 1.0) < 0.01)  # the last 5 s


def test_delay_compensation_makes_the_response_delay_independent():
    """Fed the state predicted to now + delay, the step has the same shape at 100/200/300 ms; without
    it the 300 ms delay costs phase and the overshoot grows."""
    def figures(delay, predict):
        ap = Autopilot()
        ap.set_target(Setpoint(1.0, 0.0, 1.0, 0.0))
        run = simulate_closed_loop(ap, start(), duration_s=10.0, delay_s=delay, predict_delay=predict)
        return step_figures(run.t, run.x[:, 0], start=0.0, goal=1.0)

    compensated = [figures(d, True) for d in (0.1, 0.2, 0.3)]
    for f in compensated[1:]:
        assert f["rise_time_s"] == pytest.approx(compensated[0]["rise_time_s"], abs=1 / 30 + 1e-9)  # one tick
        assert f["overshoot_pct"] == pytest.approx(compensated[0]["overshoot_pct"], abs=0.1)
    assert compensated[2]["overshoot_pct"] < 0.5 * figures(0.3, False)["overshoot_pct"]


def test_integral_removes_a_steady_draught_offset():
    """A 0.05 m/s^2 draught leaves e = w/(c1 c2 c4 kp) without I (closed form); the shipped I removes it."""
    params = PredictionParams()
    wind = np.array([-0.05, 0.0, 0.0])
    target = Setpoint(0.0, 0.0, 1.0, 0.0)
    gains = AutopilotGains()
    assert gains.x.ki > 0.0
    no_i = Autopilot(gains=gains.with_axis("x", ki=0.0))
    no_i.set_target(target)
    run = simulate_closed_loop(no_i, start(), duration_s=30.0, wind_accel=wind)
    expected = 0.05 / (params.c1 * params.c2 * params.tilt_per_command * gains.x.kp)
    assert -run.x[-1, 0] == pytest.approx(expected, rel=0.02)  # 2%: the model's small-angle sin
    shipped = Autopilot(gains=gains)
    shipped.set_target(target)
    run_i = simulate_closed_loop(shipped, start(), duration_s=60.0, wind_accel=wind)
    assert abs(run_i.x[-1, 0]) < 0.002
    assert shipped.status.terms["x"].i == pytest.approx(expected * gains.x.kp, rel=0.05)  # I holds the trim


def test_integral_zone_keeps_a_long_goto_from_overshooting():
    """With the integral active only within 0.2 m, a 2 m goto overshoots < 2 %; always active, > 5 %."""
    overshoot = {}
    for zone in (0.2, math.inf):
        gains = AutopilotGains().with_axis("x", integral_zone=zone, ki=0.06)
        ap = Autopilot(gains=gains)
        ap.set_target(Setpoint(2.0, 0.0, 1.0, 0.0))
        run = simulate_closed_loop(ap, start(), duration_s=20.0)
        overshoot[zone] = step_figures(run.t, run.x[:, 0], start=0.0, goal=2.0)["overshoot_pct"]
    assert overshoot[0.2] < 2.0 < 5.0 < overshoot[math.inf]


def test_lost_localisation_flies_slower_but_gets_there():
    """With source "none" (gains x 0.75) the goto peaks at a lower speed and still completes."""
    peak, reached = {}, {}
    for source in ("world", "none"):
        ap = Autopilot()
        ap.set_target(Setpoint(1.5, 0.5, 1.2, 0.0))
        run = simulate_closed_loop(ap, start(), duration_s=20.0, source=source)
        peak[source] = float(np.max(np.linalg.norm(run.x[:, 3:5], axis=1)))
        reached[source] = run.first_reached_s
    # kp and kd shrink together, so the speed a PD-on-velocity loop settles into barely changes;
    # the peak drops by ~14 % (seen: 0.99 -> 0.85 m/s) because the tilt builds up more gently
    assert peak["none"] < 0.9 * peak["world"]
    assert reached["none"] < 15.0


def test_linear_analysis_matches_the_simulated_small_step():
    """A 0.2 m x step in simulation has the rise time and overshoot the linear analysis predicts
    (PD gains: the shipped integral's zone and first-crossing reset are not linear)."""
    from labdrone.autopilot.loop_analysis import analyse_axis

    pd = AutopilotGains().with_axis("x", ki=0.0)
    linear = analyse_axis("x", pd, delay_s=0.1, rate_hz=30.0)
    ap = Autopilot(gains=pd)
    ap.set_target(Setpoint(0.2, 0.0, 1.0, 0.0))
    run = simulate_closed_loop(ap, start(), duration_s=15.0, delay_s=0.1)
    sim = step_figures(run.t, run.x[:, 0], start=0.0, goal=0.2)
    assert sim["rise_time_s"] == pytest.approx(linear.rise_time_s, rel=0.05)  # 30 Hz sampling of t
    assert sim["overshoot_pct"] == pytest.approx(linear.overshoot_pct, abs=0.5)
