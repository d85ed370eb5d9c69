"""The AR.Drone prediction model: state transition from the flight command (thesis eq. 3.2-3.6).

The discrete model is tum_ardrone's ``DroneKalmanFilter::predictInternal`` (reference/tum-ardrone.md)
re-expressed in our frames (``labdrone.geometry``: z-up world, FLU body, ``body_to_world = Rz Ry Rx``) and in
radians. For one step of length ``dt`` (s) with a valid command ``u = (roll, pitch, gaz, yaw)``:

- roll/pitch first-order lag (eq. 3.5):  g_phi = dt c3 (c4 clip(u_roll, +-0.5) - phi);  phi += g_phi
- yaw rate (eq. 3.5):  g = dt c5 (c6 u_yaw - psidot);  psidot += g;  psi += dt psidot + dt g / 2
- horizontal (eq. 3.3-3.4): f = (R[0, 2], R[1, 2]) the horizontal part of the thrust (body z) axis,
  g_v = dt c1 (c2 f - v);  v += g_v;  p += dt v + dt g_v / 2
- vertical: g_vz = dt c7 (c8 k u_gaz - vz), k = 2 when u_gaz < 0;  vz += g_vz;  z += dt vz + dt g_vz / 2

tum writes the thrust direction with its own axes (``forceX = cos(yaw) sin(roll) cos(pitch) - ...``);
here it is the third column of ``euler_to_matrix``, which gives the same physics in our frames:
positive pitch (nose down) accelerates +x, positive roll (right side down) accelerates -y.

Without a valid command (none, older than ``max_command_age_s``, or out of range) the gains are
zero, as in tum: a constant-velocity, constant-attitude prediction. A hover command (PCMD flag 0)
is modelled as the zero command: the firmware levels the drone and the drag brakes it.

The process noise is the continuous white-noise model (Bar-Shalom, Li, Kirubarajan, *Estimation
with Applications to Tracking and Navigation*, 2001, eq. 6.2.3-7): for a position/velocity pair
driven by white acceleration of spectral density ``q`` (m^2/s^3),
``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``; roll and pitch are random walks (``q dt``).
tum adds per-step variances (e.g. ``8^2 dt^2`` on xy speed), which depend on the step rate; the
continuous form does not, and its defaults (`ProcessNoise`) are chosen in the same spirit: large on
roll/pitch because the command model for them is inaccurate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..drone.types import Command
from .params import PredictionParams

__all__ = [
    "X",
    "Y",
    "Z",
    "VX",
    "VY",
    "VZ",
    "ROLL",
    "PITCH",
    "YAW",
    "YAW_RATE",
    "STATE_DIM",
    "ProcessNoise",
    "command_vector",
    "predict_state",
    "transition_jacobian",
    "predict_with_jacobian",
    "predict_with_jacobian_fast",
    "model_constants",
    "process_noise",
    "ProcessNoiseBasis",
]

# State indices, thesis eq. 3.1 (labdrone.estimation.state.STATE_NAMES).
X, Y, Z, VX, VY, VZ, ROLL, PITCH, YAW, YAW_RATE = range(10)
STATE_DIM = 10

Vec10 = NDArray[np.float64]  # (10,)
Mat10 = NDArray[np.float64]  # (10, 10)
# The model input: (u_roll, u_pitch, u_gaz, u_yaw), normalised, z-up conventions (drone.types.Command).
Command4 = tuple[float, float, float, float]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ProcessNoise:
    """Spectral densities of the process noise (continuous white-noise model).

    Attributes
    ----------
    accel_xy : float
        Horizontal acceleration not explained by the command model, m^2/s^3.
    accel_z : float
        Vertical acceleration not explained by the model, m^2/s^3.
    tilt : float
        Roll/pitch random walk, rad^2/s (large: the tilt response to a command is poorly modelled).
    yaw_accel : float
        Yaw angular acceleration, rad^2/s^3.
    """

    accel_xy: float = 1.0
    accel_z: float = 1.0
    tilt: float = 0.3
    yaw_accel: float = 4.0


def command_vector(command: Command | None) -> Command4 | None:
    """The model input of a command: (roll, pitch, gaz, yaw) normalised, or None for no command.

    A hover command is the zero command (see the module docstring).
    """
    if command is None:
        return None
    if command.hover:
        return (0.0, 0.0, 0.0, 0.0)
    return (command.roll, command.pitch, command.gaz, command.yaw)


def _valid(u: Command4 | None) -> bool:
    # tum: a command with any |component| > 1.01 is ignored by the model.
    if u is None:
        return False
    a, b, c, d = u
    return -1.01 <= a <= 1.01 and -1.01 <= b <= 1.01 and -1.01 <= c <= 1.01 and -1.01 <= d <= 1.01


# Flat indices (row * 10 + col) of the entries of F that differ from the identity, in the order
# `_step` returns their values.
_F_INDEX = np.array(
    [r * STATE_DIM + c for r, c in (
        (X, VX), (Y, VY), (Z, VZ), (YAW, YAW_RATE),
        (VX, ROLL), (VX, PITCH), (VX, YAW), (VY, ROLL), (VY, PITCH), (VY, YAW),
        (X, ROLL), (X, PITCH), (X, YAW), (Y, ROLL), (Y, PITCH), (Y, YAW),
        (VX, VX), (VY, VY), (VZ, VZ), (ROLL, ROLL), (PITCH, PITCH), (YAW_RATE, YAW_RATE),
    )]
)
_F_INDEX_NO_COMMAND = _F_INDEX[:4]
_EYE = np.eye(STATE_DIM)  # template, copied
for _a in (_F_INDEX, _EYE):
    _a.setflags(write=False)  # module constants: read-only
del _a


def model_constants(p: PredictionParams) -> tuple[float, ...]:
    """The constants `_step` reads, in SI, as a plain tuple (read once per filter, not per step)."""
    return (p.c1, p.c2, p.c3, p.c5, p.c7, p.c8, p.tilt_per_command, p.tilt_command_clip,
            p.yaw_rate_per_command, p.descend_gain)


def _step(x: list[float], u: Command4 | None, dt: float, consts: tuple[float, ...],
          jacobian: bool) -> tuple[list[float], list[float] | None]:
    """f(x, u, dt) as a list and, if asked, the non-identity entries of F (order of `_F_INDEX`)."""
    px, py, pz, vx, vy, vz, roll, pitch, yaw, yaw_rate = x
    if u is None or not _valid(u):
        x_new = [px + dt * vx, py + dt * vy, pz + dt * vz, vx, vy, vz, roll, pitch,
                 math.remainder(yaw + dt * yaw_rate, _TWO_PI), yaw_rate]
        return x_new, ([dt, dt, dt, dt] if jacobian else None)
    u_roll, u_pitch, u_gaz, u_yaw = u
    c1, c2, c3, c5, c7, c8, tilt, clip, yaw_per_command, descend_gain = consts
    g_roll = dt * c3 * (tilt * min(clip, max(-clip, u_roll)) - roll)
    g_pitch = dt * c3 * (tilt * min(clip, max(-clip, u_pitch)) - pitch)
    g_yaw = dt * c5 * (yaw_per_command * u_yaw - yaw_rate)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    cysp, sysp = cy * sp, sy * sp
    # Horizontal part of the thrust axis: third column of body_to_world (eq. 3.3-3.4).
    f_x = cysp * cr + sy * sr
    f_y = sysp * cr - cy * sr
    a = dt * c1
    g_vx = a * (c2 * f_x - vx)
    g_vy = a * (c2 * f_y - vy)
    k = descend_gain if u_gaz < 0.0 else 1.0
    b = dt * c7
    g_vz = b * (c8 * k * u_gaz - vz)
    h = 0.5 * dt
    x_new = [px + dt * vx + h * g_vx, py + dt * vy + h * g_vy, pz + dt * vz + h * g_vz,
             vx + g_vx, vy + g_vy, vz + g_vz, roll + g_roll, pitch + g_pitch,
             math.remainder(yaw + dt * yaw_rate + h * g_yaw, _TWO_PI), yaw_rate + g_yaw]
    if not jacobian:
        return x_new, None
    ac2 = a * c2
    # a c2 d f / d(roll, pitch, yaw); d f_x / d yaw = -f_y and d f_y / d yaw = f_x
    vx_r, vx_p, vx_y = ac2 * (sy * cr - cysp * sr), ac2 * cy * cp * cr, -ac2 * f_y
    vy_r, vy_p, vy_y = -ac2 * (sysp * sr + cy * cr), ac2 * sy * cp * cr, ac2 * f_x
    d_pos, d_tilt = dt - h * a, 1.0 - dt * c3
    F_values = [d_pos, d_pos, dt - h * b, dt - h * dt * c5,
                vx_r, vx_p, vx_y, vy_r, vy_p, vy_y,
                h * vx_r, h * vx_p, h * vx_y, h * vy_r, h * vy_p, h * vy_y,
                1.0 - a, 1.0 - a, 1.0 - b, d_tilt, d_tilt, 1.0 - dt * c5]
    return x_new, F_values


def predict_state(x: Vec10, u: Command4 | None, dt: float, params: PredictionParams) -> Vec10:
    """One prediction step ``x(t + dt) = f(x(t), u, dt)`` (thesis eq. 3.6, tum discretisation).

    Parameters
    ----------
    x : ndarray (10,)
        State (m, m/s world; rad, rad/s).
    u : tuple of 4 floats or None
        Normalised command (roll, pitch, gaz, yaw) in the z-up conventions, or None (no command).
    dt : float
        Step (s); keep it <= 10 ms as tum does.
    params : PredictionParams
        Model constants c1..c8.

    Returns
    -------
    ndarray (10,)
        The predicted state, yaw wrapped into [-pi, pi].
    """
    x_new, _ = _step(x.tolist(), u, dt, model_constants(params), False)
    return np.array(x_new)


def predict_with_jacobian(x: Vec10, u: Command4 | None, dt: float,
                          params: PredictionParams) -> tuple[Vec10, Mat10]:
    """`predict_state` and `transition_jacobian` in one pass (shared trigonometry)."""
    return predict_with_jacobian_fast(x, u, dt, model_constants(params))


def predict_with_jacobian_fast(x: Vec10, u: Command4 | None, dt: float,
                               consts: tuple[float, ...]) -> tuple[Vec10, Mat10]:
    """`predict_with_jacobian` with the constants of `model_constants` (the filter's hot path)."""
    x_new, F_values = _step(x.tolist(), u, dt, consts, True)
    F = _EYE.copy()
    index = _F_INDEX if len(F_values) == len(_F_INDEX) else _F_INDEX_NO_COMMAND
    F.flat[index] = F_values
    return np.array(x_new), F


def transition_jacobian(x: Vec10, u: Command4 | None, dt: float, params: PredictionParams) -> Mat10:
    """Analytic ``F = df/dx`` (10, 10) of `predict_state` at ``x``."""
    return predict_with_jacobian(x, u, dt, params)[1]


def process_noise(dt: float, noise: ProcessNoise) -> Mat10:
    """Discrete process noise ``Q`` (10, 10) of one step ``dt`` (s) (Bar-Shalom eq. 6.2.3-7)."""
    Q = np.zeros((STATE_DIM, STATE_DIM))
    d3, d2 = dt**3 / 3.0, dt**2 / 2.0
    for pos, vel, q in ((X, VX, noise.accel_xy), (Y, VY, noise.accel_xy), (Z, VZ, noise.accel_z),
                        (YAW, YAW_RATE, noise.yaw_accel)):
        Q[pos, pos] = q * d3
        Q[pos, vel] = Q[vel, pos] = q * d2
        Q[vel, vel] = q * dt
    Q[ROLL, ROLL] = Q[PITCH, PITCH] = noise.tilt * dt
    return Q


class ProcessNoiseBasis:
    """``Q(dt) = dt Q1 + dt^2 Q2 + dt^3 Q3`` precomputed for one `ProcessNoise` (fast per step)."""

    def __init__(self, noise: ProcessNoise) -> None:
        self.noise = noise
        self._q1 = process_noise(1.0, noise)
        q_half = process_noise(0.5, noise)
        q_two = process_noise(2.0, noise)
        # Solve the three coefficient matrices from Q at dt = 0.5, 1, 2 (exact: Q is a cubic in dt
        # without constant term).
        a = np.array([[0.5, 0.25, 0.125], [1.0, 1.0, 1.0], [2.0, 4.0, 8.0]])
        coef = np.linalg.solve(a, np.stack([q_half.ravel(), self._q1.ravel(), q_two.ravel()]))
        self._q1, self._q2, self._q3 = (c.reshape(STATE_DIM, STATE_DIM) for c in coef)
        self._cache: dict[float, Mat10] = {}

    def __call__(self, dt: float) -> Mat10:
        """``Q`` of a step of ``dt`` seconds (10, 10), read-only (cached: navdata steps repeat)."""
        q = self._cache.get(dt)
        if q is None:
            if len(self._cache) >= 256:  # bounded: odd steps (around poses, look-ahead) vary
                self._cache.clear()
            q = dt * self._q1 + (dt * dt) * self._q2 + (dt * dt * dt) * self._q3
            q.setflags(write=False)
            self._cache[dt] = q
        return q
