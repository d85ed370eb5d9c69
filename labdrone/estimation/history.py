"""The estimate at a past instant: a short history of filter states, interpolated.

Camera images are captured ~100 ms before they reach the executive (video latency), while the
filter runs at the newest navdata. Whatever relates an image to the drone's pose -- the tracker's
predicted homography (the camera's motion between two captures), the camera's angular rate at a
capture (rolling shutter), a landmark placed from an image -- needs the pose *at the capture
time*, not the newest one. `PoseHistory` keeps the filter's states of the last ``span_s``
seconds (one per executive tick) and interpolates between the two that bracket an instant:
position linearly, attitude by the shortest rotation between them (SLERP, scipy's `Slerp`).
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from labdrone.geometry import euler_to_matrix, make_transform

__all__ = ["PoseHistory"]


class PoseHistory:
    """States (t, x) of the filter over the last ``span_s`` seconds, queried at past instants.

    Parameters
    ----------
    span_s : float
        How far back the history reaches (s); older states are dropped.
    max_extrapolation_s : float
        An instant up to this much after the newest state (s) is answered with the newest pose
        (the filter runs on navdata ~30 ms behind the clock); later ones, and instants before
        the oldest state, give None.
    """

    def __init__(self, *, span_s: float = 2.0, max_extrapolation_s: float = 0.1) -> None:
        if not (math.isfinite(span_s) and span_s > 0.0):
            raise ValueError(f"PoseHistory: span_s must be a finite number > 0 (s); got {span_s!r}")
        if not (math.isfinite(max_extrapolation_s) and max_extrapolation_s >= 0.0):
            raise ValueError(f"PoseHistory: max_extrapolation_s must be finite and >= 0 (s); got {max_extrapolation_s!r}")
        self.span_s = float(span_s)
        self.max_extrapolation_s = float(max_extrapolation_s)
        self._t: list[float] = []
        self._position: list[NDArray[np.float64]] = []
        self._rotation: list[NDArray[np.float64]] = []  # body -> world (3, 3)

    def __len__(self) -> int:
        return len(self._t)

    def add(self, t: float, x: NDArray[np.float64]) -> None:
        """The filter state ``x`` (10,) at ``t`` (s). A state not newer than the newest is
        ignored (the filter's time only moves forward); states older than ``span_s`` go."""
        t = float(t)
        if not math.isfinite(t) or (self._t and t <= self._t[-1]):
            return
        x = np.asarray(x, dtype=float)
        if x.shape[0] < 9 or not np.all(np.isfinite(x[:9])):
            return
        self._t.append(t)
        self._position.append(x[0:3].copy())
        self._rotation.append(euler_to_matrix(float(x[6]), float(x[7]), float(x[8])))
        cut = bisect.bisect_left(self._t, t - self.span_s)
        if cut > 0:
            del self._t[:cut], self._position[:cut], self._rotation[:cut]

    def body_to_world(self, t: float) -> NDArray[np.float64] | None:
        """(4, 4) body pose at ``t`` (s), or None when ``t`` is outside the history."""
        ts = self._t
        if not ts or not math.isfinite(t) or t < ts[0] or t > ts[-1] + self.max_extrapolation_s:
            return None
        i = bisect.bisect_right(ts, t)
        if i >= len(ts):
            return make_transform(self._rotation[-1], self._position[-1])
        if i == 0:
            return make_transform(self._rotation[0], self._position[0])
        t0, t1 = ts[i - 1], ts[i]
        a = (t - t0) / (t1 - t0)
        position = (1.0 - a) * self._position[i - 1] + a * self._position[i]
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([self._rotation[i - 1], self._rotation[i]])))
        return make_transform(slerp([a]).as_matrix()[0], position)

    def body_rate(self, t: float, *, window_s: float = 0.1) -> NDArray[np.float64] | None:
        """(3,) angular velocity of the body at ``t`` (rad/s, body frame FLU): the rotation
        between the poses at ``t -+ window_s / 2``, over ``window_s`` (a central difference; a
        window of a few ticks averages the attitude noise). None outside the history."""
        if not self._t:
            return None
        t0, t1 = t - 0.5 * float(window_s), min(t + 0.5 * float(window_s), self._t[-1])
        if t1 <= t0:
            return None
        before, after = self.body_to_world(t0), self.body_to_world(t1)
        if before is None or after is None:
            return None
        return Rotation.from_matrix(before[:3, :3].T @ after[:3, :3]).as_rotvec() / (t1 - t0)
