"""Gains: validation, ground-station parameter round trip, in-flight retuning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.autopilot import PARAMETER_TABLE, Autopilot, AutopilotGains, Setpoint
from labdrone.estimation.state import StateEstimate


def test_parameter_round_trip_and_names():
    """to_params -> with_params gives the same gains; names fit MAVLink's 16 characters."""
    g = AutopilotGains()
    params = g.to_params()
    assert set(params) == set(PARAMETER_TABLE)
    assert all(len(name) <= 16 and name.isupper() for name in params)
    assert AutopilotGains().with_params(params) == g
    changed = g.with_params({"PID_YAW_KP": 1.2, "AP_LOST_FACTOR": 0.6})
    assert changed.yaw.kp == 1.2 and changed.lost_factor == 0.6 and changed.x == g.x


def test_parameter_bounds_and_unknown_names():
    """Out-of-range values, unknown names and inconsistent limits raise ValueError naming them."""
    g = AutopilotGains()
    with pytest.raises(ValueError, match="PID_X_KP"):
        g.with_params({"PID_X_KP": 20.0})
    with pytest.raises(ValueError, match="PID_W_KP"):
        g.with_params({"PID_W_KP": 1.0})
    with pytest.raises(ValueError, match="output limits"):
        g.with_params({"PID_Z_MIN": 0.0})
    with pytest.raises(ValueError, match="lost_factor"):
        AutopilotGains(lost_factor=0.0)


def test_tum_reference_converted_to_radians():
    """tum's yaw gain 0.05 per degree is 2.865 per radian."""
    assert AutopilotGains.tum_reference().yaw.kp == pytest.approx(0.05 * 180.0 / math.pi, rel=1e-12)


def test_set_gains_in_flight_keeps_and_clamps_the_integral():
    """Retuning keeps the integrated error, clamped to the new cap, and the next command uses new gains."""
    ap = Autopilot()
    ap.set_target(Setpoint(0.0, 0.0, 1.25, 0.0))  # inside the 0.3 m integral zone
    x = np.zeros(10)
    x[2] = 1.0
    for k in range(300):
        ap.update(StateEstimate(t=k / 30, x=x, P=np.eye(10) * 1e-3, source="world"), k / 30, metric=True)
    assert ap.status.terms["z"].i > 0.02
    ap.set_gains(ap.gains.with_axis("z", kp=0.5, integral_limit=0.01))
    cmd = ap.update(StateEstimate(t=10.0, x=x, P=np.eye(10) * 1e-3, source="world"), 10.0, metric=True)
    assert ap.status.terms["z"].i == pytest.approx(0.01, rel=1e-9)
    assert cmd.gaz == pytest.approx(0.5 * 0.25 + 0.01, rel=1e-9)
