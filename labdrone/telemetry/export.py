"""The estimator's z-up state expressed the way MAVLink wants it (earth-fixed FRD, body FRD, WGS84).

Written once here and tested (DESIGN.md "Frames and units"); every axis flip goes through the
helpers of ``labdrone.estimation.frames`` (``D = diag(1, -1, -1)``):

- positions/velocities: ``p_frd = D p_world`` (x kept, y and z negated);
- attitude: ``R_frd = D R_flu D``: roll kept, pitch and yaw negated; quaternion (w, x, -y, -z);
- body rates: ``omega_frd = D omega_flu``;
- covariances: ``C_frd = J C J^T`` with the same sign flips, exact because the maps are linear.

``LOCAL_POSITION_NED`` and ``ODOMETRY`` are therefore in earth-fixed FRD aligned with the world x
axis (MAV_FRAME_LOCAL_FRD), which is NED when the lab origin's heading is 0; the geodetic messages
(GLOBAL_POSITION_INT, HOME_POSITION, VFR_HUD heading) use the lab origin's heading to point north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labdrone.estimation.frames import (
    euler_to_matrix,
    flu_to_frd_euler,
    flu_to_frd_quaternion,
    flu_to_frd_vector,
    matrix_to_quaternion,
    wrap_angle,
)
from labdrone.estimation.state import StateEstimate
from labdrone.telemetry.snapshot import LabOrigin

__all__ = [
    "FrdPose",
    "check_estimate",
    "is_finite",
    "frd_pose",
    "body_rates_frd",
    "odometry_covariances",
    "upper_triangle",
    "world_to_geodetic",
    "compass_heading",
    "ned_velocity",
    "velocity_body_frd",
]

# WGS84 ellipsoid.
_A = 6378137.0  # m, semi-major axis
_E2 = 6.69437999014e-3  # first eccentricity squared

# Indices into StateEstimate.x (estimation.state.STATE_NAMES).
_POS = [0, 1, 2]
_VEL = [3, 4, 5]
_POSE = [0, 1, 2, 6, 7, 8]  # x, y, z, roll, pitch, yaw
_POSE_BLOCK = np.ix_(_POSE, _POSE)
_VEL_BLOCK = np.ix_(_VEL, _VEL)
_TRIU = np.triu_indices(6)  # row-major upper triangle, the ODOMETRY covariance order
_FLIP3 = np.diag([1.0, -1.0, -1.0])
_FLIP6 = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])


def check_estimate(estimate: StateEstimate, *, where: str = "estimate", require_finite: bool = True) -> StateEstimate:
    """Raise ``ValueError`` unless ``estimate.x`` is a (10,) and ``estimate.P`` a (10, 10) array
    (and, with ``require_finite``, both finite)."""
    x, p = estimate.x, estimate.P
    if getattr(x, "shape", None) != (10,):
        raise ValueError(f"{where}.x: expected an array of shape (10,); got {getattr(x, 'shape', type(x))}")
    if getattr(p, "shape", None) != (10, 10):
        raise ValueError(f"{where}.P: expected an array of shape (10, 10); got {getattr(p, 'shape', type(p))}")
    if require_finite and not is_finite(estimate):
        raise ValueError(f"{where}: expected finite x and P; got x = {np.asarray(x).tolist()}")
    return estimate


def is_finite(estimate: StateEstimate) -> bool:
    """True when every entry of ``x`` and ``P`` is finite."""
    return bool(np.isfinite(estimate.x).all() and np.isfinite(estimate.P).all())


@dataclass(frozen=True)
class FrdPose:
    """Position, velocity (earth-fixed FRD, m, m/s), attitude (FRD Euler rad, quaternion w,x,y,z)."""

    position: NDArray[np.float64]  # (3,)
    velocity: NDArray[np.float64]  # (3,)
    roll: float
    pitch: float
    yaw: float
    quaternion: NDArray[np.float64]  # (4,) body FRD -> earth FRD


def frd_pose(estimate: StateEstimate) -> FrdPose:
    """The estimate's pose in the MAVLink frames (module docstring)."""
    x = np.asarray(estimate.x, dtype=float)
    roll, pitch, yaw = float(x[6]), float(x[7]), float(x[8])
    q_flu = matrix_to_quaternion(euler_to_matrix(roll, pitch, yaw))
    r, p, y = flu_to_frd_euler(roll, pitch, yaw)
    return FrdPose(
        position=flu_to_frd_vector(x[_POS]),
        velocity=flu_to_frd_vector(x[_VEL]),
        roll=float(r),
        pitch=float(p),
        yaw=float(y),
        quaternion=flu_to_frd_quaternion(q_flu),
    )


def _euler_rates_to_body(roll: float, pitch: float) -> NDArray[np.float64]:
    """(3, 3) W with omega_body = W (roll_dot, pitch_dot, yaw_dot) for Rz(yaw) Ry(pitch) Rx(roll)."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])


def _euler_rates(prev: StateEstimate | None, cur: StateEstimate) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Euler rates (rad/s) and their variances; roll/pitch rates by finite difference.

    The state carries the yaw rate (thesis eq. 3.1) but not roll/pitch rates; those are the
    difference of two consecutive estimates. Their variance ``(P_prev + P_cur) / dt^2`` treats the
    two estimates as independent, which over-states it (they are correlated): a safe bound.
    Without a usable previous estimate the rates and variances are NaN ("unknown").
    """
    x = np.asarray(cur.x, dtype=float)
    P = np.asarray(cur.P, dtype=float)
    rates = np.array([math.nan, math.nan, float(x[9])])
    var = np.array([math.nan, math.nan, float(P[9, 9])])
    if prev is not None:
        dt = float(cur.t) - float(prev.t)
        if dt > 1e-6:
            xp = np.asarray(prev.x, dtype=float)
            Pp = np.asarray(prev.P, dtype=float)
            rates[0] = (x[6] - xp[6]) / dt
            rates[1] = (x[7] - xp[7]) / dt
            var[0] = (P[6, 6] + Pp[6, 6]) / dt**2
            var[1] = (P[7, 7] + Pp[7, 7]) / dt**2
    return rates, var


def body_rates_frd(prev: StateEstimate | None, cur: StateEstimate) -> NDArray[np.float64]:
    """Body angular rates (rollspeed, pitchspeed, yawspeed) in body FRD (rad/s), (3,).

    ``omega_flu = W(roll, pitch) (roll_dot, pitch_dot, yaw_dot)``, then ``omega_frd = D omega_flu``.
    NaN entries mean unknown (first sample).
    """
    x = np.asarray(cur.x, dtype=float)
    rates, _ = _euler_rates(prev, cur)
    w = _euler_rates_to_body(float(x[6]), float(x[7]))
    known = np.where(np.isnan(rates), 0.0, rates)
    omega_frd = flu_to_frd_vector(w @ known)  # D is diagonal: row i stays row i
    # A body component is unknown if it depends on an unknown Euler rate.
    unknown = (np.abs(w[:, np.isnan(rates)]) > 0.0).any(axis=1)
    omega_frd[unknown] = math.nan
    return omega_frd


def upper_triangle(c: NDArray[np.float64]) -> list[float]:
    """Row-major upper triangle of a (6, 6) matrix: the 21 values of ODOMETRY's covariances.

    The diagonal lands at indices 0, 6, 11, 15, 18, 20.
    """
    c = np.asarray(c, dtype=float)
    if c.shape != (6, 6):
        raise ValueError(f"upper_triangle: expected a (6, 6) matrix; got {c.shape}")
    return c[_TRIU].tolist()


def odometry_covariances(prev: StateEstimate | None, cur: StateEstimate) -> tuple[list[float], list[float]]:
    """ODOMETRY pose and velocity covariances (21 values each, upper triangle, row-major).

    Pose (x, y, z, roll, pitch, yaw) in LOCAL_FRD: ``J P[pose, pose] J^T``, J = diag(1,-1,-1,1,-1,-1).
    Velocity (vx, vy, vz, rollspeed, pitchspeed, yawspeed) in BODY_FRD (ODOMETRY's child frame):
    linear ``A P_vv A^T`` with ``A = D R^T`` (first order: attitude uncertainty not propagated),
    angular ``D W C_e W^T D`` from the Euler-rate variances of `body_rates_frd`. When the angular part
    is unknown (first sample) the velocity covariance is reported unknown (first value NaN, the
    ODOMETRY convention).
    """
    x = np.asarray(cur.x, dtype=float)
    P = np.asarray(cur.P, dtype=float)
    pose_cov = _FLIP6 @ P[_POSE_BLOCK] @ _FLIP6.T
    body_to_world = euler_to_matrix(float(x[6]), float(x[7]), float(x[8]))
    a = _FLIP3 @ body_to_world.T
    vel_cov = np.zeros((6, 6))
    vel_cov[:3, :3] = a @ P[_VEL_BLOCK] @ a.T
    _, var = _euler_rates(prev, cur)
    if np.isnan(var).any():
        velocity = [math.nan] + [0.0] * 20
    else:
        w = _FLIP3 @ _euler_rates_to_body(float(x[6]), float(x[7]))
        vel_cov[3:, 3:] = w @ np.diag(var) @ w.T
        velocity = upper_triangle(vel_cov)
    return upper_triangle(pose_cov), velocity


def velocity_body_frd(estimate: StateEstimate) -> NDArray[np.float64]:
    """World velocity expressed in body FRD (m/s), (3,): ``D R^T v_world``."""
    x = np.asarray(estimate.x, dtype=float)
    body_to_world = euler_to_matrix(float(x[6]), float(x[7]), float(x[8]))
    return flu_to_frd_vector(body_to_world.T @ x[_VEL])


def _radii(lat_rad: float) -> tuple[float, float]:
    """(meridian, prime-vertical) radii of curvature of WGS84 (m) at a latitude."""
    s2 = math.sin(lat_rad) ** 2
    n = _A / math.sqrt(1.0 - _E2 * s2)
    m = _A * (1.0 - _E2) / (1.0 - _E2 * s2) ** 1.5
    return m, n


def _east_north(p_world: NDArray[np.float64], heading: float) -> tuple[float, float]:
    """(east, north) (m) of a world vector; the world x axis points ``heading`` (clockwise from N).

    x points (sin h, cos h) in (E, N); y is 90° counter-clockwise of x seen from above: (-cos h, sin h).
    """
    px, py = float(p_world[0]), float(p_world[1])
    sh, ch = math.sin(heading), math.cos(heading)
    return px * sh - py * ch, px * ch + py * sh


def world_to_geodetic(p_world: NDArray[np.float64], origin: LabOrigin) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of a world point (m, z-up), local tangent plane at the origin.

    Flat-earth projection with the WGS84 radii of curvature at the origin: over a lab's extent
    (< 100 m) the error is far below a millimetre.
    """
    east, north = _east_north(p_world, origin.heading)
    lat0 = math.radians(origin.lat_deg)
    m, n = _radii(lat0)
    lat = origin.lat_deg + math.degrees(north / m)
    lon = origin.lon_deg + math.degrees(east / (n * math.cos(lat0)))
    return lat, lon, origin.alt_m + float(p_world[2])


def ned_velocity(v_world: NDArray[np.float64], origin: LabOrigin) -> NDArray[np.float64]:
    """World velocity (m/s, z-up) as true north/east/down (m/s), (3,)."""
    east, north = _east_north(v_world, origin.heading)
    return np.array([north, east, -float(v_world[2])])


def compass_heading(yaw: float, origin: LabOrigin) -> float:
    """Compass heading (rad in [0, 2 pi), clockwise from north) of the body x axis.

    World yaw is counter-clockwise from the world x axis, which points ``origin.heading``.
    """
    return float(wrap_angle(origin.heading - yaw)) % (2.0 * math.pi)
