"""Navdata sensor model: what the AR.Drone 2.0 reports about itself, errors included.

- roll/pitch: truth + constant bias + white noise (``attitude_*``);
- yaw: truth + an arbitrary origin + linear drift ``yaw_drift_deg_s`` * t + white noise;
- vx, vy: the bottom camera's optical flow, in the heading frame (x forward, y left, yaw-only
  rotation of the world velocity, as tum_ardrone uses them): truth * (1 + scale error) + bias +
  noise growing with altitude. Over a surface whose texture contrast is below
  ``flow_min_contrast`` (a plain floor patch, a laminate bench top), below 5 cm or out of
  ultrasound range the flow drops out and the VISION state bit clears; the firmware then keeps
  its velocity from the accelerometers (`AeroVelocityObserver`), whose error stays bounded;
- altitude: ultrasound range to what is below along the body's -z axis (so it jumps at a bench
  edge or a floor step), noise, saturated at ``ultrasound_range_m`` (ULTRASOUND_DEAF beyond); the
  real drone reports 0 while landed;
- ax, ay, az: specific force in the body frame + noise.

The model also gives the firmware its own velocity belief (the same estimate), so the drone's
hover hold drifts with the flow bias exactly as the navdata says it does not.

Without flow the AR.Drone does not integrate its accelerometers open loop (that error would grow
without bound and the hover hold, braking the believed velocity, would fly the drone away at the
negated error). Its firmware uses the rotor-drag ("aerodynamic") model (Bristeau, Callou,
Vissiere, Petit, *The Navigation and Control technology inside the AR.Drone micro UAV*, IFAC
2011): the thrust acts along body z, so the body x/y accelerometers read only the rotor drag,
``f_xy = -k v_air,xy`` - a measurement of the *airspeed*. `AeroVelocityObserver` is that
complementary observer: the measured acceleration integrated, pulled towards ``-f_xy / k`` with
time constant ``AERO_BLEND_TIME_S``. Its error is bounded: the attitude bias leaks gravity
(``g * bias * AERO_BLEND_TIME_S``, 2.6 cm/s of belief for the default 0.3 deg, 1.9 cm/s of true
drift once the hold brakes it against drag), the drag coefficient is
the linear one only (the true drag also grows with speed: a scale error of a few %), the
accelerometer noise divided by ``k``, low-passed, and it measures the air, not the ground: the
hover hold keeps the drone still *in the air*, so without flow it moves with the room's gusts
(``[sim.wind]``), at their speed, not more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import euler_to_matrix, wrap_angle

from .config import DynamicsConfig, NavdataConfig
from .dynamics import GRAVITY, PlantState

__all__ = ["AERO_BLEND_TIME_S", "FLOW_MIN_CLEARANCE_M", "AeroVelocityObserver", "NavdataReading", "NavdataModel"]

# Time constant (s) of the firmware's blend of integrated acceleration and drag-model velocity.
# Not published by Parrot; 0.5 s keeps the accelerometer noise (0.08 m/s^2 at 200 Hz, / k = 0.19
# m/s a sample) at ~1.3 cm/s after filtering while following a braking manoeuvre (tau 0.9 s).
AERO_BLEND_TIME_S = 0.5
FLOW_MIN_CLEARANCE_M = 0.05  # below this the bottom camera is too close to the ground for flow


class AeroVelocityObserver:
    """The firmware's horizontal velocity without vision: accelerometers + the rotor-drag model.

    Heading frame (x forward, y left, yaw-only rotation of the world), m/s. Per 200 Hz sample::

        v <- Rz(-yaw_rate dt) v + dt a_h + (dt / tau) (v_drag - v)
        a_h    = (R(roll, pitch) f)_xy            measured horizontal acceleration
        v_drag = (R(roll, pitch) [-f_x/k, -f_y/k, 0])_xy   drag-model airspeed

    with ``f`` (3,) the measured specific force in the body frame (m/s^2, FLU), roll/pitch the
    *measured* attitude (its bias leaks gravity into ``a_h``), ``k`` the firmware's linear drag
    coefficient (1/s), ``tau`` the blend time (s). The body-z airspeed, which the accelerometers
    cannot see, is taken as 0 (a 0.45 m/s descent at 1 deg of tilt: < 1 cm/s). The state is the
    velocity belief itself, so the observer starts from the last flow estimate when the flow
    drops out.

    Parameters
    ----------
    drag_per_s : float
        ``k`` (1/s), the firmware's calibration of the airframe's linear drag (it does not know
        the quadratic part the true plant has).
    blend_time_s : float
        ``tau`` (s).
    """

    def __init__(self, *, drag_per_s: float, blend_time_s: float = AERO_BLEND_TIME_S) -> None:
        if not (math.isfinite(drag_per_s) and drag_per_s > 0.0):
            raise ValueError(f"AeroVelocityObserver: drag_per_s must be a finite k > 0 (1/s); got {drag_per_s!r}")
        if not (math.isfinite(blend_time_s) and blend_time_s > 0.0):
            raise ValueError(f"AeroVelocityObserver: blend_time_s must be finite and > 0 (s); got {blend_time_s!r}")
        self.drag_per_s = float(drag_per_s)
        self.blend_time_s = float(blend_time_s)

    def update(self, velocity: NDArray[np.float64], f_body: NDArray[np.float64], *, roll: float, pitch: float,
               yaw_rate: float, dt: float) -> NDArray[np.float64]:
        """The belief (2,) (m/s, heading frame) ``dt`` (s) after ``velocity`` (2,), given the
        measured specific force ``f_body`` (3,) (m/s^2, body), attitude (rad) and yaw rate (rad/s)."""
        tilt = euler_to_matrix(roll, pitch, 0.0)  # body -> heading frame
        a_h = (tilt @ f_body)[:2]  # gravity is vertical: the horizontal acceleration is f's horizontal part
        k = self.drag_per_s
        v_drag = (tilt @ np.array([-f_body[0] / k, -f_body[1] / k, 0.0]))[:2]
        c, s = math.cos(yaw_rate * dt), math.sin(yaw_rate * dt)  # the heading frame turns with the body
        v = np.array([c * velocity[0] + s * velocity[1], -s * velocity[0] + c * velocity[1]])
        return v + dt * a_h + (dt / self.blend_time_s) * (v_drag - v)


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
    drag_per_s : float
        The firmware's linear drag coefficient (1/s) for its flow-less velocity
        (`AeroVelocityObserver`); `SimDrone` passes the airframe's ``drag_linear_per_s``.
    """

    def __init__(self, config: NavdataConfig, rng: np.random.Generator, *, ground_contrast, ground_height,
                 surface_heights: tuple[float, ...] = (0.0,),
                 drag_per_s: float = DynamicsConfig().drag_linear_per_s) -> None:
        self.config = config
        self._surfaces = tuple(sorted(set(float(h) for h in surface_heights) | {0.0}, reverse=True))
        self._rng = rng
        self._ground_contrast = ground_contrast
        self._ground_height = ground_height
        self.yaw_origin = float(rng.uniform(-math.pi, math.pi))  # the firmware's arbitrary yaw zero
        self.aero = AeroVelocityObserver(drag_per_s=drag_per_s)
        self.velocity_belief = np.zeros(2)
        self._sonar_t, self._sonar_value = -math.inf, 0.0  # the last ultrasound ping (s, m)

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
        elif cfg.ultrasound_rate_hz > 0.0 and state.t - self._sonar_t < 1.0 / cfg.ultrasound_rate_hz - 1e-9:
            altitude = self._sonar_value  # between two pings: the last reading again
        else:
            altitude = min(max(sonar + cfg.altitude_noise_m * n[0], 0.0), cfg.ultrasound_range_m)
            self._sonar_t, self._sonar_value = state.t, altitude

        # specific force in the body frame: R^T (a - g), with g = (0, 0, -9.81)
        f_world = state.accel + np.array([0.0, 0.0, GRAVITY])
        f_body = state.body_to_world.T @ f_world + cfg.accel_noise_m_s2 * n[3:6]
        att_noise = math.radians(cfg.attitude_noise_deg)
        roll = state.roll + math.radians(cfg.attitude_bias_deg[0]) + att_noise * n[6]
        pitch = state.pitch + math.radians(cfg.attitude_bias_deg[1]) + att_noise * n[7]
        yaw = float(wrap_angle(state.yaw + self.yaw_origin + math.radians(cfg.yaw_drift_deg_s) * state.t
                               + math.radians(cfg.yaw_noise_deg) * n[8]))

        v_true = self.heading_velocity(state)
        flow_ok = (not landed) and ultrasound_ok and clearance > FLOW_MIN_CLEARANCE_M and \
            self._ground_contrast(x, y) >= cfg.flow_min_contrast
        if landed:
            v_meas = np.zeros(2)
        elif flow_ok:
            noise = cfg.velocity_noise_m_s * max(1.0, clearance / 1.5)
            v_meas = (1.0 + cfg.velocity_scale_error) * v_true + np.array(cfg.velocity_bias_m_s) + noise * n[1:3]
        else:  # no flow: accelerometers and the drag model, from the last belief on
            v_meas = self.aero.update(self.velocity_belief, f_body, roll=roll, pitch=pitch, yaw_rate=state.yaw_rate,
                                      dt=dt)
        self.velocity_belief = v_meas
        vz = 0.0 if landed else float(state.velocity[2]) + cfg.velocity_noise_m_s * float(self._rng.standard_normal())
        return NavdataReading(
            roll=roll, pitch=pitch, yaw=yaw, altitude=altitude, vx=float(v_meas[0]), vy=float(v_meas[1]), vz=vz,
            ax=float(f_body[0]), ay=float(f_body[1]), az=float(f_body[2]), vision=flow_ok,
            ultrasound_ok=ultrasound_ok,
        )
