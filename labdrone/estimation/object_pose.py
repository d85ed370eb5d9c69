"""Object-relative poses (instrument/pad by homography, face by PnP) as world pose observations.

Thesis §3.8.2 / Fig. 3.10: the camera pose relative to a landmark, cascaded with the landmark's
stored world pose, is a pose of the drone in the world:

    body_to_world = concat(concat(body_to_camera, camera_to_object), object_to_world)

The measurement covariance is propagated to first order from the covariance of the relative pose.
That covariance is given for a perturbation of ``camera_to_object`` in the object frame:
``t' = t + dt`` (camera centre in the object frame, m) and ``R' = exp([dtheta]x) R`` (rotation
vector in the object frame, rad), ordered (dt, dtheta). Then, with ``R_ow`` the landmark's rotation
and ``c = R_co t_bc`` the body origin seen from the camera, expressed in the object frame,

    d p_body_world = R_ow dt - R_ow [c]x dtheta,      d theta_world = R_ow dtheta

and the world rotation perturbation maps to Euler angles through the inverse of
``M = [Rz Ry e_x, Rz e_y, e_z]`` (the z-y'-x'' Euler-rate matrix: ``omega_world = M (droll, dpitch,
dyaw)``).

The landmark's own pose uncertainty (optional ``landmark_covariance``) is given for a perturbation
of ``object_to_world`` in the world frame: ``t_ow' = t_ow + dt_l``, ``R_ow' = exp([dtheta_l]x) R_ow``,
ordered (dt_l m, dtheta_l rad). With ``q = R_ow p_bo`` the body origin relative to the landmark,
in world axes (``p_bo`` the body origin in the landmark frame),

    d p_body_world = dt_l - [q]x dtheta_l,      d theta_world = dtheta_l

and it is added to ``R`` as ``J_l Sigma_l J_l'`` (independent of the relative pose's error: the
landmark was placed by another measurement). It is a per-observation, first-order inflation: a
landmark error is the same in every observation of that landmark (a bias, not white noise), so a
filter that fuses many of them still converges onto the landmark's frame; this keeps each
observation honest (gating, the weight against navdata), it does not make the landmark a state.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import Mat4, concat, invert_transform, matrix_to_euler, rot_y, rot_z

__all__ = ["check_covariance", "check_transform", "euler_rate_matrix", "object_pose_observation"]


def check_transform(name: str, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rigid 4x4 transform as float, or ValueError naming ``name``."""
    a = np.asarray(t, dtype=float)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite (4, 4) transform; got shape {a.shape}")
    r = a[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0.0:
        raise ValueError(f"{name} must have a rotation (orthonormal, det +1) in its top-left 3x3")
    return a


def euler_rate_matrix(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """``M`` (3, 3) with ``omega_world = M (droll, dpitch, dyaw)`` for ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    rz = rot_z(yaw)
    m = np.empty((3, 3))
    m[:, 0] = rz @ rot_y(pitch)[:, 0]
    m[:, 1] = rz[:, 1]
    m[:, 2] = (0.0, 0.0, 1.0)
    return m


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def check_covariance(name: str, c: NDArray[np.float64], n: int = 6) -> NDArray[np.float64]:
    """A finite symmetric positive semi-definite ``(n, n)`` matrix as float, or ValueError naming
    ``name``."""
    a = np.asarray(c, dtype=float)
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite ({n}, {n}) matrix; got shape {a.shape}")
    scale = max(float(np.max(np.abs(a))), 1e-300)
    if not np.allclose(a, a.T, rtol=0.0, atol=1e-9 * scale):
        raise ValueError(f"{name} must be symmetric")
    if float(np.linalg.eigvalsh(0.5 * (a + a.T))[0]) < -1e-9 * scale:
        raise ValueError(f"{name} must be positive semi-definite")
    return a


def object_pose_observation(camera_to_object: Mat4, object_to_world: Mat4,
                            covariance: NDArray[np.float64], camera_to_body: Mat4,
                            landmark_covariance: NDArray[np.float64] | None = None
                            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The body pose in the world implied by a relative pose, and its covariance.

    Parameters
    ----------
    camera_to_object : ndarray (4, 4)
        Camera pose in the landmark frame (maps camera points to landmark points).
    object_to_world : ndarray (4, 4)
        The landmark's stored world pose.
    covariance : ndarray (6, 6)
        Covariance of ``camera_to_object`` as (dt m, dtheta rad) in the object frame (module doc).
    camera_to_body : ndarray (4, 4)
        Extrinsics of the camera that saw the landmark.
    landmark_covariance : ndarray (6, 6), optional
        Covariance of ``object_to_world`` as (dt_l m, dtheta_l rad) in the world frame (module
        doc); None (default) or zero: the landmark's pose is taken as exact.

    Returns
    -------
    z : ndarray (6,)
        (x, y, z) m world and (roll, pitch, yaw) rad of the body.
    R : ndarray (6, 6)
        Covariance of ``z``.
    """
    c2o = check_transform("camera_to_object", camera_to_object)
    o2w = check_transform("object_to_world", object_to_world)
    c2b = check_transform("camera_to_body", camera_to_body)
    cov = np.asarray(covariance, dtype=float)
    if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
        raise ValueError(f"covariance must be a finite (6, 6) matrix; got shape {cov.shape}")
    b2c = invert_transform(c2b)
    b2w = concat(concat(b2c, c2o), o2w)
    roll, pitch, yaw = matrix_to_euler(b2w[:3, :3])
    if abs(math.cos(pitch)) < 1e-3:
        raise ValueError("object_pose_observation: the implied body pitch is at the gimbal lock")
    r_ow = o2w[:3, :3]
    c = c2o[:3, :3] @ b2c[:3, 3]
    J = np.zeros((6, 6))
    J[:3, :3] = r_ow
    J[:3, 3:] = -r_ow @ _skew(c)
    J[3:, 3:] = np.linalg.solve(euler_rate_matrix(roll, pitch, yaw), r_ow)
    R = J @ cov @ J.T
    if landmark_covariance is not None:
        lcov = check_covariance("landmark_covariance", landmark_covariance)
        q = b2w[:3, 3] - o2w[:3, 3]  # R_ow p_bo: the body origin from the landmark, world axes
        J_l = np.zeros((6, 6))
        J_l[:3, :3] = np.eye(3)
        J_l[:3, 3:] = -_skew(q)
        J_l[3:, 3:] = J[3:, 3:] @ r_ow.T  # M^-1: the world rotation perturbation to Euler rates
        R = R + J_l @ lcov @ J_l.T
    z = np.array([b2w[0, 3], b2w[1, 3], b2w[2, 3], roll, pitch, yaw])
    return z, 0.5 * (R + R.T)
