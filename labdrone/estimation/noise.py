"""Per-source measurement noise of the EKF (standard deviations, SI).

Defaults follow tum_ardrone's ``DroneKalmanFilter.cpp`` (reference/tum-ardrone.md) where its value
carries over; departures are named:

- navdata velocity: tum uses a variance of 2^2 (m/s)^2, balanced against its step-rate dependent
  process noise; with the continuous process noise of `model.ProcessNoise` the AR.Drone's optical
  flow velocity (about 0.1-0.2 m/s noise) is modelled as it is, 0.2 m/s. tum multiplies the
  variance by 50 while PTAM tracks, so that the two do not fight; the factor is kept as an option
  (``nav_velocity_tracking_factor``) but defaults to 1: a filter with matched noise needs no such
  de-weighting, and with it the covariance is no longer consistent.
- tum raises the yaw (1 -> 2 deg) and altitude (0.1 -> 0.25 m) variances while PTAM tracks because
  it re-anchors them on every packet then; this filter does not (navdata_model.py), so one value.
- altitude: the ultrasound reads to about 1 cm; tum's 0.1 m absorbs its per-packet re-anchoring.
  With a fixed anchor between floor steps 0.02 m is used; it also sets how small an unexplained
  change is still noise (3 sigma of a difference, 8.5 cm, under tum's 11 cm floor-step threshold).
- the navdata yaw drifts (gyro integration; a few degrees a minute on the AR.Drone): 0.1 deg/s,
  which makes its anchor's variance grow with time (navdata_model.py).
- roll/pitch from navdata 1 deg; yaw increments 1 deg; world visual pose xy 0.2 m, z 0.08 m,
  angles 3 deg (tum).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["MeasurementNoise"]


@dataclass(frozen=True)
class MeasurementNoise:
    """Standard deviations of the observations (m, m/s, rad)."""

    nav_velocity: float = 0.2
    nav_velocity_tracking_factor: float = 1.0  # variance multiplier while a pose source tracks
    nav_tilt: float = math.radians(1.0)
    nav_yaw: float = math.radians(1.0)
    nav_yaw_drift: float = math.radians(0.1)  # rad/s, drift rate of the navdata yaw (1 sigma)
    altitude: float = 0.02
    visual_xy: float = 0.2
    visual_z: float = 0.08
    visual_angle: float = math.radians(3.0)
