"""Loop analysis (python-control): the shipped gains' margins, stability to 200 ms, closed-form oracles."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from labdrone.autopilot import AXES, AutopilotGains, AxisGains
from labdrone.autopilot.loop_analysis import (
    AxisPlant,
    analyse_axis,
    analyse_gains,
    axis_plant,
    exact_margins,
    firmware_scaled_params,
    loop_transfer,
    reference_transfer,
)
from labdrone.estimation.params import PredictionParams


@pytest.mark.parametrize("axis", AXES)
def test_shipped_gains_have_45deg_and_6db_at_100ms(axis):
    """Every axis: PM >= 45 deg and GM >= 6 dB at the default 100 ms delay (+ 30 Hz hold)."""
    r = analyse_axis(axis, delay_s=0.1, rate_hz=30.0)
    assert r.stable
    assert r.phase_margin_deg >= 45.0
    assert r.gain_margin_db >= 6.0


@pytest.mark.parametrize("axis", AXES)
def test_shipped_gains_stay_stable_up_to_200ms(axis):
    """Closed-loop poles in the left half plane and positive margins for every delay 0..200 ms."""
    for delay_ms in range(0, 201, 20):
        r = analyse_axis(axis, delay_s=delay_ms / 1e3, rate_hz=30.0, step=False)
        assert r.stable, f"{axis} unstable at {delay_ms} ms"
        assert r.phase_margin_deg > 30.0 and r.gain_margin_db > 3.0, f"{axis} at {delay_ms} ms"
    assert analyse_axis(axis).max_stable_delay_s > 0.25  # with room to spare past 200 ms


@pytest.mark.parametrize("factor", [0.75, 0.375])
def test_margins_hold_with_reduced_gains(factor):
    """Lost (x0.75) and lost with a poor map scale (x0.375) keep 45 deg / 6 dB."""
    for axis, r in analyse_gains(factor=factor).items():
        assert r.stable and r.phase_margin_deg >= 45.0 and r.gain_margin_db >= 6.0, axis


@pytest.mark.parametrize("axis", AXES)
def test_margins_hold_on_the_firmware_scaled_plant(axis):
    """With the firmware's PCMD scaling (tilt gain halved, yaw x1.1, vz x1.17) instead of tum's fit,
    every axis keeps 45 deg / 6 dB at 100 ms and is stable at 200 ms."""
    params = firmware_scaled_params()
    assert params.c4 == pytest.approx(math.degrees(0.21)) and params.c1 == PredictionParams().c1
    r = analyse_axis(axis, delay_s=0.1, params=params)
    assert r.stable and r.phase_margin_deg >= 45.0 and r.gain_margin_db >= 6.0
    assert analyse_axis(axis, delay_s=0.2, params=params, step=False).stable


def test_tum_reference_gains_fall_short_on_x():
    """tum's horizontal gains (kp 0.5, kd 0.35) have < 45 deg phase margin at 100 ms: why we retuned."""
    r = analyse_axis("x", AutopilotGains.tum_reference(), delay_s=0.1)
    assert 40.0 < r.phase_margin_deg < 45.0


@pytest.mark.parametrize("axis", AXES)
def test_pade_margins_match_the_exact_delay(axis):
    """python-control on the order-4 Padé model agrees with the exact-delay frequency response."""
    r = analyse_axis(axis, delay_s=0.1, rate_hz=30.0, pade_order=4)
    assert r.phase_margin_deg == pytest.approx(r.exact_phase_margin_deg, abs=0.2)
    assert r.gain_margin_db == pytest.approx(r.exact_gain_margin_db, abs=0.2)


def test_integrator_with_delay_closed_form():
    """L = k e^{-s tau}/s: wc = k, PM = 90 deg - k tau, GM = pi/(2 k tau), delay margin pi/(2k) - tau."""
    k, tau = 2.0, 0.1
    plant = AxisPlant("x", gain=k, lag_rates=())
    gains = AxisGains(kp=1.0, ki=0.0, kd=0.0, integral_limit=0.0, output_min=-1.0, output_max=1.0)
    gm, pm, _, _, wgc, _ = ct.stability_margins(loop_transfer(plant, gains, delay_s=tau, pade_order=6))
    assert wgc == pytest.approx(k, rel=1e-6)
    assert pm == pytest.approx(90.0 - math.degrees(k * tau), abs=1e-3)
    assert gm == pytest.approx(math.pi / (2.0 * k * tau), rel=1e-4)
    exact = exact_margins(plant, gains, delay_s=tau)
    assert exact["phase_margin_deg"] == pytest.approx(90.0 - math.degrees(k * tau), abs=1e-3)
    assert exact["delay_margin_s"] == pytest.approx(math.pi / (2.0 * k) - tau, rel=1e-4)
    assert exact["gain_margin_db"] == pytest.approx(20 * math.log10(math.pi / (2.0 * k * tau)), abs=1e-3)


def test_yaw_p_loop_closed_form_without_delay():
    """L = K kp a / (s (s + a)): PM = 90 deg - atan(wc / a), wc from K kp a = wc sqrt(wc^2 + a^2)."""
    params = PredictionParams()
    gains = AutopilotGains().with_axis("yaw", kd=0.0)
    a = params.c5
    kk = params.yaw_rate_per_command * gains.yaw.kp * a
    wc = math.sqrt((-a * a + math.sqrt(a**4 + 4 * kk * kk)) / 2.0)
    r = analyse_axis("yaw", gains, delay_s=0.0, rate_hz=None)
    assert r.gain_crossover_rad_s == pytest.approx(wc, rel=1e-6)
    assert r.phase_margin_deg == pytest.approx(90.0 - math.degrees(math.atan(wc / a)), abs=1e-6)


@pytest.mark.parametrize("axis", AXES)
def test_reference_response_has_unit_dc_gain_and_no_derivative_kick(axis):
    """y/r(0) = 1 (no steady error); the setpoint skips the D term, so y/r has one more pole than zero
    beyond what a PID with D on the error (L / (1 + L)) has."""
    plant = axis_plant(axis)
    g = AutopilotGains().axis(axis)
    T = reference_transfer(plant, g, delay_s=0.1 + 0.5 / 30.0, pade_order=4)
    assert float(np.real(ct.evalfr(T, 0.0))) == pytest.approx(1.0, abs=1e-9)
    L = loop_transfer(plant, g, delay_s=0.1 + 0.5 / 30.0, pade_order=4)

    def relative_degree(sys):
        num = np.trim_zeros(np.asarray(sys.num[0][0], dtype=float), "f")
        den = np.trim_zeros(np.asarray(sys.den[0][0], dtype=float), "f")
        return len(den) - len(num)

    assert relative_degree(T) == relative_degree(L) + (1 if g.kd > 0.0 else 0)


def test_d_on_measurement_changes_the_step_not_the_margins():
    """The D term on the measurement gives the textbook PID loop L but a slower, smoother step."""
    plant = axis_plant("x", PredictionParams())
    g = AutopilotGains().x
    tau = 0.1 + 0.5 / 30.0
    # the textbook loop built independently: (kp + ki/s + kd s) * G(s) * Pade(tau)
    on_error = ct.tf([g.kd, g.kp, g.ki], [1.0, 0.0]) * plant.tf() * ct.tf(*ct.pade(tau, 4))
    pm_a = ct.stability_margins(on_error)[1]
    r = analyse_axis("x")
    assert r.phase_margin_deg == pytest.approx(pm_a, abs=1e-6)
    # PID with D on the error: y/r = L / (1 + L); it overshoots more and rises faster
    T_err = ct.feedback(on_error, 1)
    info = ct.step_info(T_err, T=np.linspace(0, 30, 6000))
    assert info["Overshoot"] > r.overshoot_pct + 5.0
    assert info["RiseTime"] < r.rise_time_s


def test_bad_arguments_are_rejected():
    """Unknown axes, negative delays and non-positive rates raise ValueError naming them."""
    with pytest.raises(ValueError, match="axis"):
        analyse_axis("roll")
    with pytest.raises(ValueError, match="delay"):
        analyse_axis("x", delay_s=-0.1)
    with pytest.raises(ValueError, match="rate_hz"):
        analyse_axis("x", rate_hz=0.0)
