"""The estimation fixes the mission needed: navdata velocities without optical flow carry no
weight (the VISION state bit), so a drone hovering over the plain floor is not pulled along by
the firmware's inertial dead reckoning."""

from __future__ import annotations

import numpy as np

from labdrone.drone.types import ControlState, NavdataSample, StateBit
from labdrone.estimation import MeasurementNoise, NavdataObserver
from labdrone.estimation.model import VX, VY


def _sample(state: StateBit) -> NavdataSample:
    return NavdataSample(t_capture=1.0, t_received=1.03, seq=1, state=state, control_state=ControlState.HOVERING,
                         battery=0.9, roll=0.0, pitch=0.0, yaw=0.0, altitude=1.0, vx=0.3, vy=-0.2)


def _velocity_std(state: StateBit) -> np.ndarray:
    noise = MeasurementNoise()
    m = NavdataObserver(noise).measure(_sample(state), np.zeros(10), 0.1, 1e-4, tracking=False)
    rows = [list(m.index).index(VX), list(m.index).index(VY)]
    return np.sqrt(np.diag(m.R)[rows]), noise.nav_velocity


def test_flow_velocities_keep_their_noise():
    """With the VISION bit (flow available) vx, vy are observed with the navdata velocity noise."""
    std, nominal = _velocity_std(StateBit.FLYING | StateBit.VISION)
    np.testing.assert_allclose(std, nominal)


def test_dead_reckoned_velocities_are_left_out():
    """Without the VISION bit (no flow: plain floor, out of range) their std is 100 m/s: at 200 Hz
    that still weighs less than one 0.2 m/s flow sample every two seconds."""
    std, nominal = _velocity_std(StateBit.FLYING)
    np.testing.assert_allclose(std, 100.0)
    assert 200.0 / std[0] ** 2 < 0.5 / nominal**2
