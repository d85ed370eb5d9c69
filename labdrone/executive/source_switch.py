"""Which localisation source feeds the EKF: the world source far, the homography near (thesis §3.7.3).

The thesis hands over from PTAM to the instrument's homography when the drone comes close to the
instrument (PTAM loses its map points there) and back when it moves away. Feeding both at once
would make the filter average two frames that disagree by the landmark's placement error, so at
any moment one of them corrects the pose: `SourceSwitch` decides which, with hysteresis so that a
distance hovering around one threshold does not make it chatter:

- "world" -> the object label when the object is tracked nearer than ``near_m``;
- object -> "world" when it is tracked farther than ``far_m`` (> ``near_m``), or when it has not
  been tracked for ``lost_s`` (a kick threw it out of view: the world source takes over at once
  and the object comes back through the same rule when it is seen again).

Every hand-over is kept in `events` (time, new source, reason) for the flight record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["SwitchEvent", "SourceSwitch", "WORLD"]

WORLD = "world"


@dataclass(frozen=True)
class SwitchEvent:
    """A hand-over at clock time ``t`` (s) to ``source``, and why."""

    t: float
    source: str
    reason: str


class SourceSwitch:
    """Hysteresis between the world source and one object source at a time.

    Parameters (keyword-only)
    ----------
    near_m : float
        Tracked object distance (m, camera to object centre) below which the object takes over.
    far_m : float
        Distance above which the world source takes over again; must exceed ``near_m``.
    lost_s : float
        Object not tracked for this long (s): back to the world source.
    """

    def __init__(self, *, near_m: float = 2.3, far_m: float = 2.8, lost_s: float = 0.4) -> None:
        for name, v in (("near_m", near_m), ("far_m", far_m), ("lost_s", lost_s)):
            if not (v > 0.0):
                raise ValueError(f"SourceSwitch: {name} must be > 0; got {v!r}")
        if not far_m > near_m:
            raise ValueError(f"SourceSwitch: far_m must exceed near_m for hysteresis; got near {near_m}, far {far_m}")
        self.near_m = float(near_m)
        self.far_m = float(far_m)
        self.lost_s = float(lost_s)
        self.mode = WORLD
        self.events: list[SwitchEvent] = []
        self._last_seen = -math.inf

    def _switch(self, t: float, source: str, reason: str) -> None:
        if source != self.mode:
            self.mode = source
            self.events.append(SwitchEvent(t, source, reason))

    def update(self, t: float, label: str | None, distance: float | None, *, always_near: bool = False) -> str:
        """One frame's evidence at clock time ``t`` (s) and the source in charge after it.

        Parameters
        ----------
        label : str or None
            The object source this frame is about ("object", "pad"); None when no object is
            being tracked at all (perception idle).
        distance : float or None
            Camera-object distance (m) when the object was found in this frame, else None.
        always_near : bool
            The object takes over at any distance (the pad under the bottom camera, where the
            world source sees nothing).
        """
        if label is None:
            if self.mode != WORLD:
                self._switch(t, WORLD, "object tracking stopped")
            return self.mode
        if distance is not None:
            self._last_seen = t
            if self.mode == label:
                if distance > self.far_m and not always_near:
                    self._switch(t, WORLD, f"{label} at {distance:.2f} m > {self.far_m:.2f} m")
            elif always_near or distance < self.near_m:
                self._switch(t, label, f"{label} tracked at {distance:.2f} m")
        elif self.mode == label and t - self._last_seen > self.lost_s:
            self._switch(t, WORLD, f"{label} not tracked for {t - self._last_seen:.2f} s")
        return self.mode

    def feeds(self, source: str) -> bool:
        """Whether poses of ``source`` ("world" or an object label) go to the EKF now."""
        return self.mode == source
