"""Frames, rotations and rigid transforms, written once (DESIGN.md "Frames and units").

Conventions
-----------
- World W: origin at the landing-pad centre, x forward along the initial heading, y left, z up.
- Body B: x forward, y left, z up (FLU).
- Euler angles: ``body_to_world = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (intrinsic z-y'-x'').
  With z up, positive yaw turns left (counter-clockwise seen from above), positive pitch puts the
  nose *down* (thrust tilts forward, the drone accelerates along +x), positive roll puts the right
  side down (the drone accelerates along -y).
- Cameras: OpenCV convention, x right, y down, z along the optical axis.
- Transforms are 4x4 homogeneous matrices named for what they map: ``camera_to_body`` takes a point
  expressed in the camera frame to the body frame, ``concat(a_to_b, b_to_c)`` is ``a_to_c``.
- Quaternions are (w, x, y, z).
- MAVLink export (earth-fixed FRD / body FRD): x kept, y and z negated; roll kept, pitch and yaw
  negated. The AR.Drone's own conventions (navdata angles, PCMD) follow the same FRD mapping.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Mat3",
    "Mat4",
    "Vec3",
    "wrap_angle",
    "angle_diff",
    "rot_x",
    "rot_y",
    "rot_z",
    "euler_to_matrix",
    "matrix_to_euler",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "make_transform",
    "invert_transform",
    "concat",
    "transform_points",
    "rotation_angle",
    "FRONT_CAMERA_TO_BODY_ROTATION",
    "BOTTOM_CAMERA_TO_BODY_ROTATION",
    "camera_to_body",
    "pose_to_transform",
    "transform_to_pose",
    "flu_to_frd_vector",
    "flu_to_frd_euler",
    "flu_to_frd_quaternion",
]

Vec3 = NDArray[np.float64]  # (3,)
Mat3 = NDArray[np.float64]  # (3, 3)
Mat4 = NDArray[np.float64]  # (4, 4)


def wrap_angle(angle: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Wrap an angle (rad), scalar or array, into [-pi, pi)."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + math.pi, 2.0 * math.pi) - math.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def angle_diff(a: float, b: float) -> float:
    """Shortest signed difference ``a - b`` (rad), in [-pi, pi)."""
    return float(wrap_angle(a - b))


def rot_x(angle: float) -> Mat3:
    """Rotation about x by ``angle`` (rad), active, right-handed."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> Mat3:
    """Rotation about y by ``angle`` (rad), active, right-handed."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> Mat3:
    """Rotation about z by ``angle`` (rad), active, right-handed."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_to_matrix(roll: float, pitch: float, yaw: float) -> Mat3:
    """``body_to_world`` rotation from roll, pitch, yaw (rad): ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_euler(rotation: Mat3) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad of a ``body_to_world`` rotation; inverse of `euler_to_matrix`.

    Pitch is in [-pi/2, pi/2]; at the gimbal lock (|pitch| = pi/2) roll is set to 0.
    """
    r = np.asarray(rotation, dtype=float)
    sp = -float(np.clip(r[2, 0], -1.0, 1.0))
    pitch = math.asin(sp)
    if abs(sp) > 1.0 - 1e-12:
        return 0.0, pitch, math.atan2(-r[0, 1], r[1, 1])
    roll = math.atan2(r[2, 1], r[2, 2])
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def matrix_to_quaternion(rotation: Mat3) -> NDArray[np.float64]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    r = np.asarray(rotation, dtype=float)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0.0 else q


def quaternion_to_matrix(q: NDArray[np.float64]) -> Mat3:
    """Rotation matrix of a quaternion (w, x, y, z); normalised first."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def make_transform(rotation: Mat3, translation: Vec3) -> Mat4:
    """4x4 ``a_to_b`` from the rotation of frame a's axes in b and a's origin in b (m)."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def invert_transform(a_to_b: Mat4) -> Mat4:
    """``b_to_a`` of a rigid ``a_to_b`` (uses R^T, not a general inverse)."""
    r = a_to_b[:3, :3]
    t = a_to_b[:3, 3]
    return make_transform(r.T, -r.T @ t)


def concat(a_to_b: Mat4, b_to_c: Mat4) -> Mat4:
    """``a_to_c`` = ``b_to_c @ a_to_b`` (pytransform3d's argument order)."""
    return b_to_c @ a_to_b


def transform_points(a_to_b: Mat4, p_a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points (N, 3) or (3,) in frame a mapped into frame b."""
    p = np.asarray(p_a, dtype=float)
    return p @ a_to_b[:3, :3].T + a_to_b[:3, 3]


def rotation_angle(rotation: Mat3) -> float:
    """Angle (rad, in [0, pi]) of a rotation matrix; the distance of two rotations is
    ``rotation_angle(r1.T @ r2)``.

    atan2 of sin and cos rather than acos of the trace, which loses half the digits near 0.
    """
    r = np.asarray(rotation, dtype=float)
    sin_angle = 0.5 * math.sqrt((r[2, 1] - r[1, 2]) ** 2 + (r[0, 2] - r[2, 0]) ** 2 + (r[1, 0] - r[0, 1]) ** 2)
    cos_angle = 0.5 * (np.trace(r) - 1.0)
    return math.atan2(sin_angle, cos_angle)


# Front camera: optical axis z_cam = body +x, x_cam (right) = body -y, y_cam (down) = body -z.
FRONT_CAMERA_TO_BODY_ROTATION: Mat3 = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
)
# Bottom camera: optical axis z_cam = body -z; image top (-y_cam) towards the nose, so
# y_cam = body -x and x_cam (right in the image) = body -y.
BOTTOM_CAMERA_TO_BODY_ROTATION: Mat3 = np.array(
    [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
)


def camera_to_body(rotation: Mat3, position_body: Vec3) -> Mat4:
    """``camera_to_body`` from the camera axes in the body frame and the camera centre (m, body)."""
    return make_transform(np.asarray(rotation, dtype=float), np.asarray(position_body, dtype=float))


def pose_to_transform(position: Vec3, roll: float, pitch: float, yaw: float) -> Mat4:
    """``body_to_world`` from a position (m, world) and Euler angles (rad)."""
    return make_transform(euler_to_matrix(roll, pitch, yaw), np.asarray(position, dtype=float))


def transform_to_pose(body_to_world: Mat4) -> tuple[Vec3, float, float, float]:
    """(position (3,) m, roll, pitch, yaw rad) of a ``body_to_world`` transform."""
    roll, pitch, yaw = matrix_to_euler(body_to_world[:3, :3])
    return body_to_world[:3, 3].copy(), roll, pitch, yaw


_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def flu_to_frd_vector(v: Vec3) -> Vec3:
    """A vector of the z-up world (or FLU body) expressed in earth-fixed FRD (or body FRD)."""
    return _FLU_TO_FRD @ np.asarray(v, dtype=float)


def flu_to_frd_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Euler angles in the MAVLink/AR.Drone FRD convention: roll kept, pitch and yaw negated.

    Yaw is wrapped; this is exact: ``R_frd = D R_flu D`` with ``D = diag(1, -1, -1)``.
    """
    return roll, -pitch, float(wrap_angle(-yaw))


def flu_to_frd_quaternion(q_flu: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternion (w, x, y, z) of body-FRD → earth-FRD from body-FLU → world-FLU."""
    w, x, y, z = np.asarray(q_flu, dtype=float)
    return np.array([w, x, -y, -z])
