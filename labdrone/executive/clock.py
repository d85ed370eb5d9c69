"""Clocks of the executive: simulated time the runner advances, or monotonic wall time.

Logic never reads the wall clock itself: behaviours, decorators and the runner take a `Clock`,
so a simulated mission runs faster than real time and a test decides what time it is.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "SimClock", "PacedSimClock", "WallClock"]


@runtime_checkable
class Clock(Protocol):
    """Source of the executive's time (s): what the runner and every behaviour use.

    Behaviours only read `now`; the runner also waits for each tick slot with `sleep_until`.
    """

    def now(self) -> float:
        """Current time (s); never decreases."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return once ``now() >= t`` (s): a simulated clock jumps there, a wall clock sleeps;
        at once when ``t`` has already passed."""
        ...


class SimClock:
    """Simulated time, advanced explicitly (by the runner, once per tick).

    Parameters
    ----------
    start : float
        Initial time (s).
    """

    simulated = True

    def __init__(self, start: float = 0.0):
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance_to(self, t: float) -> None:
        """Set the time to ``t`` (s); raises ValueError if that goes backwards or is not finite."""
        if not math.isfinite(t) or t < self._t:
            raise ValueError(f"SimClock.advance_to: time must not decrease; at {self._t!r}, asked {t!r}")
        self._t = float(t)

    def sleep_until(self, t: float) -> None:
        """Jump to ``t``: simulated waits take no wall time; a time already passed is a no-op
        (as for `WallClock`), not an error."""
        if not math.isfinite(t):
            raise ValueError(f"SimClock.sleep_until: time must be finite; got {t!r}")
        if t > self._t:
            self.advance_to(t)


class PacedSimClock(SimClock):
    """Simulated time that never runs ahead of the wall clock (times ``rate``).

    For a simulated flight that real programs watch: a ground station's heartbeats, its link
    timeout and the stream rates it expects are in real seconds, so a simulation running 5x faster
    than real time would see 1 Hz heartbeats 5 simulated seconds apart and trip the ground-link
    failsafe. The simulation still steps deterministically on simulated time; only the waits
    between ticks take wall time.

    Parameters
    ----------
    start : float
        Initial simulated time (s).
    rate : float
        Simulated seconds per wall second (1.0 = real time).
    source, sleep : callable
        Monotonic seconds and a blocking sleep (tests hand in fakes).
    """

    def __init__(self, start: float = 0.0, *, rate: float = 1.0,
                 source: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"PacedSimClock.rate: expected a positive number of simulated s per wall s; got {rate!r}")
        super().__init__(start)
        self.rate = float(rate)
        self._source = source
        self._sleep = sleep
        self._sim0 = float(start)
        self._wall0 = source()

    def sleep_until(self, t: float) -> None:
        """Jump to ``t``, then sleep until the wall clock has caught up with it."""
        super().sleep_until(t)
        delay = (self.now() - self._sim0) / self.rate - (self._source() - self._wall0)
        if delay > 0.0:
            self._sleep(delay)


class WallClock:
    """Monotonic wall time measured from the clock's creation.

    Parameters
    ----------
    source : callable, default ``time.monotonic``
        Monotonic seconds.
    sleep : callable, default ``time.sleep``
        Blocks for the given seconds. Tests hand in fakes for both instead of sleeping.
    """

    simulated = False

    def __init__(self, *, source: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self._source = source
        self._sleep = sleep
        self._t0 = source()

    def now(self) -> float:
        return self._source() - self._t0

    def sleep_until(self, t: float) -> None:
        """Sleep until ``now() >= t`` (returns at once if already past)."""
        delay = t - self.now()
        if delay > 0:
            self._sleep(delay)
