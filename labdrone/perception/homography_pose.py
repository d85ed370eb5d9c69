"""Camera pose relative to a planar object from a homography (thesis §3.7.1).

Object frame O: origin at the centre of the planar object, x right and y down as seen in the
template (facing the object), z = x × y pointing INTO the object (away from a camera that sees its
face). A camera facing the object squarely thus has ``object_to_camera`` rotation = identity and
the object at ``t = (0, 0, d)``; this is the frame in which the homography factorises as
``H ~ K [r1 r2 t]`` (thesis §3.7.1).

Covariance convention (`ObjectPose.covariance`, (6, 6)): the error state is
``(delta_p, phi)`` where ``delta_p`` (m) is the error of the camera centre expressed in the object
frame and ``phi`` (rad) the rotation-vector error of ``camera_to_object`` applied on the left in
the object frame: ``R_true = exp([phi]x) R_est``. It is propagated to first order from the
image-corner noise of the homography.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import invert_transform, make_transform, rotation_angle
from labdrone.perception.camera import CameraModel
from labdrone.perception.template import Template

__all__ = [
    "ObjectPose",
    "rotation_from_homography",
    "pose_from_homography",
    "pose_covariance",
    "project_object_corners",
    "homography_from_pose",
    "predict_homography",
    "check_homography",
    "check_rigid_transform",
    "skew",
    "pose_difference",
]


def check_homography(name: str, h: object) -> NDArray[np.float64]:
    """``h`` as a finite, non-singular (3, 3) float array; raise ValueError naming ``name``."""
    a = np.asarray(h, dtype=float)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite (3, 3) homography; got shape {a.shape}")
    if abs(np.linalg.det(a)) < 1e-12 * max(1.0, float(np.abs(a).max()) ** 3):
        raise ValueError(f"{name} is singular: {a.tolist()}")
    return a


def check_rigid_transform(name: str, t: object, *, tol: float = 1e-6) -> NDArray[np.float64]:
    """``t`` as a finite (4, 4) rigid transform: rotation block orthonormal with det +1 (to
    ``tol``), last row (0, 0, 0, 1); raise ValueError naming ``name`` and what is wrong."""
    a = np.asarray(t, dtype=float)
    if a.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) rigid transform; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; got {a.tolist()}")
    r = a[:3, :3]
    orth = float(np.abs(r.T @ r - np.eye(3)).max())
    if orth > tol or np.linalg.det(r) < 0.0:
        raise ValueError(
            f"{name} must have a rotation block (orthonormal, det +1); got |R'R - I| = {orth:.2g}, "
            f"det {np.linalg.det(r):.3f}"
        )
    if np.abs(a[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > tol:
        raise ValueError(f"{name} must have (0, 0, 0, 1) as last row; got {a[3].tolist()}")
    return a


def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) cross-product matrix of a (3,) vector: ``skew(a) @ b == a x b``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass(frozen=True, eq=False)
class ObjectPose:
    """Pose of the camera relative to a planar object, with its uncertainty.

    Attributes
    ----------
    object_to_camera : ndarray (4, 4)
        Rigid transform mapping object-frame points (m) to the camera frame (OpenCV axes).
    covariance : ndarray (6, 6)
        Covariance of the error ``(delta_p (m), phi (rad))`` of the camera pose in the object frame
        (module docstring).
    """

    object_to_camera: NDArray[np.float64] = field(repr=False)
    covariance: NDArray[np.float64] = field(repr=False)

    @property
    def camera_to_object(self) -> NDArray[np.float64]:
        """(4, 4) camera frame to object frame."""
        return invert_transform(self.object_to_camera)

    @property
    def camera_position(self) -> NDArray[np.float64]:
        """(3,) camera centre in the object frame (m); z < 0 when the camera sees the face."""
        return self.camera_to_object[:3, 3]

    @property
    def distance(self) -> float:
        """Camera centre to object centre (m)."""
        return float(np.linalg.norm(self.object_to_camera[:3, 3]))

    @property
    def depth(self) -> float:
        """Object centre depth along the optical axis (m)."""
        return float(self.object_to_camera[2, 3])


def _nearest_rotation(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Closest rotation to ``m`` in the Frobenius norm (orthogonal Procrustes, det = +1)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def rotation_from_homography(
    h_object_to_image: NDArray[np.float64], camera: CameraModel
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R (3, 3), t (3,) m) of ``object_to_camera`` by the closed form of thesis §3.7.1.

    ``h_object_to_image`` maps object-plane points (X, Y, 1) in metres to ideal (undistorted)
    pixels. ``[r1 r2 t] = K^-1 H / lambda`` with lambda the mean norm of the first two columns
    (the thesis uses the first column's norm alone; averaging halves the bias of a noisy H),
    ``r3 = r1 x r2``, and R projected onto SO(3) by SVD ("forcing the rotation to be orthonormal").
    The sign of H is chosen so that the object is in front of the camera (t_z > 0).
    """
    m = camera.K_inv @ h_object_to_image
    lam = 0.5 * (np.linalg.norm(m[:, 0]) + np.linalg.norm(m[:, 1]))
    if m[2, 2] < 0.0:
        lam = -lam
    r1 = m[:, 0] / lam
    r2 = m[:, 1] / lam
    r = _nearest_rotation(np.column_stack([r1, r2, _cross(r1, r2)]))
    return r, m[:, 2] / lam


def homography_from_pose(
    object_to_camera: NDArray[np.float64], camera: CameraModel, template: Template
) -> NDArray[np.float64]:
    """(3, 3) homography template pixels -> ideal image pixels of a pose (normalised h33 = 1)."""
    r = object_to_camera[:3, :3]
    t = object_to_camera[:3, 3]
    h = camera.K @ np.column_stack([r[:, 0], r[:, 1], t]) @ template.template_to_object
    return h / h[2, 2]


def predict_homography(
    object_to_camera: NDArray[np.float64],
    previous_camera_to_camera: NDArray[np.float64],
    camera: CameraModel,
    template: Template,
) -> NDArray[np.float64]:
    """Homography expected after the camera moved (the tracker's ``predicted_homography``).

    Parameters
    ----------
    object_to_camera : ndarray (4, 4)
        The object's pose in the previous frame's camera.
    previous_camera_to_camera : ndarray (4, 4)
        The camera's motion between the two frames: maps points of the previous camera frame into
        the current one, e.g. ``concat(camera_to_world_prev, world_to_camera_now)`` from the
        estimator's delay-compensated poses at the two capture times.

    Raises
    ------
    ValueError
        When either transform is not a finite rigid transform (`check_rigid_transform`), or the
        object ends up behind or in the plane of the camera (no homography exists). A tracker in
        flight uses `PlanarTracker.predict_homography`, which reports such a motion as no
        prediction instead.
    """
    motion = check_rigid_transform("previous_camera_to_camera", previous_camera_to_camera)
    o2c = motion @ check_rigid_transform("object_to_camera", object_to_camera)
    if o2c[2, 3] <= 0.0:
        raise ValueError(
            f"predict_homography: after the motion the object centre is at depth {o2c[2, 3]:.3f} m, "
            "expected in front of the camera (> 0)"
        )
    return homography_from_pose(o2c, camera, template)


def project_object_corners(h_template_to_image: NDArray[np.float64], template: Template) -> NDArray[np.float64]:
    """(4, 2) image pixels of the template's outer corners under a homography."""
    c = cv2.perspectiveTransform(template.corners_px.reshape(-1, 1, 2), h_template_to_image)
    return c.reshape(-1, 2)


def _grid_correspondences(h_template_to_image: NDArray[np.float64], template: Template, n: int = 5):
    """Object points (n*n, 3) on the object and their images (n*n, 2) under ``h``."""
    u = np.linspace(-0.5, template.width_px - 0.5, n)
    v = np.linspace(-0.5, template.height_px - 0.5, n)
    uu, vv = np.meshgrid(u, v)
    tpl = np.column_stack([uu.ravel(), vv.ravel(), np.ones(n * n)])
    obj = tpl @ template.template_to_object.T
    img = tpl @ h_template_to_image.T
    img = img[:, :2] / img[:, 2:3]
    return np.column_stack([obj[:, :2], np.zeros(n * n)]), img


def _closed_form_pose(h_template_to_image, template, camera):
    return rotation_from_homography(h_template_to_image @ template.object_to_template, camera)


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    # np.cross is ~10x slower than this for 3-vectors (axis handling); it runs per frame.
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def pose_covariance(
    object_to_camera: NDArray[np.float64],
    template: Template,
    camera: CameraModel,
    *,
    corner_sigma_px: float,
    points_object: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """(6, 6) first-order covariance of the camera pose (module docstring convention).

    Gauss-Newton covariance of the least-squares pose from image points with independent
    isotropic noise ``corner_sigma_px`` (px): ``Sigma = s^2 (J^T J)^-1`` with J the Jacobian of
    the ideal projections of ``points_object`` (default: the four outer corners, the information a
    homography carries) with respect to the error state ``(delta_p, phi)``.
    """
    pts = template.corners_object if points_object is None else np.asarray(points_object, dtype=float)
    r_oc = object_to_camera[:3, :3]
    t_oc = object_to_camera[:3, 3]
    p_cam = pts @ r_oc.T + t_oc  # (N, 3) in the camera frame
    x, y, z = p_cam[:, 0], p_cam[:, 1], p_cam[:, 2]
    n = len(pts)
    # d(pixel)/d(p_cam): pinhole projection derivative, (N, 2, 3)
    d_proj = np.zeros((n, 2, 3))
    d_proj[:, 0, 0] = camera.fx / z
    d_proj[:, 0, 2] = -camera.fx * x / z**2
    d_proj[:, 1, 1] = camera.fy / z
    d_proj[:, 1, 2] = -camera.fy * y / z**2
    # Camera centre c (object frame) and R_co = r_oc^T: p_cam = R_co^T (P - c).
    # delta_p moves c:             d p_cam = -R_co^T delta_p = -r_oc delta_p
    # phi (R_co <- exp([phi]x) R_co): d p_cam = R_co^T [P - c]x phi = r_oc [P - c]x phi
    c = -r_oc.T @ t_oc
    jac = np.zeros((n, 2, 6))
    for i in range(n):
        jac[i, :, :3] = d_proj[i] @ (-r_oc)
        jac[i, :, 3:] = d_proj[i] @ (r_oc @ skew(pts[i] - c))
    j = jac.reshape(2 * n, 6)
    info = j.T @ j
    cov = corner_sigma_px**2 * np.linalg.pinv(info)
    return 0.5 * (cov + cov.T)


def pose_from_homography(
    h_template_to_image: NDArray[np.float64],
    template: Template,
    camera: CameraModel,
    *,
    corner_sigma_px: float = 0.5,
    refine: bool = True,
) -> ObjectPose:
    """Camera pose relative to the object from a homography (thesis §3.7.1).

    Parameters
    ----------
    h_template_to_image : ndarray (3, 3)
        Maps template pixels to ideal (undistorted) image pixels of ``camera``.
    template : Template
        Gives the physical scale (``size_m``) that removes the homography's scale ambiguity.
    camera : CameraModel
        Its K is used; distortion must already have been removed from the pixels.
    corner_sigma_px : float
        Image noise of the homography's corners (px) for the covariance.
    refine : bool
        After the closed form, minimise the reprojection error of a 5x5 grid of object points
        mapped by ``h`` (Levenberg-Marquardt, ``cv2.solvePnPRefineLM``): the rigid pose closest to
        ``h`` in image space, which the SVD projection alone is not.
    """
    h = check_homography("h_template_to_image", h_template_to_image)
    r, t = _closed_form_pose(h, template, camera)
    if refine:
        obj, img = _grid_correspondences(h, template)
        rvec, _ = cv2.Rodrigues(r)
        tvec = t.reshape(3, 1).copy()
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.K, None, rvec, tvec)
        r, _ = cv2.Rodrigues(rvec)
        t = tvec.ravel()
    object_to_camera = make_transform(r, t)
    cov = pose_covariance(object_to_camera, template, camera, corner_sigma_px=corner_sigma_px)
    return ObjectPose(object_to_camera, cov)


def pose_difference(a_to_b: NDArray[np.float64], c_to_b: NDArray[np.float64]) -> tuple[float, float]:
    """(distance between the two origins (m), rotation angle (rad)) of two poses in frame b.

    With ``camera_to_object`` poses this is how far and how much the camera moved (Fig. 3.9's
    D and beta tests)."""
    dt = float(np.linalg.norm(a_to_b[:3, 3] - c_to_b[:3, 3]))
    return dt, rotation_angle(a_to_b[:3, :3].T @ c_to_b[:3, :3])
