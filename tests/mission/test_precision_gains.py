"""The mission's precision-hold gains (inspection, pad alignment) keep stability margins in the
autopilot's own loop analysis (python-control, the prediction model with the Padé delay)."""

from __future__ import annotations

from labdrone.autopilot import AutopilotGains
from labdrone.autopilot.loop_analysis import analyse_axis, firmware_scaled_params
from labdrone.executive.mission import precision_gains
from labdrone.lab import default_lab_path, load_lab


def test_precision_gains_margins():
    """On the plant the lab configures (12 deg per unit command): PM >= 45 deg and GM >= 10 dB on
    x and y at the 100 ms command delay, still stable with GM >= 6 dB at 200 ms; on tum's 24 deg
    plant (twice the loop gain) still stable with GM >= 6 dB at 100 ms (the docstring's 47 deg /
    13.0 dB, 7.9 dB and 7.0 dB, with about 1 dB of slack)."""
    gains = precision_gains(AutopilotGains())
    plant = firmware_scaled_params(limits=load_lab(default_lab_path()).firmware)
    for axis in ("x", "y"):
        at_100 = analyse_axis(axis, gains, delay_s=0.1, params=plant, step=False)
        at_200 = analyse_axis(axis, gains, delay_s=0.2, params=plant, step=False)
        assert at_100.stable and at_100.phase_margin_deg >= 45.0 and at_100.gain_margin_db >= 10.0
        assert at_200.stable and at_200.gain_margin_db >= 6.0
        tum = analyse_axis(axis, gains, delay_s=0.1, step=False)
        assert tum.stable and tum.gain_margin_db >= 6.0


def test_only_the_horizontal_loops_change():
    """Height and yaw loops, the lost factor and scale factors stay the travel ones."""
    travel = AutopilotGains()
    precise = precision_gains(travel)
    assert precise.z == travel.z and precise.yaw == travel.yaw and precise.lost_factor == travel.lost_factor
    assert precise.x.kp > travel.x.kp and precise.x.integral_zone == travel.x.integral_zone
