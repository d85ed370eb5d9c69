"""The reached rule (enter within 0.2 m / 5 deg, stay within 0.5 m for 2 s) on a fake clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.autopilot import Autopilot, ReachCriteria, ReachMonitor, Setpoint
from labdrone.estimation.state import StateEstimate

DEG = math.radians(1.0)


def test_enter_hold_and_reach():
    """Entered at 0.15 m, held at 0.4 m, reached exactly 2 s after entry; latched completion time."""
    m = ReachMonitor()
    m.update(0.3, 0.0, 0.0)  # outside the entry radius
    assert not m.holding and m.hold_time(0.0) == 0.0
    m.update(0.15, 2 * DEG, 1.0)  # enters
    assert m.holding
    for k in range(1, 20):
        m.update(0.4, 4 * DEG, 1.0 + 0.1 * k)  # drifts out to 0.4 m: still within the stay radius
    assert m.hold_time(2.9) == pytest.approx(1.9) and not m.reached(2.9)
    m.update(0.4, 4 * DEG, 3.0)
    assert m.reached(3.0) and m.completed_at == pytest.approx(3.0)


def test_leaving_the_stay_region_drops_the_hold():
    """0.6 m (> 0.5 m) or 6 deg (> 5 deg) drops the hold; it must enter within 0.2 m again."""
    m = ReachMonitor()
    m.update(0.1, 0.0, 0.0)
    m.update(0.6, 0.0, 1.0)
    assert not m.holding and m.exits == 1
    m.update(0.3, 0.0, 1.5)  # inside 0.5 m but not re-entered
    assert not m.holding
    m.update(0.1, 0.0, 2.0)
    m.update(0.1, 6 * DEG, 2.5)
    assert not m.holding and m.exits == 2
    m.update(0.1, 0.0, 3.0)
    m.update(0.1, 0.0, 4.9)
    assert not m.reached(4.9)
    m.update(0.1, 0.0, 5.0)
    assert m.reached(5.0)


def test_hold_time_counts_only_evaluated_states():
    """Querying far past the last evaluated state does not add time; invalidate drops the hold."""
    m = ReachMonitor()
    m.update(0.1, 0.0, 0.0)
    m.update(0.1, 0.0, 1.0)
    assert m.hold_time(10.0) == pytest.approx(1.0)
    assert m.hold_time(0.5) == pytest.approx(0.5)
    m.invalidate()
    assert m.hold_time(10.0) == 0.0 and not m.reached(10.0)


def test_custom_criteria_and_validation():
    """Criteria are configurable; a stay region smaller than the entry region is rejected."""
    m = ReachMonitor(ReachCriteria(reach_distance=0.05, stay_distance=0.1, stay_time=0.5))
    m.update(0.08, 0.0, 0.0)
    assert not m.holding
    with pytest.raises(ValueError, match="stay region"):
        ReachCriteria(reach_distance=0.3, stay_distance=0.2)


def _state(t, position, yaw):
    x = np.zeros(10)
    x[0:3], x[8] = position, yaw
    return StateEstimate(t=t, x=x, P=np.eye(10), source="world")


def test_autopilot_reached_across_plus_minus_180():
    """A target at 180 deg with the drone at -178 deg counts as within 2 deg and completes after 2 s."""
    ap = Autopilot()
    ap.set_target(Setpoint(1.0, 2.0, 1.5, math.pi))
    t = 0.0
    for _ in range(61):  # 0 .. 2.0 s at 30 Hz
        ap.update(_state(t, (1.05, 2.0, 1.5), math.radians(-178.0)), t)
        t += 1 / 30
    assert ap.reached(t) and ap.hold_time(t) == pytest.approx(2.0, abs=1e-9)
    assert ap.status.yaw_error == pytest.approx(math.radians(-2.0), abs=1e-12)


def test_autopilot_stale_state_drops_the_hold_and_new_target_resets():
    """A stale state mid-hold sends hover and restarts the hold; a new target clears the reached state."""
    ap = Autopilot()
    ap.set_target(Setpoint(0.0, 0.0, 1.0, 0.0))
    for k in range(40):
        ap.update(_state(k / 30, (0.0, 0.0, 1.0), 0.0), k / 30)
    assert ap.hold_time(39 / 30) == pytest.approx(39 / 30)
    assert ap.update(_state(1.0, (0.0, 0.0, 1.0), 0.0), 1.5).hover
    assert ap.hold_time(1.5) == 0.0
    for k in range(61):
        ap.update(_state(2.0 + k / 30, (0.0, 0.0, 1.0), 0.0), 2.0 + k / 30)
    assert ap.reached(4.0)
    ap.set_target(Setpoint(2.0, 0.0, 1.0, 0.0))
    assert not ap.reached(4.0) and ap.completed_at is None
