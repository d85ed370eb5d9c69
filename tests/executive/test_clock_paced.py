"""A paced simulated clock keeps simulated time from running ahead of the wall clock."""

import pytest

from labdrone.executive.clock import PacedSimClock
from labdrone.executive.session import open_session


class FakeWall:
    def __init__(self):
        self.t = 100.0
        self.slept = []

    def source(self):
        return self.t

    def sleep(self, dt):
        self.slept.append(dt)
        self.t += dt


def test_paced_clock_sleeps_until_wall_time_catches_up():
    """Ticks of 1/30 s with no work in between take 1/30 s of wall time each at rate 1,
    half that at rate 2; work longer than a tick makes it sleep nothing."""
    wall = FakeWall()
    clock = PacedSimClock(rate=1.0, source=wall.source, sleep=wall.sleep)
    for k in range(1, 31):
        clock.sleep_until(k / 30)
    assert clock.now() == pytest.approx(1.0)
    assert wall.t - 100.0 == pytest.approx(1.0, abs=1e-9)  # wall caught up exactly
    wall.t += 0.5  # a slow tick: behind schedule
    n = len(wall.slept)
    clock.sleep_until(1.0 + 1 / 30)
    assert len(wall.slept) == n  # no sleep while behind
    fast = FakeWall()
    clock2 = PacedSimClock(rate=2.0, source=fast.source, sleep=fast.sleep)
    clock2.sleep_until(1.0)
    assert fast.t - 100.0 == pytest.approx(0.5)


def test_paced_clock_refuses_a_bad_rate():
    """The rate must be a positive number."""
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="PacedSimClock.rate"):
            PacedSimClock(rate=bad)


def test_session_paces_the_simulator_only_when_asked():
    """open_session(realtime=True) gives the simulated drone a paced clock; the default does not."""
    fast = open_session("stub")
    paced = open_session("stub", realtime=True)
    try:
        assert type(fast.services.clock).__name__ == "SimClock"
        assert isinstance(paced.services.clock, PacedSimClock)
    finally:
        for s in (fast, paced):
            s.services.drone.close()
