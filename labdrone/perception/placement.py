"""Placing the object in the world, and the drone relative to a known object (thesis §3.7.2:
"given the homography transform and the pose of the drone ... the position of the instrument in
the map ... can serve as a localization landmark"; Fig. 3.10's chain of transforms).

All transforms are 4x4 ``a_to_b`` (``labdrone.geometry``); the chain is
``object -> camera -> body -> world``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import concat, invert_transform
from labdrone.perception.homography_pose import check_rigid_transform, skew

__all__ = [
    "object_to_world_from_drone",
    "camera_to_world_from_object",
    "body_to_world_from_object",
    "body_covariance_in_world",
]

Mat4 = NDArray[np.float64]


def object_to_world_from_drone(object_to_camera: Mat4, camera_to_body: Mat4, body_to_world: Mat4) -> Mat4:
    """``object_to_world`` of an object seen by a camera on a drone whose pose is known."""
    o2c = check_rigid_transform("object_to_camera", object_to_camera)
    c2b = check_rigid_transform("camera_to_body", camera_to_body)
    b2w = check_rigid_transform("body_to_world", body_to_world)
    return concat(concat(o2c, c2b), b2w)


def camera_to_world_from_object(camera_to_object: Mat4, object_to_world: Mat4) -> Mat4:
    """``camera_to_world`` from the camera's pose relative to an object placed in the world."""
    return concat(check_rigid_transform("camera_to_object", camera_to_object), check_rigid_transform("object_to_world", object_to_world))


def body_to_world_from_object(camera_to_object: Mat4, camera_to_body: Mat4, object_to_world: Mat4) -> Mat4:
    """``body_to_world`` of the drone from the homography pose and a known ``object_to_world``."""
    body_to_camera = invert_transform(check_rigid_transform("camera_to_body", camera_to_body))
    return concat(body_to_camera, camera_to_world_from_object(camera_to_object, object_to_world))


def body_covariance_in_world(
    covariance_object: NDArray[np.float64],
    camera_to_object: Mat4,
    camera_to_body: Mat4,
    object_to_world: Mat4,
) -> NDArray[np.float64]:
    """(6, 6) covariance of the drone body pose in the world from the homography pose covariance.

    Input: the ``ObjectPose.covariance`` convention, ``(delta_p, phi)`` of the camera in the object
    frame. Output: ``(delta_p, phi)`` of the *body* in the world frame: body origin error (m, world)
    and rotation-vector error applied on the left in the world (``R_true = exp([phi]x) R_est``).
    The object's own placement error is not included (add it if the landmark is uncertain).

    With ``R = R_object_to_world`` and ``b`` the body origin relative to the camera centre, in
    the world: ``delta_c_w = R delta_p``, ``phi_w = R phi`` and ``delta_p_body = delta_c_w - [b]x phi_w``.
    """
    cov = np.asarray(covariance_object, dtype=float)
    if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
        raise ValueError(f"covariance_object must be a finite (6, 6) matrix; got shape {cov.shape}")
    o2w = check_rigid_transform("object_to_world", object_to_world)
    c2w = camera_to_world_from_object(camera_to_object, o2w)
    b2c = invert_transform(check_rigid_transform("camera_to_body", camera_to_body))
    r = o2w[:3, :3]
    b = c2w[:3, :3] @ b2c[:3, 3]  # body origin minus camera centre, world axes
    skew_b = skew(b)
    jac = np.zeros((6, 6))
    jac[:3, :3] = r
    jac[:3, 3:] = -skew_b @ r
    jac[3:, 3:] = r
    out = jac @ cov @ jac.T
    return 0.5 * (out + out.T)
