"""Anti-windup integral, saturation and the derivative of PidAxis."""

from __future__ import annotations

import pytest

from labdrone.autopilot import AxisGains, PidAxis

GAINS = AxisGains(kp=1.0, ki=0.5, kd=0.2, integral_limit=0.1, output_min=-0.6, output_max=0.6)
DT = 1 / 30


def test_integral_contribution_clamped_at_limit():
    """A persistent small error winds the integral up to ki*I = integral_limit and no further."""
    pid = PidAxis(GAINS)
    for _ in range(3000):  # 100 s of a 0.05 m error: ki * I would be 2.5 without the clamp
        out = pid.update(0.05, 0.0, DT)
    assert pid.last.i == pytest.approx(GAINS.integral_limit, rel=1e-12)
    assert out == pytest.approx(0.05 + GAINS.integral_limit, rel=1e-12)
    assert not pid.last.saturated


def test_fast_unwind_on_sign_change_stops_at_zero():
    """With the error opposing the integral it decays 2.5x faster and stops at 0 instead of crossing."""
    pid = PidAxis(GAINS, unwind_rate=2.5)
    pid.update(0.05, 0.0, 0.0)
    pid.update(-0.001, 0.0, DT)  # the first crossing (clears I; tested separately)
    pid.update(0.05, 0.0, DT)  # back: the integral holds only positive error from here on
    base = pid.integral
    for _ in range(30):
        pid.update(0.05, 0.0, DT)
    before = pid.integral
    assert before == pytest.approx(base + 0.05 * 30 * DT, rel=1e-9)
    pid.update(-0.01, 0.0, DT)
    assert pid.integral == pytest.approx(before - 2.5 * 0.01 * DT, rel=1e-9)
    pid.update(-1.0, 0.0, DT)  # 2.5 * 1.0 / 30 > I: would cross zero
    assert pid.integral == 0.0
    pid.update(-0.01, 0.0, DT)
    assert pid.integral == pytest.approx(-0.01 * DT, rel=1e-9)  # then integrates normally


def test_first_crossing_after_reset_clears_integral():
    """The first sign change of the error after a reset (overshooting a new target) zeroes I."""
    pid = PidAxis(GAINS)
    for _ in range(30):
        pid.update(0.05, 0.0, DT)
    assert pid.integral > 0.0
    pid.update(-0.001, 0.0, DT)
    assert pid.integral == pytest.approx(-0.001 * DT, rel=1e-9)  # cleared, then this step added
    for _ in range(30):
        pid.update(0.05, 0.0, DT)
    pid.update(-0.001, 0.0, DT)  # second crossing: unwinds, is not cleared
    assert pid.integral > 0.0


def test_no_windup_while_saturated():
    """While the output is clipped the integral does not grow in the clipped direction."""
    pid = PidAxis(GAINS)
    for _ in range(300):
        out = pid.update(5.0, 0.0, DT)  # kp * 5 = 5 >> 0.6
    assert out == GAINS.output_max and pid.last.saturated
    assert pid.integral == 0.0  # every step was saturated upwards
    out = pid.update(0.1, 0.0, DT)  # back in the linear range: integrates again
    assert not pid.last.saturated and pid.integral == pytest.approx(0.1 * DT, rel=1e-9)


def test_saturation_limits_and_negative_scale():
    """Outputs are clipped to [output_min, output_max]; negative sums are scaled before clipping."""
    pid = PidAxis(GAINS, negative_scale=0.5)
    assert pid.update(-0.4, 0.0, 0.0) == pytest.approx(-0.2, rel=1e-12)
    assert pid.update(-10.0, 0.0, 0.0) == GAINS.output_min
    assert pid.update(10.0, 0.0, 0.0) == GAINS.output_max


def test_factor_scales_p_and_d_but_not_the_learnt_integral():
    """A wound-up integral gives the same output at factor 1 and 0.5 (no jump when the factor changes)."""
    pid = PidAxis(GAINS)
    for _ in range(60):  # 2 s of a 0.05 m error: ki * I = 0.5 * 0.1 = 0.05, inside the 0.1 limit
        pid.update(0.05, 0.0, DT)
    i_term = GAINS.ki * pid.integral
    assert i_term == pytest.approx(0.05, rel=0.05)
    full = pid.update(0.02, 0.1, 0.0)
    half = pid.update(0.02, 0.1, 0.0, factor=0.5)
    assert full == pytest.approx(GAINS.kp * 0.02 - GAINS.kd * 0.1 + i_term, rel=1e-12)
    assert half == pytest.approx(0.5 * (GAINS.kp * 0.02 - GAINS.kd * 0.1) + i_term, rel=1e-12)
    assert pid.last.i == pytest.approx(i_term, rel=1e-12)


def test_derivative_on_rate_and_factor():
    """D = -kd * rate; the factor scales P and D alike."""
    pid = PidAxis(GAINS)
    assert pid.update(0.0, 1.0, 0.0) == pytest.approx(-0.2, rel=1e-12)
    assert pid.update(0.1, 0.5, 0.0, factor=0.5) == pytest.approx(0.5 * (0.1 - 0.1), abs=1e-12)
    assert pid.last.p == pytest.approx(0.05) and pid.last.d == pytest.approx(-0.05)


def test_gaps_and_reset_do_not_integrate():
    """A step longer than max_dt (a hover gap) is not integrated; reset clears I."""
    pid = PidAxis(GAINS, max_dt=0.25)
    pid.update(0.1, 0.0, 0.0)
    pid.update(0.1, 0.0, 1.0)
    assert pid.integral == 0.0
    pid.update(0.1, 0.0, 0.1)
    assert pid.integral == pytest.approx(0.01)
    pid.reset()
    assert pid.integral == 0.0 and pid.last.output == 0.0


def test_integral_zone():
    """Errors at or beyond integral_zone do not integrate; smaller ones do."""
    pid = PidAxis(AxisGains(kp=0.1, ki=0.5, kd=0.0, integral_limit=0.1, output_min=-1.0, output_max=1.0,
                            integral_zone=0.2))
    pid.update(0.5, 0.0, 0.0)
    pid.update(0.5, 0.0, DT)
    assert pid.integral == 0.0
    pid.update(0.19, 0.0, DT)
    assert pid.integral == pytest.approx(0.19 * DT, rel=1e-9)


def test_invalid_input_raises():
    """A non-finite error or rate is rejected with a message naming which input and what came."""
    pid = PidAxis(GAINS)
    with pytest.raises(ValueError, match="PidAxis.update: error must be finite; got nan"):
        pid.update(float("nan"), 0.0, DT)
    with pytest.raises(ValueError, match="PidAxis.update: rate must be finite; got inf"):
        pid.update(0.0, float("inf"), DT)
    with pytest.raises(ValueError, match="output limits"):
        AxisGains(kp=1.0, ki=0.0, kd=0.0, integral_limit=0.0, output_min=0.1, output_max=0.5)
