"""The estimator's output: the drone's state in the world frame with its covariance."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["STATE_NAMES", "StateEstimate"]

# Order of the 10-state vector, thesis eq. 3.1 (angles in rad here, not degrees).
STATE_NAMES: tuple[str, ...] = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "yaw_rate")


@dataclass(frozen=True, eq=False)
class StateEstimate:
    """The EKF state at time ``t``.

    Attributes
    ----------
    t : float
        Time the estimate refers to (s, executive clock); for the autopilot this is
        "now + command delay".
    x : ndarray (10,)
        (x, y, z, vx, vy, vz, roll, pitch, yaw, yaw_rate): m, m/s in the world frame; rad, rad/s.
    P : ndarray (10, 10)
        Covariance of ``x``, symmetric positive definite.
    source : str
        Localisation source that last corrected the pose ("world", "object", "face", "none").
    """

    t: float
    x: NDArray[np.float64] = field(repr=False)
    P: NDArray[np.float64] = field(repr=False)
    source: str = "none"

    @property
    def position(self) -> NDArray[np.float64]:
        return self.x[0:3]

    @property
    def velocity(self) -> NDArray[np.float64]:
        return self.x[3:6]

    @property
    def roll(self) -> float:
        return float(self.x[6])

    @property
    def pitch(self) -> float:
        return float(self.x[7])

    @property
    def yaw(self) -> float:
        return float(self.x[8])

    @property
    def yaw_rate(self) -> float:
        return float(self.x[9])
