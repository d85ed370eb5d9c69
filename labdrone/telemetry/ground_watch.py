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
    """Times of the last ground heartbeat per ground station, on the executive clock."""

    def __init__(self, *, timeout_s: float = 5.0) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"GroundLinkWatch.timeout_s: expected a positive time (s); got {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self._last: dict[tuple[int, int], float] = {}

    def heartbeat(self, source: tuple[int, int], t: float) -> bool:
        """Record a ground heartbeat from (sysid, compid) at ``t`` (s); True if it is a new station."""
        new = source not in self._last
        self._last[source] = max(t, self._last.get(source, -math.inf))
        return new

    @property
    def seen(self) -> bool:
        """A ground station has been heard at least once."""
        return bool(self._last)

    def last_heartbeat(self) -> float | None:
        """Time (s) of the newest ground heartbeat, None if none yet."""
        return max(self._last.values()) if self._last else None

    def lost(self, t: float) -> bool:
        """True when one was seen and none has been heard for more than ``timeout_s`` at ``t``."""
        last = self.last_heartbeat()
        return last is not None and t - last > self.timeout_s
