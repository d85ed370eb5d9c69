"""The mission's precision-hold gains (inspection, pad alignment) keep stability margins in the
autopilot's own loop analysis (python-control, the prediction model with the Padé delay)."""

from __future__ import annotations

from labdrone.autopilot import AutopilotGains
from labdrone.autopilot.loop_analysis import analyse_axis
from labdrone.executive.mission import precision_gains


def test_precision_gains_margins():
    """At the 100 ms command delay: PM >= 40 deg and GM >= 10 dB on x and y; still stable with
    GM >= 6 dB at 200 ms (the figures in `precision_gains`' docstring, with slack of 1 deg/dB)."""
    gains = precision_gains(AutopilotGains())
    for axis in ("x", "y"):
        at_100 = analyse_axis(axis, gains, delay_s=0.1, step=False)
        at_200 = analyse_axis(axis, gains, delay_s=0.2, step=False)
        assert at_100.stable and at_100.phase_margin_deg >= 40.0 and at_100.gain_margin_db >= 10.0
        assert at_200.stable and at_200.gain_margin_db >= 6.0


def test_only_the_horizontal_loops_change():
    """Height and yaw loops, the lost factor and scale factors stay the travel ones."""
    travel = AutopilotGains()
    precise = precision_gains(travel)
    assert precise.z == travel.z and precise.yaw == travel.yaw and precise.lost_factor == travel.lost_factor
    assert precise.x.kp > travel.x.kp and precise.x.integral_zone == travel.x.integral_zone
