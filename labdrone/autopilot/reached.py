"""The "reached" rule of a goto: get close, then stay close for a time (tum_ardrone ``KIFlyTo``).

A target is *entered* when the drone comes within ``reach_distance`` and ``reach_angle`` of it,
then *held* as long as it stays within ``stay_distance`` and ``stay_angle``; it is *reached* once
it has been held for ``stay_time``. Leaving the stay region drops the hold (it must be entered
again). tum's defaults: 0.2 m and 5 deg, then 0.5 m (and 5 deg) for 2 s.

Departures from tum: the yaw error is wrapped (tum compared raw yaws, so a target past ±180 deg
never completed); time comes from the caller's clock, never the wall clock; and the hold only
counts time covered by evaluated states: a stale state (no fresh estimate) drops the hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from labdrone.autopilot.checks import check_nonnegative

__all__ = ["ReachCriteria", "ReachMonitor"]


@dataclass(frozen=True)
class ReachCriteria:
    """Thresholds of the reached rule (m, rad, s).

    Attributes
    ----------
    reach_distance, reach_angle : float
        Entry: distance (m) and absolute wrapped yaw error (rad) both below these.
    stay_distance, stay_angle : float
        Hold: the drone must stay within these (>= the entry thresholds).
    stay_time : float
        Hold time (s) after which the target is reached.
    """

    reach_distance: float = 0.2
    reach_angle: float = math.radians(5.0)
    stay_distance: float = 0.5
    stay_angle: float = math.radians(5.0)
    stay_time: float = 2.0

    def __post_init__(self) -> None:
        for name in ("reach_distance", "reach_angle", "stay_distance", "stay_angle", "stay_time"):
            check_nonnegative(f"ReachCriteria.{name}", getattr(self, name))
        if self.stay_distance < self.reach_distance or self.stay_angle < self.reach_angle:
            raise ValueError(
                "ReachCriteria: the stay region must contain the entry region; got "
                f"reach {self.reach_distance} m / {self.reach_angle} rad, "
                f"stay {self.stay_distance} m / {self.stay_angle} rad"
            )


class ReachMonitor:
    """Tracks entry, hold and completion of one target over the caller's clock.

    Call `update` with each evaluated state's errors, `invalidate` when no fresh state is
    available, `reset` on a new target.
    """

    def __init__(self, criteria: ReachCriteria = ReachCriteria()) -> None:
        self.criteria = criteria
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new target)."""
        self._entered_at: float | None = None
        self._last_t: float | None = None
        self._completed_at: float | None = None
        self.exits = 0  # times the hold was lost after an entry

    def update(self, distance: float, angle_error: float, t: float) -> None:
        """Evaluate one state: ``distance`` (m) and wrapped yaw error (rad) at time ``t`` (s)."""
        c = self.criteria
        d, a = float(distance), abs(float(angle_error))
        if self._entered_at is None:
            if d < c.reach_distance and a < c.reach_angle:
                self._entered_at = t
        elif d > c.stay_distance or a > c.stay_angle:
            self._entered_at = None
            self.exits += 1
        self._last_t = t
        if self._completed_at is None and self.hold_time(t) >= c.stay_time:
            self._completed_at = t

    def invalidate(self) -> None:
        """No fresh state: the hold cannot be vouched for and is dropped."""
        if self._entered_at is not None:
            self._entered_at = None
            self.exits += 1

    @property
    def holding(self) -> bool:
        """True while inside the stay region after an entry."""
        return self._entered_at is not None

    def hold_time(self, t: float) -> float:
        """How long (s) the target has been held, counted up to the last evaluated state <= t."""
        if self._entered_at is None or self._last_t is None:
            return 0.0
        return max(0.0, min(float(t), self._last_t) - self._entered_at)

    def reached(self, t: float) -> bool:
        """True while the target is held and has been for at least ``stay_time``."""
        return self.holding and self.hold_time(t) >= self.criteria.stay_time

    @property
    def completed_at(self) -> float | None:
        """First time (s) the target was reached (latched until `reset`), else None."""
        return self._completed_at
