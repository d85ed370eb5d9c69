"""Navdata sensor model: what the AR.Drone 2.0 reports about itself, errors included.

- roll/pitch: truth + constant bias + white noise (``attitude_*``);
- yaw: truth + an arbitrary origin + linear drift ``yaw_drift_deg_s`` * t + white noise;
- vx, vy: the bottom camera's optical flow, in the heading frame (x forward, y left, yaw-only
  rotation of the world velocity, as tum_ardrone uses them): truth * (1 + scale error) + bias +
  noise growing with altitude. Over a surface whose texture contrast is below
  ``flow_min_contrast`` (a plain floor patch, a laminate bench top) or when out of ultrasound
  range the flow drops out: the firmware falls back to inertial dead reckoning whose error
  random-walks, and the VISION state bit clears;
- altitude: ultrasound range to what is below along the body's -z axis (so it jumps at a bench
  edge or a floor step), noise, saturated at ``ultrasound_range_m`` (ULTRASOUND_DEAF beyond); the
  real drone reports 0 while landed;
- ax, ay, az: specific force in the body frame + noise.

The model also gives the firmware its own velocity belief (the same flow estimate), so the
drone's hover hold drifts with the flow bias exactly as the navdata says it does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labdrone.estimation.frames import wrap_angle

from .config import NavdataConfig
from .dynamics import GRAVITY, PlantState

__all__ = ["NavdataReading", "NavdataModel"]

_INERTIAL_RANDOM_WALK = 0.08  # m/s per sqrt(s): dead-reckoning error growth without flow


@dataclass(frozen=True)
class NavdataReading:
    """The sensor part of one navdata packet (SI, z-up frames); the link adds times and bits."""

    roll: float
    pitch: float
    yaw: float
    altitude: float
    vx: float
    vy: float
    vz: float
    ax: float
    ay: float
    az: float
    vision: bool
    ultrasound_ok: bool


class NavdataModel:
    """Produces `NavdataReading` from the true state.

    Parameters
    ----------
    config : NavdataConfig
    rng : numpy.random.Generator
        This sensor's own random stream.
    ground_contrast : callable
        ``(x, y) -> grey-level std`` of the surface below (the flow's texture).
    ground_height : callable
        ``(x, y) -> height (m)`` of the surface below.
    surface_heights : tuple of float
        Every height (m) ``ground_height`` can return (the floor 0 and the bench tops): the
        ultrasound ray is intersected with these planes.
    """

    def __init__(self, config: NavdataConfig, rng: np.random.Generator, *, ground_contrast, ground_height,
                 surface_heights: tuple[float, ...] = (0.0,)) -> None:
        self.config = config
        self._surfaces = tuple(sorted(set(float(h) for h in surface_heights) | {0.0}, reverse=True))
        self._rng = rng
        self._ground_contrast = ground_contrast
        self._ground_height = ground_height
        self.yaw_origin = float(rng.uniform(-math.pi, math.pi))  # the firmware's arbitrary yaw zero
        self._inertial_error = np.zeros(2)
        self._flow_was_ok = True
        self.velocity_belief = np.zeros(2)

    def heading_velocity(self, state: PlantState) -> NDArray[np.float64]:
        """True horizontal velocity in the heading frame (2,) (m/s)."""
        c, s = math.cos(state.yaw), math.sin(state.yaw)
        vx, vy = state.velocity[0], state.velocity[1]
        return np.array([c * vx + s * vy, -s * vx + c * vy])

    def sonar_range(self, state: PlantState) -> float:
        """Range (m) along the body's -z axis to the first surface it meets (floor or bench top).

        The ray ``p - s R e_z`` meets the plane at height ``h`` at ``s = (z - h) / R[2, 2]``; the
        nearest plane below whose hit point really lies on that surface is the echo (a tilted drone
        next to a bench hears the bench top before the floor under its centre). Beyond 78 deg of
        tilt (``R[2, 2]`` < 0.2) the range is taken at that slant.
        """
        x, y, z = (float(v) for v in state.position)
        axis = state.body_to_world[:, 2]
        down_cos = max(float(axis[2]), 0.2)  # cos of the angle between body -z and the vertical
        for h in self._surfaces:  # highest first: along a descending ray, the nearest plane
            if h > z:
                continue
            s = (z - h) / down_cos
            hx, hy = x - s * float(axis[0]), y - s * float(axis[1])
            if abs(self._ground_height(hx, hy) - h) < 1e-9:
                return s
        return (z - self._ground_height(x, y)) / down_cos

    def measure(self, state: PlantState, *, dt: float, landed: bool) -> NavdataReading:
        """One reading of the state at ``state.t``; ``dt`` (s) since the previous call."""
        cfg = self.config
        n = self._rng.standard_normal(9)
        x, y, z = (float(v) for v in state.position)
        clearance = z - self._ground_height(x, y)
        sonar = self.sonar_range(state)
        ultrasound_ok = sonar <= cfg.ultrasound_range_m
        if landed:
            altitude = 0.0
        else:
            altitude = min(max(sonar + cfg.altitude_noise_m * n[0], 0.0), cfg.ultrasound_range_m)

        v_true = self.heading_velocity(state)
        flow_ok = (not landed) and ultrasound_ok and clearance > 0.05 and \
            self._ground_contrast(x, y) >= cfg.flow_min_contrast
        if landed:
            v_meas = np.zeros(2)
            self._inertial_error[:] = 0.0
        elif flow_ok:
            noise = cfg.velocity_noise_m_s * max(1.0, clearance / 1.5)
            v_meas = (1.0 + cfg.velocity_scale_error) * v_true + np.array(cfg.velocity_bias_m_s) + noise * n[1:3]
            self._inertial_error[:] = 0.0
        else:
            if self._flow_was_ok:  # dead reckoning starts from the last flow estimate's error
                self._inertial_error = self.velocity_belief - v_true
            self._inertial_error += _INERTIAL_RANDOM_WALK * math.sqrt(dt) * n[1:3]
            v_meas = v_true + self._inertial_error
        self._flow_was_ok = flow_ok
        self.velocity_belief = v_meas

        # specific force in the body frame: R^T (a - g), with g = (0, 0, -9.81)
        f_world = state.accel + np.array([0.0, 0.0, GRAVITY])
        f_body = state.body_to_world.T @ f_world + cfg.accel_noise_m_s2 * n[3:6]
        att_noise = math.radians(cfg.attitude_noise_deg)
        roll = state.roll + math.radians(cfg.attitude_bias_deg[0]) + att_noise * n[6]
        pitch = state.pitch + math.radians(cfg.attitude_bias_deg[1]) + att_noise * n[7]
        yaw = float(wrap_angle(state.yaw + self.yaw_origin + math.radians(cfg.yaw_drift_deg_s) * state.t
                               + math.radians(cfg.yaw_noise_deg) * n[8]))
        vz = 0.0 if landed else float(state.velocity[2]) + cfg.velocity_noise_m_s * float(self._rng.standard_normal())
        return NavdataReading(
            roll=roll, pitch=pitch, yaw=yaw, altitude=altitude, vx=float(v_meas[0]), vy=float(v_meas[1]), vz=vz,
            ax=float(f_body[0]), ay=float(f_body[1]), az=float(f_body[2]), vision=flow_ok,
            ultrasound_ok=ultrasound_ok,
        )
