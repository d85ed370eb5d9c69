"""The navdata the tick loop drained this tick, for behaviours to read without touching the link.

`Drone.poll_navdata` hands each sample out once. The runner calls `NavdataCache.drain` once per
tick, before the tree ticks (a before-tick hook); behaviours and later services (the estimator)
then read `latest`, `this_tick` and `age` from the cache.
"""

from __future__ import annotations

import math

from labdrone.drone.interface import Drone
from labdrone.drone.types import NavdataSample

__all__ = ["NavdataCache"]


class NavdataCache:
    """Newest navdata sample and the samples of the current tick.

    Attributes
    ----------
    latest : NavdataSample or None
        Newest sample ever received.
    this_tick : tuple of NavdataSample
        Samples drained at the last `drain` call, oldest first.
    last_drain_t : float
        Clock time of the last `drain` (s); NaN before the first.
    """

    __slots__ = ("latest", "this_tick", "last_drain_t", "received")

    def __init__(self) -> None:
        self.latest: NavdataSample | None = None
        self.this_tick: tuple[NavdataSample, ...] = ()
        self.last_drain_t = math.nan
        self.received = 0

    def drain(self, drone: Drone, t: float) -> None:
        """Take every sample the drone has received since the last call (hook signature: tick time)."""
        samples = drone.poll_navdata()
        self.ingest(samples, t)

    def ingest(self, samples: list[NavdataSample], t: float) -> None:
        """Store ``samples`` (oldest first) drained at clock time ``t`` (s)."""
        self.this_tick = tuple(samples)
        self.received += len(samples)
        if samples:
            newest = max(samples, key=lambda s: s.t_received)
            if self.latest is None or newest.t_received >= self.latest.t_received:
                self.latest = newest
        self.last_drain_t = t

    def age(self, now: float) -> float:
        """Time since the newest sample was received (s); +inf before any sample."""
        if self.latest is None:
            return math.inf
        return now - self.latest.t_received
