"""The loops the mission flies (travel and precision holds, at their in-flight factors, the precision
holds with the gains scheduled for each delay) keep 45 deg and 6 dB over command delays of 0-200 ms
on the lab's plant; ``labdrone tune --check`` says which loop fails at which delay."""

from __future__ import annotations

import json
import math

import pytest

from labdrone.autopilot import AutopilotGains, AxisGains, PidAxis
from labdrone.autopilot.gains import PRECISION_SCHEDULE, flown_gain_sets, precision_gains
from labdrone.autopilot.loop_analysis import (_SWEEP_W, AxisPlant, analyse_axis, exact_margins, firmware_scaled_params,
                                              margins_over_delays, sweep_delays)
from labdrone.autopilot.tune_command import check_flown_loops, flown_loop_margins, main
from labdrone.lab import default_lab_path, load_lab


@pytest.fixture(scope="module")
def lab_plant():
    """tum's model with the command gains of the shipped lab's [firmware] limits (12 deg per unit)."""
    return firmware_scaled_params(limits=load_lab(default_lab_path()).firmware)


@pytest.fixture(scope="module")
def flown(lab_plant):
    return flown_loop_margins(lambda d: flown_gain_sets(delay_s=d), delays_s=sweep_delays(0.2), params=lab_plant)


def test_every_flown_loop_keeps_45deg_and_6db_from_0_to_200ms(flown):
    """Travel (x1, x0.75, x0.5, x0.375) and precision (x1, x0.75), every axis, every 10 ms from
    0 to 200 ms with the gains flown there: stable, PM >= 45 deg, GM >= 6 dB; the check finds nothing."""
    assert check_flown_loops(flown) == []
    assert set(flown) == {"travel", "precision"}
    for loop, axes in flown.items():
        for axis, by_factor in axes.items():
            for factor, sweep in by_factor.items():
                assert [f.margins.delay_s for f in sweep][::10] == pytest.approx([0.0, 0.1, 0.2])
                for f in sweep:
                    m = f.margins
                    assert m.stable and m.phase_margin_deg >= 45.0 and m.gain_margin_db >= 6.0, (loop, axis, factor, m)


def test_precision_schedule_and_its_figures(flown):
    """Up to 100 ms the stiffer set (kp 1.0, kd 0.9: PM 58.9 / 47.4 deg, GM 29.4 / 13.0 dB at
    0 / 100 ms), beyond it the softer one (kp 0.7, kd 0.85: PM 46.0 deg, GM 9.1 dB at 200 ms): the
    docstring's figures within 0.2 deg / 0.2 dB (the sweep's frequency grid)."""
    sweep = {round(f.margins.delay_s * 1e3): f for f in flown["precision"]["x"][1.0]}
    assert (sweep[100].gains.kp, sweep[100].gains.kd) == (1.0, 0.9)
    assert (sweep[110].gains.kp, sweep[110].gains.kd) == (0.7, 0.85)
    for ms, pm, gm in ((0, 58.9, 29.4), (100, 47.4, 13.0), (200, 46.0, 9.1)):
        m = sweep[ms].margins
        assert m.phase_margin_deg == pytest.approx(pm, abs=0.2) and m.gain_margin_db == pytest.approx(gm, abs=0.2)


def test_each_scheduled_set_holds_beyond_its_band(lab_plant):
    """Each precision set keeps 45 deg / 6 dB from 0 ms to 5 ms past the largest delay it is flown
    at (the stiffer one to 120 ms: 20 ms for the link's jitter at the simulator's 100 ms), and the
    stiffer one does not hold to 200 ms (why there is a schedule)."""
    for upto, (kp, ki, kd) in PRECISION_SCHEDULE:
        g = precision_gains(delay_s=upto)
        assert (g.x.kp, g.x.ki, g.x.kd) == (kp, ki, kd) == (g.y.kp, g.y.ki, g.y.kd)
        for m in margins_over_delays("x", g, delays_s=sweep_delays(upto + 0.005, step_s=0.005), params=lab_plant):
            assert m.stable and m.phase_margin_deg >= 45.0 and m.gain_margin_db >= 6.0, (upto, m)
    stiff = precision_gains(delay_s=0.1)
    (at_120,) = margins_over_delays("x", stiff, delays_s=(0.12,), params=lab_plant)
    (at_200,) = margins_over_delays("x", stiff, delays_s=(0.2,), params=lab_plant)
    assert at_120.phase_margin_deg >= 45.0 > at_200.phase_margin_deg


def test_no_precision_set_beyond_200ms():
    """A declared delay the schedule has no set for is refused, naming the delay."""
    with pytest.raises(ValueError, match="250 ms"):
        precision_gains(delay_s=0.25)
    with pytest.raises(ValueError, match="delay_s"):
        precision_gains(delay_s=-0.01)


def test_margins_fall_with_the_delay(flown):
    """With one gain set, more delay never gives more margin (one crossover: PM(tau) = PM(0) - wc tau)."""
    for axes in flown.values():
        for by_factor in axes.values():
            for sweep in by_factor.values():
                for a, b in zip(sweep, sweep[1:]):
                    if a.gains == b.gains:
                        assert b.margins.phase_margin_deg <= a.margins.phase_margin_deg + 1e-9


def test_sweep_agrees_with_the_full_analysis(lab_plant):
    """`margins_over_delays` (coarser grid, no python-control) matches `analyse_axis`'s exact-delay
    margins to 0.05 deg / 0.05 dB and its stability, at 0, 100 and 200 ms."""
    gains = precision_gains(delay_s=0.2)
    sweep = margins_over_delays("x", gains, delays_s=(0.0, 0.1, 0.2), params=lab_plant)
    for m in sweep:
        full = analyse_axis("x", gains, delay_s=m.delay_s, params=lab_plant, step=False)
        assert m.stable == full.stable
        assert m.phase_margin_deg == pytest.approx(full.exact_phase_margin_deg, abs=0.05)
        assert m.gain_margin_db == pytest.approx(full.exact_gain_margin_db, abs=0.05)


def test_sweep_closed_form_integrator_with_delay():
    """L = k e^{-s tau} / s: PM = 90 deg - k tau (rad -> deg), GM = pi / (2 k tau), at each delay."""
    k = 2.0
    plant = AxisPlant("x", gain=k, lag_rates=())
    gains = AxisGains(kp=1.0, ki=0.0, kd=0.0, integral_limit=0.0, output_min=-1.0, output_max=1.0)
    for tau in (0.05, 0.1, 0.2):
        m = exact_margins(plant, gains, delay_s=tau, w=_SWEEP_W)
        assert m["phase_margin_deg"] == pytest.approx(90.0 - math.degrees(k * tau), abs=0.05)
        assert m["gain_margin_db"] == pytest.approx(20.0 * math.log10(math.pi / (2.0 * k * tau)), abs=0.05)


def test_travel_factors_are_those_the_autopilot_applies():
    """1, lost (0.75), poor scale (0.5), both (0.375); the precision holds fly metric: 1 and lost."""
    sets = flown_gain_sets(delay_s=0.1)
    g = AutopilotGains()
    assert sets["travel"][1] == (1.0, g.lost_factor, g.min_scale_factor, g.lost_factor * g.min_scale_factor)
    assert sets["precision"][1] == (1.0, g.lost_factor)
    assert sets["precision"][0] == precision_gains(g, delay_s=0.1) and sets["travel"][0] == g


def test_the_mission_flies_the_analysed_precision_gains():
    """The mission's precision set is the one `tune` analyses (one function, in the autopilot), for
    the command delay its estimator compensates (100 ms: the stiffer set)."""
    from labdrone.executive import mission
    from labdrone.executive.mission_session import MissionSetup

    assert mission.precision_gains is precision_gains
    from labdrone.executive.session import open_session

    session = open_session("sim", seed=0, lab_path=None, mission=MissionSetup(quiet=True), realtime=False)
    try:
        context = session.services.mission
        assert context.estimator.config.control_delay_s == pytest.approx(0.1)
        assert context.precision_gains == precision_gains(context.travel_gains, delay_s=0.1)
        assert context.precision_gains.x.kp == 1.0
    finally:
        session.close()


def test_integral_rate_follows_the_factor():
    """At factor 0.5 the integral grows half as fast (the loop is 0.5 x the PID, as analysed), and
    the learnt integral is not rescaled when the factor changes (no output jump)."""
    g = AutopilotGains().x
    full, half = PidAxis(g), PidAxis(g)
    for _ in range(30):
        full.update(0.05, 0.0, 1.0 / 30.0)
        half.update(0.05, 0.0, 1.0 / 30.0, factor=0.5)
    assert half.integral == pytest.approx(0.5 * full.integral, rel=1e-9)
    before = half.update(0.05, 0.0, 0.0, factor=0.5)
    after = half.update(0.05, 0.0, 0.0, factor=1.0)
    assert after - before == pytest.approx(0.5 * g.kp * 0.05, rel=1e-9)  # only P changed


def test_check_fails_on_a_bad_precision_set_naming_loop_axis_and_delay(capsys):
    """The stiffer precision gains flown at every delay (kp 1.0, kd 0.9: PM 47 deg at 100 ms, 36 deg
    at 200 ms) fail the sweep: exit 1, the message names the precision x loop and the first delay
    below 45 deg (130 ms)."""
    assert main(["--check", "--set", "precision.x.kp=1.0", "--set", "precision.x.kd=0.9"]) == 1
    out = capsys.readouterr().out
    assert "requirements NOT met" in out
    problems = out.split("requirements NOT met: ")[1].strip().split("; ")
    line = next(p for p in problems if p.startswith("precision x:"))
    assert "phase margin" in line and line.endswith("at 130 ms")
    assert not any(p.startswith(("travel", "precision y")) for p in problems)


def test_check_fails_on_a_bad_travel_gain(capsys):
    """A travel x gain that leaves too little gain margin fails with the travel x loop named."""
    assert main(["--check", "--json", "--set", "x.kd=2.5"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert not out["requirements"]["met"]
    assert any(p.startswith("travel x:") for p in out["requirements"]["problems"])
    assert not any(p.startswith("precision") for p in out["requirements"]["problems"])


def test_json_reports_every_flown_loop_over_the_sweep(capsys):
    """--json: loops -> axes -> factor -> one entry per delay of the sweep (0..200 ms, 10 ms)."""
    assert main(["--json", "--check"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "lab" and out["requirements"]["met"]
    assert set(out["loops"]) == {"travel", "precision"}
    sweep = out["loops"]["precision"]["x"]["1"]
    assert len(sweep) == 21 and sweep[-1]["delay_s"] == pytest.approx(0.2)
    assert sweep[10]["kp"] == 1.0 and sweep[11]["kp"] == 0.7  # the schedule's two sets
    assert out["requirements"]["delays_s"][-1] == pytest.approx(0.2)


def test_bad_loop_name_is_an_argparse_error():
    """--set parking.x.kp=1: unknown loop, exit 2."""
    with pytest.raises(SystemExit) as exc:
        main(["--set", "parking.x.kp=1"])
    assert exc.value.code == 2
