"""The estimator's z-up state expressed the way MAVLink wants it (earth-fixed FRD, body FRD, WGS84).

Written once here and tested (DESIGN.md "Frames and units"); the conventions are those of
``labdrone.geometry`` (``D = diag(1, -1, -1)``, ``R = euler_to_matrix`` =
``Rz(yaw) Ry(pitch) Rx(roll)`` body to world):

- positions/velocities: ``p_frd = D p_world`` (x kept, y and z negated), `frames.flu_to_frd_vector`;
- attitude: ``R_frd = D R_flu D``: roll kept, pitch and yaw negated (`frames.flu_to_frd_euler`);
  quaternion (w, x, -y, -z) (`frames.flu_to_frd_quaternion`);
- body rates: ``omega_frd = D omega_flu``;
- covariances: ``C_frd = J C J^T`` with the same sign flips, exact because the maps are linear.

These run at 10 Hz on the tick thread inside the 1 %-of-a-core telemetry budget (issue 6), so
they are the closed forms of those matrix products on Python floats: a handful of small numpy
calls costs more than the whole arithmetic, several times more with the cold caches of a tick
that wakes from sleep (benchmarks/bench_telemetry.py). tests/telemetry/test_export.py checks
every closed form against the ``frames`` matrix helpers.

``LOCAL_POSITION_NED`` and ``ODOMETRY`` are therefore in earth-fixed FRD aligned with the world x
axis (MAV_FRAME_LOCAL_FRD), which is NED when the lab origin's heading is 0; the geodetic messages
(GLOBAL_POSITION_INT, HOME_POSITION, VFR_HUD heading) use the lab origin's heading to point north.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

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

# ODOMETRY pose covariance: (x, y, z, roll, pitch, yaw) = state indices 0, 1, 2, 6, 7, 8, with
# the FRD signs J = diag(1, -1, -1, 1, -1, -1); row-major upper triangle of J P J^T as
# (state row, state column, sign) triples.
_POSE_IDX = (0, 1, 2, 6, 7, 8)
_POSE_SIGN = (1.0, -1.0, -1.0, 1.0, -1.0, -1.0)
_POSE_TRI = tuple(
    (_POSE_IDX[i], _POSE_IDX[j], _POSE_SIGN[i] * _POSE_SIGN[j]) for i in range(6) for j in range(i, 6)
)
_TRIU = np.triu_indices(6)  # row-major upper triangle, the ODOMETRY covariance order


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
    # On Python floats: cheaper than four small numpy calls (ufunc + reduction per array).
    return all(map(math.isfinite, _floats(estimate.x))) and all(map(math.isfinite, np.ravel(estimate.P).tolist()))


class FrdPose(NamedTuple):
    """An estimate in the MAVLink frames, as Python floats (what the encoders pack).

    Attributes
    ----------
    position, velocity : tuple of 3 float
        Earth-fixed FRD (m, m/s): ``D p_world``, ``D v_world``.
    roll, pitch, yaw : float
        FRD Euler angles (rad), yaw in [-pi, pi).
    quaternion : tuple of 4 float
        (w, x, y, z), w >= 0, body FRD -> earth FRD.
    velocity_body : tuple of 3 float
        Velocity in body FRD (m/s): ``D R^T v_world``.
    """

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    roll: float
    pitch: float
    yaw: float
    quaternion: tuple[float, float, float, float]
    velocity_body: tuple[float, float, float]


def _floats(a: object) -> list:
    """An array (or nested sequence) as nested Python floats."""
    return a.tolist() if isinstance(a, np.ndarray) else np.asarray(a, dtype=float).tolist()


def _wrap(angle: float) -> float:
    """`frames.wrap_angle` on a Python float: [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _rotation(roll: float, pitch: float, yaw: float) -> tuple[tuple[float, ...], ...]:
    """`frames.euler_to_matrix` (body to world, ``Rz(yaw) Ry(pitch) Rx(roll)``) as nested tuples."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def frd_pose(estimate: StateEstimate) -> FrdPose:
    """The estimate's pose in the MAVLink frames (module docstring)."""
    px, py, pz, vx, vy, vz, roll, pitch, yaw = _floats(estimate.x)[:9]
    # Body-FLU -> world quaternion of Rz(yaw) Ry(pitch) Rx(roll): the product of the three
    # half-angle quaternions (what frames.matrix_to_quaternion returns, w >= 0).
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    w = cr * cp * cy + sr * sp * sy
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    if w < 0.0:
        w, qx, qy, qz = -w, -qx, -qy, -qz
    r = _rotation(roll, pitch, yaw)
    # R^T v_world: the world velocity in body FLU; then D.
    bx = r[0][0] * vx + r[1][0] * vy + r[2][0] * vz
    by = r[0][1] * vx + r[1][1] * vy + r[2][1] * vz
    bz = r[0][2] * vx + r[1][2] * vy + r[2][2] * vz
    return FrdPose(
        position=(px, -py, -pz),
        velocity=(vx, -vy, -vz),
        roll=roll,
        pitch=-pitch,
        yaw=_wrap(-yaw),
        quaternion=(w, qx, -qy, -qz),
        velocity_body=(bx, -by, -bz),
    )


def _euler_rates(prev: StateEstimate | None, cur: StateEstimate) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Euler rates (rad/s) and their variances; roll/pitch rates by finite difference.

    The state carries the yaw rate (thesis eq. 3.1) but not roll/pitch rates; those are the
    difference of two consecutive estimates. Their variance ``(P_prev + P_cur) / dt^2`` treats the
    two estimates as independent, which over-states it (they are correlated): a safe bound.
    Without a usable previous estimate the rates and variances are NaN ("unknown").
    """
    x, P = cur.x, cur.P
    yaw_rate, var_yaw_rate = x.item(9), P.item(9, 9)
    if prev is not None:
        dt = float(cur.t) - float(prev.t)
        if dt > 1e-6:
            xp, Pp = prev.x, prev.P
            rates = ((x.item(6) - xp.item(6)) / dt, (x.item(7) - xp.item(7)) / dt, yaw_rate)
            dt2 = dt * dt
            var = ((P.item(6, 6) + Pp.item(6, 6)) / dt2, (P.item(7, 7) + Pp.item(7, 7)) / dt2, var_yaw_rate)
            return rates, var
    return (math.nan, math.nan, yaw_rate), (math.nan, math.nan, var_yaw_rate)


def _euler_rates_to_body(roll: float, pitch: float) -> tuple[tuple[float, ...], ...]:
    """W with ``omega_body = W (roll_dot, pitch_dot, yaw_dot)`` for ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return ((1.0, 0.0, -sp), (0.0, cr, sr * cp), (0.0, -sr, cr * cp))


def body_rates_frd(prev: StateEstimate | None, cur: StateEstimate) -> tuple[float, float, float]:
    """Body angular rates (rollspeed, pitchspeed, yawspeed) in body FRD (rad/s).

    ``omega_flu = W(roll, pitch) (roll_dot, pitch_dot, yaw_dot)``, then ``omega_frd = D omega_flu``.
    NaN entries mean unknown: a component that depends on an unknown Euler rate (first sample).
    """
    (roll_dot, pitch_dot, yaw_dot), _ = _euler_rates(prev, cur)
    (_, _, w02), (_, w11, w12), (_, w21, w22) = _euler_rates_to_body(cur.x.item(6), cur.x.item(7))
    if roll_dot == roll_dot:  # known (not NaN): roll and pitch rates come together
        wx = roll_dot + w02 * yaw_dot
        wy = w11 * pitch_dot + w12 * yaw_dot
        wz = w21 * pitch_dot + w22 * yaw_dot
    else:  # a component is unknown if it depends on the unknown pitch rate (body x always does)
        wx = math.nan
        wy = math.nan if w11 != 0.0 else w12 * yaw_dot
        wz = math.nan if w21 != 0.0 else w22 * yaw_dot
    return wx, -wy, -wz  # D is diagonal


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
    angular ``D W C_e W^T D`` from the Euler-rate variances of `body_rates_frd`; the two blocks are
    uncorrelated (zeros). When the angular part is unknown (first sample) the velocity covariance
    is reported unknown (first value NaN, the ODOMETRY convention).
    """
    P = _floats(cur.P)
    pose = [s * P[i][j] for i, j, s in _POSE_TRI]
    _, (v0, v1, v2) = _euler_rates(prev, cur)
    if v0 != v0 or v1 != v1:  # NaN: no usable previous estimate
        return pose, [math.nan] + [0.0] * 20
    roll, pitch, yaw = cur.x.item(6), cur.x.item(7), cur.x.item(8)
    r = _rotation(roll, pitch, yaw)
    # Linear block D (R^T P_vv R) D: q = P_vv R, m(i, j) = column i of R . column j of q.
    pv = (P[3][3:6], P[4][3:6], P[5][3:6])
    q = [[pv[k][0] * r[0][j] + pv[k][1] * r[1][j] + pv[k][2] * r[2][j] for j in range(3)] for k in range(3)]

    def m(i: int, j: int) -> float:
        return r[0][i] * q[0][j] + r[1][i] * q[1][j] + r[2][i] * q[2][j]

    # Angular block D W diag(v0, v1, v2) W^T D, W = ((1, 0, -sp), (0, cr, sr cp), (0, -sr, cr cp)).
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    a00 = v0 + sp * sp * v2
    a01 = sp * sr * cp * v2
    a02 = sp * cr * cp * v2
    a11 = cr * cr * v1 + sr * sr * cp * cp * v2
    a12 = -cr * sr * v1 + sr * cr * cp * cp * v2
    a22 = sr * sr * v1 + cr * cr * cp * cp * v2
    velocity = [
        m(0, 0), -m(0, 1), -m(0, 2), 0.0, 0.0, 0.0,
        m(1, 1), m(1, 2), 0.0, 0.0, 0.0,
        m(2, 2), 0.0, 0.0, 0.0,
        a00, a01, a02,
        a11, a12,
        a22,
    ]  # fmt: skip
    return pose, velocity


def velocity_body_frd(estimate: StateEstimate) -> tuple[float, float, float]:
    """World velocity expressed in body FRD (m/s): ``D R^T v_world``."""
    return frd_pose(estimate).velocity_body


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


def ned_velocity(v_world: NDArray[np.float64], origin: LabOrigin) -> tuple[float, float, float]:
    """World velocity (m/s, z-up) as true (north, east, down) (m/s)."""
    east, north = _east_north(v_world, origin.heading)
    return north, east, -float(v_world[2])


def compass_heading(yaw: float, origin: LabOrigin) -> float:
    """Compass heading (rad in [0, 2 pi), clockwise from north) of the body x axis.

    World yaw is counter-clockwise from the world x axis, which points ``origin.heading``.
    """
    return _wrap(origin.heading - float(yaw)) % (2.0 * math.pi)
