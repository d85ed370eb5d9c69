"""Constants of the AR.Drone prediction model (thesis eq. 3.2-3.6) and of its firmware limits.

The model is the tum_ardrone one (reference/tum-ardrone.md, ``DroneKalmanFilter.cpp``); its
constants c1..c8 are kept with their original values and units so a reader can compare them with
the source. There angles are in degrees:

- roll/pitch:  d(phi)/dt   = c3 * (c4 * clip(u_roll, +-0.5) - phi)        [deg, deg/s]
- yaw rate:    d(psidot)/dt = c5 * (c6 * u_yaw - psidot)                  [deg/s, deg/s^2]
- horizontal:  dv/dt        = c1 * (c2 * f - v),  f = horizontal part of the thrust axis  [m/s]
- vertical:    dvz/dt       = c7 * (c8 * u_gaz * k - vz), k = 2 when u_gaz < 0            [m/s]

Code using these converts degrees to radians at its edge; the state is SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["PredictionParams", "FirmwareLimits"]


@dataclass(frozen=True)
class PredictionParams:
    """tum_ardrone's prediction-model constants (dynamic_reconfigure defaults)."""

    c1: float = 0.58  # 1/s, horizontal velocity lag
    c2: float = 17.5  # m/s per unit horizontal thrust component
    c3: float = 7.0  # 1/s, roll/pitch lag
    c4: float = 24.0  # deg per unit roll/pitch command
    c5: float = 25.0  # 1/s, yaw-rate lag
    c6: float = 90.0  # deg/s per unit yaw command
    c7: float = 0.8  # 1/s, vertical velocity lag
    c8: float = 0.6  # m/s per unit gaz command (doubled when descending)
    tilt_command_clip: float = 0.5  # |u_roll|, |u_pitch| the model saturates at
    max_command_age_s: float = 0.2  # an older command is ignored by the model
    descend_gain: float = 2.0  # k for u_gaz < 0

    @property
    def tilt_per_command(self) -> float:
        """rad of roll/pitch per unit command (c4 in rad)."""
        return math.radians(self.c4)

    @property
    def yaw_rate_per_command(self) -> float:
        """rad/s of yaw rate per unit yaw command (c6 in rad/s)."""
        return math.radians(self.c6)


@dataclass(frozen=True)
class FirmwareLimits:
    """The AR.Drone's scaling of normalised PCMD values (``control:*`` config keys).

    Defaults are the ones ardrone_autonomy's sample launch file sets (reference/ardrone2-protocol.md).
    """

    euler_angle_max: float = 0.21  # rad, roll/pitch at |u| = 1
    control_vz_max: float = 0.7  # m/s, climb rate at |u_gaz| = 1 (700 mm/s)
    control_yaw: float = 1.75  # rad/s, yaw rate at |u_yaw| = 1
