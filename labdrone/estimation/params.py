"""Constants of the AR.Drone prediction model (thesis eq. 3.2-3.6) and of its firmware limits.

The model is the tum_ardrone one (reference/tum-ardrone.md, ``DroneKalmanFilter.cpp``); its
constants c1..c8 are kept with their original values and units so a reader can compare them with
the source. There angles are in degrees:

- roll/pitch:  d(phi)/dt   = c3 * (c4 * clip(u_roll, +-clip) - phi)       [deg, deg/s], clip 0.5
- yaw rate:    d(psidot)/dt = c5 * (c6 * u_yaw - psidot)                  [deg/s, deg/s^2]
- horizontal:  dv/dt        = c1 * (c2 * f - v),  f = horizontal part of the thrust axis  [m/s]
- vertical:    dvz/dt       = c7 * (c8 * u_gaz * k - vz), k = 2 when u_gaz < 0            [m/s]

Code using these converts degrees to radians at its edge; the state is SI.

tum's command gains c4, c6, c8 belong to its own firmware configuration; `PredictionParams.for_firmware`
sets them from the ``control:*`` limits a drone is configured with (`FirmwareLimits`), keeping the lags.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from labdrone.drone.types import FirmwareLimits

__all__ = ["PredictionParams"]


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

    @classmethod
    def for_firmware(cls, limits: FirmwareLimits, base: PredictionParams | None = None
                     ) -> PredictionParams:
        """``base`` (default: tum's constants) with its command gains set by the firmware limits.

        The firmware turns a normalised PCMD value ``u`` into a set-point ``u * limit``: a tilt
        of ``u * euler_angle_max``, a yaw rate of ``u * control_yaw``, a climb rate of
        ``u * control_vz_max`` (``|u| <= 1``). The model's command gains are those set-points
        per unit command, so they follow the configured limits:

        - ``c4 = degrees(euler_angle_max)``, and the tilt saturates at ``|u| = 1``
          (``tilt_command_clip = 1``): the firmware clamps the command there, so the configured
          ``euler_angle_max`` is the largest tilt commanded;
        - ``c6 = degrees(control_yaw)``;
        - ``c8 = control_vz_max``.

        Kept from ``base``: the lags ``c1, c3, c5, c7`` (the response of the airframe and of the
        firmware's inner loops, not of the scaling), ``c2`` (horizontal speed per unit thrust
        tilt, a drag property), ``descend_gain`` (tum's fitted up/down asymmetry; the vertical
        loop's behaviour, not a configured limit) and ``max_command_age_s``.

        Assumption: tum_ardrone's c4 = 24 deg, c6 = 90 deg/s, c8 = 0.6 m/s were fitted on
        flights with its own firmware configuration (its launch file sets none, so whatever the
        drone held), and its tilt clip of 0.5 caps the modelled tilt at 12 deg. They are not a
        property of the AR.Drone: with the lab's ``control:*`` keys (0.21 rad, 1.75 rad/s,
        0.7 m/s) a unit roll command asks for 12 deg, not 24 deg, and a unit yaw command for
        100 deg/s, not 90 deg/s. The firmware's inner loops are taken to reach their set-points
        (steady state gain 1); a drone that under- or overshoots them needs the gains refitted
        from logged flights, not this scaling.

        Parameters
        ----------
        limits : FirmwareLimits
            The ``control:*`` values the drone is configured with (rad, rad/s, m/s).
        base : PredictionParams, optional
            Model whose lags and remaining constants are kept (default ``PredictionParams()``).

        Returns
        -------
        PredictionParams
        """
        if not isinstance(limits, FirmwareLimits):
            raise TypeError("PredictionParams.for_firmware: limits must be a FirmwareLimits; "
                            f"got {type(limits).__name__}")
        limits.check()
        base = cls() if base is None else base
        return dataclasses.replace(base, c4=math.degrees(limits.euler_angle_max),
                                   c6=math.degrees(limits.control_yaw), c8=limits.control_vz_max,
                                   tilt_command_clip=1.0)

    @property
    def tilt_per_command(self) -> float:
        """rad of roll/pitch per unit command (c4 in rad)."""
        return math.radians(self.c4)

    @property
    def yaw_rate_per_command(self) -> float:
        """rad/s of yaw rate per unit yaw command (c6 in rad/s)."""
        return math.radians(self.c6)
