"""PoseHistory: the estimate at a past instant, interpolated between filter states."""

import math

import numpy as np
import pytest

from labdrone.geometry import euler_to_matrix, rotation_angle
from labdrone.estimation.history import PoseHistory


def _state(t: float) -> np.ndarray:
    # 0.5 m/s along x, yaw turning at 0.8 rad/s, a steady 3 deg roll: exact at every instant
    return np.array([0.5 * t, 0.0, 1.0, 0.5, 0.0, 0.0, math.radians(3.0), 0.0, 0.8 * t, 0.8])


def test_interpolates_position_and_attitude_between_ticks():
    """At instants between 30 Hz states the pose matches the motion to 1e-9 m in position (linear
    motion, linear interpolation) and 1e-3 rad in attitude (SLERP between yaws 27 mrad apart of
    a rolled body: second order in the step)."""
    h = PoseHistory(span_s=2.0)
    for k in range(60):
        h.add(k / 30.0, _state(k / 30.0))
    for t in (0.51, 1.234, 1.9):
        pose = h.body_to_world(t)
        x = _state(t)
        assert np.allclose(pose[:3, 3], x[:3], atol=1e-9)
        assert rotation_angle(pose[:3, :3].T @ euler_to_matrix(x[6], x[7], x[8])) < 1e-3


def test_body_rate_of_a_turn():
    """The central difference over 0.1 s gives the 0.8 rad/s turn about the world vertical in
    body axes (rolled 3 deg: 0.8 sin 3 deg on y, 0.8 cos 3 deg on z) to 1e-3 rad/s."""
    h = PoseHistory()
    for k in range(60):
        h.add(k / 30.0, _state(k / 30.0))
    rate = h.body_rate(1.0)
    roll = math.radians(3.0)
    assert rate == pytest.approx([0.0, 0.8 * math.sin(roll), 0.8 * math.cos(roll)], abs=1e-3)


def test_outside_the_history_and_bad_states():
    """Before the oldest state, or later than the extrapolation allowance after the newest: None;
    states older than the span are dropped; non-increasing times and non-finite states are ignored."""
    h = PoseHistory(span_s=1.0, max_extrapolation_s=0.1)
    assert h.body_to_world(0.0) is None and h.body_rate(0.0) is None
    for k in range(90):
        h.add(k / 30.0, _state(k / 30.0))
    newest = 89 / 30.0
    assert h.body_to_world(newest - 1.2) is None
    assert h.body_to_world(newest + 0.05) is not None and h.body_to_world(newest + 0.2) is None
    n = len(h)
    h.add(newest, _state(newest))
    bad = _state(newest + 0.1)
    bad[0] = math.nan
    h.add(newest + 0.1, bad)
    assert len(h) == n
    with pytest.raises(ValueError, match="span_s"):
        PoseHistory(span_s=0.0)
