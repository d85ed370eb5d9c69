"""Delayed, jittered, lossy delivery: the Wi-Fi links between the drone and the executive.

A `DelayLine` holds items with the simulated time they arrive; ``pop_until(t)`` hands over those
that have arrived by ``t``. Delay = ``delay_s`` + |N(0, ``jitter_s``)|: ``delay_s`` is the minimum
one-way delay and the mean is ``delay_s + jitter_s * sqrt(2 / pi)`` (a link never delivers early);
``ordered`` links never overtake: a late item holds back the ones behind it (one Wi-Fi hop bunches
packets rather than reordering them; TCP video is ordered by construction). An unordered link lets
items overtake (the navdata receiver would then drop stale sequence numbers).
"""

from __future__ import annotations

import heapq
import itertools
from typing import Generic, TypeVar

import numpy as np

__all__ = ["DelayLine"]

T = TypeVar("T")


class DelayLine(Generic[T]):
    """Items in flight on one link.

    Parameters
    ----------
    delay_s, jitter_s : float
        Base one-way delay and jitter (std of the extra, always positive, delay) (s).
    loss : float
        Probability that an item is lost.
    rng : numpy.random.Generator
        The link's own random stream.
    ordered : bool
        Arrival times are made non-decreasing (no overtaking).
    """

    def __init__(self, *, delay_s: float, jitter_s: float, loss: float, rng: np.random.Generator,
                 ordered: bool) -> None:
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self.loss = loss
        self.ordered = ordered
        self._rng = rng
        self._heap: list[tuple[float, int, T]] = []
        self._counter = itertools.count()
        self._last_arrival = -np.inf
        self.sent = 0
        self.lost = 0

    @property
    def last_arrival(self) -> float:
        """Arrival time of the latest item scheduled (-inf before any)."""
        return self._last_arrival

    def schedule(self, t: float, *, lossless: bool = False) -> float | None:
        """Draw the fate of an item sent at ``t``: its arrival time, or None if it is lost.

        Use with `push` when the item must carry its own arrival time (navdata, frames)."""
        self.sent += 1
        u = self._rng.random()
        extra = self.jitter_s * abs(float(self._rng.standard_normal()))  # drawn even if lost: same stream
        if not lossless and u < self.loss:
            self.lost += 1
            return None
        arrival = t + self.delay_s + extra
        if self.ordered:
            arrival = max(arrival, self._last_arrival)
        self._last_arrival = max(self._last_arrival, arrival)
        return arrival

    def push(self, arrival: float, item: T) -> None:
        """Put ``item`` in flight, arriving at ``arrival`` (from `schedule`)."""
        heapq.heappush(self._heap, (arrival, next(self._counter), item))

    def send(self, t: float, item: T, *, lossless: bool = False) -> float | None:
        """Put ``item`` on the link at time ``t``; returns its arrival time, or None if lost."""
        arrival = self.schedule(t, lossless=lossless)
        if arrival is not None:
            self.push(arrival, item)
        return arrival

    def pop_until(self, t: float) -> list[tuple[float, T]]:
        """Everything that has arrived by ``t``, as (arrival time, item), in arrival order."""
        out = []
        while self._heap and self._heap[0][0] <= t + 1e-12:
            arrival, _, item = heapq.heappop(self._heap)
            out.append((arrival, item))
        return out

    def __len__(self) -> int:
        return len(self._heap)
