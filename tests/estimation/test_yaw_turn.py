"""A turn the model did not predict (a hand turning the drone, thesis §3.8.1's yaw kicks) is
followed from the navdata yaw instead of gated away or re-anchored (navdata_model docstring)."""

import math

import numpy as np
import pytest

from labdrone.drone.types import Command
from labdrone.estimation import Estimator
from labdrone.estimation.model import YAW, YAW_RATE
from labdrone.estimation.navdata_model import NavdataObserver
from labdrone.estimation.noise import MeasurementNoise
from labdrone.geometry import make_transform

from .test_navdata_model import _nav, _rows

TURN = math.radians(60.0)  # over 1 s, smooth: peak rate 120 deg/s


def _profile(t: float) -> float:
    u = min(max(t, 0.0), 1.0)
    return TURN * (u - math.sin(2.0 * math.pi * u) / (2.0 * math.pi))


def test_continuous_turn_without_pose_source_is_a_turn_not_a_reanchor():
    """Anchored mode, the filter held at yaw 0: once the navdata yaw is 3 deg (and 3 sigma) off, the
    packet's yaw comes out of the stack as a turn, the anchor stays, the gyro's yaw is what it says."""
    obs = NavdataObserver(MeasurementNoise())
    x = np.zeros(10)
    turns = []
    for k in range(201):
        t = 0.005 * k
        m = obs.measure(_nav(t, k + 1, yaw=_profile(t)), x, 0.1, 1e-6, tracking=False)
        if not math.isnan(m.turn_yaw):
            assert YAW not in _rows(m)
            turns.append((t, m.turn_yaw, m.turn_dv))
    assert turns and obs.yaw_nav_ref == 0.0  # never re-anchored
    t, yaw, dv = turns[-1]
    assert yaw == pytest.approx(_profile(t), abs=1e-9) and dv == pytest.approx(yaw, abs=1e-9)
    assert math.degrees(turns[0][1]) >= 3.0


def test_a_step_of_the_navdata_yaw_still_reanchors():
    """A 30 deg step between two packets (5 ms: 6000 deg/s) is the navdata's, not a turn: re-anchored."""
    obs = NavdataObserver(MeasurementNoise())
    x = np.zeros(10)
    obs.measure(_nav(0.0, 1, yaw=0.0), x, 0.1, 1e-6, tracking=False)
    m = obs.measure(_nav(0.005, 2, yaw=math.radians(30.0)), x, 0.1, 1e-6, tracking=False)
    assert math.isnan(m.turn_yaw) and YAW not in _rows(m) and obs.yaw_nav_ref == pytest.approx(math.radians(30.0))


def test_tracking_mode_turn_is_taken_out_of_the_rate_row():
    """While a pose source tracks, a window rate over 20 deg/s (and 3 sigma) with 0 predicted is a
    turn: no yaw-rate row (it would gate the whole packet), the yaw the gyro implies instead."""
    obs = NavdataObserver(MeasurementNoise())
    x = np.zeros(10)
    seen = []
    for k in range(101):
        t = 0.005 * k
        m = obs.measure(_nav(t, k + 1, yaw=_profile(t)), x, 0.1, 1e-6, tracking=True, yaw_rate_var=1e-4)
        if not math.isnan(m.turn_yaw):
            assert YAW_RATE not in _rows(m)
            seen.append((t, m.turn_yaw))
    # the windows chain: each turn starts from the previous turn's yaw (the filter is held at 0
    # here), so between the first and the last turn they add up the navdata increment exactly
    assert len(seen) >= 3
    assert seen[-1][1] - seen[0][1] == pytest.approx(_profile(seen[-1][0]) - _profile(seen[0][0]), abs=1e-9)


def _fly_turn(est: Estimator) -> float:
    """Hover at the origin; a pose source (a landmark at 2 m) sees the drone, yaw 0, until the turn
    starts at 1 s (the turn throws the landmark out of view), then navdata only; the navdata yaw
    turns 60 deg in 1 s. Returns the estimate's yaw error (deg) at 3 s."""
    est.reset(position=np.array([0.0, 0.0, 1.0]))
    landmark = make_transform(np.eye(3), np.array([2.0, 0.0, 1.0]))
    c2w = make_transform(np.eye(3), np.array([0.0, 0.0, 1.0])) @ est.camera_to_body["front"]
    cov = np.diag([1e-4] * 3 + [math.radians(1.0) ** 2] * 3)
    for k in range(600):
        t = 0.005 * k
        if k % 6 == 0:
            est.add_command(t, Command.hover_command())
            if t < 1.0:
                est.add_object_pose(t, np.linalg.inv(landmark) @ c2w, landmark, cov)
        est.add_navdata(_nav(t, k + 1, yaw=_profile(t - 1.0)))
    return math.degrees(math.remainder(est.state().x[YAW] - TURN, 2 * math.pi))


def test_estimator_follows_an_uncommanded_turn_after_the_pose_source_is_lost():
    """The turn starts while the pose source still counts as tracking (0.5 s after its last pose):
    the estimate ends within 1 deg of it. With the turn test switched off (the old rules: the rate
    row gates the packets, then the 10 deg re-anchor freezes the error) it ends > 10 deg short."""
    est = Estimator()
    assert _fly_turn(est) == pytest.approx(0.0, abs=1.0)
    assert est.navdata_observer.turns > 0
    old = Estimator()
    old.navdata_observer = NavdataObserver(old.noise, turn_min_deg=math.inf, turn_min_deg_s=math.inf)
    assert abs(_fly_turn(old)) > 10.0
