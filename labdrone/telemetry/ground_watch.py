"""Ground link watch: is a ground station still there? (issue 6 item 5)

Ground stations send HEARTBEAT (type MAV_TYPE_GCS) at 1 Hz. The link counts as lost only after a
ground station was seen once and then stayed silent longer than ``timeout_s`` (default 5 s, the
ArduPilot figure): flying without any ground station is allowed, losing the one that was
watching is a failsafe the tree reacts to.
"""

from __future__ import annotations

import math

__all__ = ["GroundLinkWatch", "MAV_TYPE_GCS"]

MAV_TYPE_GCS = 6


class GroundLinkWatch:
    """Times of the last ground heartbeat per ground station, on the executive clock.

    At most ``max_sources`` stations are remembered (the one heard longest ago is forgotten), so
    heartbeats from spoofed system ids cannot grow the table; the newest heartbeat time is kept
    as it comes, so the per-tick verdict costs the same whatever the number of stations.
    """

    def __init__(self, *, timeout_s: float = 5.0, max_sources: int = 16) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"GroundLinkWatch.timeout_s: expected a positive time (s); got {timeout_s!r}")
        if max_sources < 1:
            raise ValueError(f"GroundLinkWatch.max_sources: expected at least 1; got {max_sources!r}")
        self.timeout_s = float(timeout_s)
        self.max_sources = int(max_sources)
        self._last: dict[tuple[int, int], float] = {}  # insertion order = least recently heard first
        self._newest: float | None = None

    def heartbeat(self, source: tuple[int, int], t: float) -> bool:
        """Record a ground heartbeat from (sysid, compid) at ``t`` (s); True if it is a new station."""
        previous = self._last.pop(source, None)
        if previous is None and len(self._last) >= self.max_sources:
            del self._last[next(iter(self._last))]
        self._last[source] = t if previous is None else max(t, previous)
        if self._newest is None or t > self._newest:
            self._newest = t
        return previous is None

    @property
    def seen(self) -> bool:
        """A ground station has been heard at least once."""
        return self._newest is not None

    def last_heartbeat(self) -> float | None:
        """Time (s) of the newest ground heartbeat, None if none yet."""
        return self._newest

    def lost(self, t: float) -> bool:
        """True when one was seen and none has been heard for more than ``timeout_s`` at ``t``."""
        last = self._newest
        return last is not None and t - last > self.timeout_s
