"""Clocks of the executive: simulated time the runner advances, or monotonic wall time.

Logic never reads the wall clock itself: behaviours, decorators and the runner take a `Clock`,
so a simulated mission runs faster than real time and a test decides what time it is.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "SimClock", "WallClock"]


@runtime_checkable
class Clock(Protocol):
    """Source of the executive's time (s)."""

    def now(self) -> float:
        """Current time (s); never decreases."""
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
        """Jump to ``t``: simulated waits take no wall time."""
        self.advance_to(t)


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
