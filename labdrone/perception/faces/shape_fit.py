"""Per-person shape adaptation of the 3D face model on neutral frames (thesis §4.4.2, eq. 4.3).

Eq. 4.3 estimates the shape parameters from a neutral, frontal image, where "the animation
parameters are zeros and the pose parameters are well known":
``tau_s = argmin sum_i (p_i - K T P_i(tau_s))^2`` with ``P = G + S tau_s`` (eq. 4.1).

Here, over F neutral frames (the pipeline's baseline window):

- "frontal" is taken as facing the camera: in each frame the head's yaw and pitch are zero relative
  to the line of sight (`labdrone.perception.faces.head_pose`), its roll and translation are free;
  the line of sight comes from a first EPnP + LM pose with the generic model. Pitch in particular is
  poorly observed against an unknown face shape (a nose 8 mm higher looks like 12 degrees of
  pitch), which is why the thesis fixes the pose here;
- the shape parameters are shared by the frames and regularised by their prior spread
  (``tau / sigma``, `FaceModel.shape_sigma`), the landmark residuals weighted by 1 / ``pixel_sigma_px``:
  a maximum a posteriori fit that stays near the generic model where the frames say little;
- the problem is solved by Levenberg-Marquardt on the normal equations with an analytic Jacobian:
  about 30 ms of CPU for 10 frames with one BLAS thread (it runs once, at the end of the baseline;
  with OpenBLAS's threads on a loaded 2-core machine the 138 x 138 solves take 100 times longer).

The adapted model then gives yaw = pitch = 0 on the neutral head: later angles are relative to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import rot_x
from labdrone.perception.camera import CameraModel
from labdrone.perception.faces.head_pose import (
    HEAD_FLU_TO_H,
    HeadPoseEstimator,
    PoseParams,
    line_of_sight_rotation,
    reprojection_rms,
)
from labdrone.perception.faces.model import N_LANDMARKS, FaceModel

__all__ = ["ShapeFit", "adapt_shape", "frontal_rotation", "levenberg_marquardt"]


@dataclass(frozen=True, eq=False)
class ShapeFit:
    """The result of `adapt_shape`.

    Attributes
    ----------
    model : FaceModel
        The adapted model (``model.shape_params`` = ``tau``).
    tau : ndarray (m,)
        Shape parameters (eq. 4.3).
    rms_generic_px : float
        Mean over the frames of the reprojection RMS (px) of the generic model at its free best pose.
    rms_frontal_generic_px : float
        ... of the generic model constrained to face the camera (what the adaptation starts from).
    rms_adapted_px : float
        ... of the adapted model at the fitted frontal poses.
    rolls : ndarray (F,)
        Fitted roll (rad) of each frame.
    translations : ndarray (F, 3)
        Fitted head origin (m, camera frame) of each frame.
    """

    model: FaceModel
    tau: NDArray[np.float64]
    rms_generic_px: float
    rms_frontal_generic_px: float
    rms_adapted_px: float
    rolls: NDArray[np.float64]
    translations: NDArray[np.float64]


def frontal_rotation(line_of_sight: NDArray[np.float64], roll: float) -> NDArray[np.float64]:
    """(3, 3) ``head_to_camera`` rotation of a head facing the camera (yaw = pitch = 0) with
    ``roll`` (rad), given the `line_of_sight_rotation` (3, 3)."""
    return line_of_sight @ HEAD_FLU_TO_H @ rot_x(roll) @ HEAD_FLU_TO_H.T


def adapt_shape(model: FaceModel, landmarks: Any, camera: CameraModel, *, pixel_sigma_px: float = 1.5,
                max_iterations: int = 30) -> ShapeFit:
    """Fit the shape parameters of ``model`` to neutral frames facing the camera (eq. 4.3).

    Parameters
    ----------
    model : FaceModel
        Generic model (its own shape parameters are replaced, not added to).
    landmarks : array (F, 68, 2)
        Observed landmark pixels of F >= 1 neutral frames of the same person.
    camera : CameraModel
        The camera of the frames (landmarks are undistorted first).
    pixel_sigma_px : float
        Landmark noise (px) weighing the frames against the shape prior.
    max_iterations : int
        Bound on the Levenberg-Marquardt iterations.

    Raises
    ------
    ValueError
        When the landmarks are not (F, 68, 2) finite pixels or no frame has a plausible pose.
    """
    lm = np.asarray(landmarks, dtype=float)
    if lm.ndim == 2:
        lm = lm[None]
    if lm.ndim != 3 or lm.shape[1:] != (N_LANDMARKS, 2) or len(lm) == 0 or not np.all(np.isfinite(lm)):
        raise ValueError(f"adapt_shape: landmarks must be finite (F, 68, 2) pixels with F >= 1; got shape {lm.shape}")
    if not pixel_sigma_px > 0.0:
        raise ValueError(f"adapt_shape: pixel_sigma_px must be positive; got {pixel_sigma_px!r}")
    generic = model.generic()
    est = HeadPoseEstimator(generic, camera, params=PoseParams(track=False))
    frames, los, rolls0, ts0, rms_free = [], [], [], [], []
    for f in lm:
        pts = est.ideal_points(f)
        pose = est.estimate_ideal(pts)
        if pose is None:
            continue
        frames.append(pts)
        los.append(line_of_sight_rotation(pose.translation))
        rolls0.append(pose.roll)
        ts0.append(pose.translation)
        rms_free.append(pose.reprojection_rms_px)
    if not frames:
        raise ValueError(f"adapt_shape: none of the {len(lm)} frames has a plausible head pose ({est.last_failure})")
    p = np.stack(frames)  # (F, K, 2)
    los_a = np.stack(los)
    n_f, k = p.shape[:2]
    g = generic.points
    basis = generic.shape_basis  # (m, K, 3)
    m = basis.shape[0]
    sigma = generic.shape_sigma
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy

    def unpack(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        return x[:n_f], x[n_f:4 * n_f].reshape(n_f, 3), x[4 * n_f:]

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        rolls, ts, tau = unpack(x)
        shape = g + np.tensordot(tau, basis, axes=1)
        out = np.empty(2 * n_f * k + m)
        for i in range(n_f):
            xc = shape @ frontal_rotation(los_a[i], rolls[i]).T + ts[i]
            out[2 * k * i:2 * k * (i + 1)] = np.concatenate([
                fx * xc[:, 0] / xc[:, 2] + cx - p[i, :, 0], fy * xc[:, 1] / xc[:, 2] + cy - p[i, :, 1]]) / pixel_sigma_px
        out[2 * n_f * k:] = tau / sigma
        return out

    def jacobian(x: NDArray[np.float64]) -> NDArray[np.float64]:
        rolls, ts, tau = unpack(x)
        shape = g + np.tensordot(tau, basis, axes=1)
        jac = np.zeros((2 * n_f * k + m, 4 * n_f + m))
        for i in range(n_f):
            r = frontal_rotation(los_a[i], rolls[i])
            c, s = math.cos(rolls[i]), math.sin(rolls[i])
            d_rx = np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])
            dr = los_a[i] @ HEAD_FLU_TO_H @ d_rx @ HEAD_FLU_TO_H.T
            xc = shape @ r.T + ts[i]
            iz = 1.0 / xc[:, 2]
            # d(u, v)/dX of the pinhole projection, per point (K, 3)
            du = np.column_stack([fx * iz, np.zeros(k), -fx * xc[:, 0] * iz * iz])
            dv = np.column_stack([np.zeros(k), fy * iz, -fy * xc[:, 1] * iz * iz])
            rows_u = slice(2 * k * i, 2 * k * i + k)
            rows_v = slice(2 * k * i + k, 2 * k * (i + 1))
            dx_droll = shape @ dr.T  # (K, 3)
            jac[rows_u, i] = np.sum(du * dx_droll, axis=1)
            jac[rows_v, i] = np.sum(dv * dx_droll, axis=1)
            jac[rows_u, n_f + 3 * i:n_f + 3 * i + 3] = du
            jac[rows_v, n_f + 3 * i:n_f + 3 * i + 3] = dv
            dx_dtau = np.einsum("mkj,ij->mki", basis, r)  # (m, K, 3): R B_j
            jac[rows_u, 4 * n_f:] = np.einsum("kj,mkj->km", du, dx_dtau)
            jac[rows_v, 4 * n_f:] = np.einsum("kj,mkj->km", dv, dx_dtau)
        jac[:2 * n_f * k] /= pixel_sigma_px
        jac[2 * n_f * k:, 4 * n_f:] = np.diag(1.0 / sigma)
        return jac

    x0 = np.concatenate([np.array(rolls0), np.stack(ts0).reshape(-1), np.zeros(m)])
    frontal0 = _mean_rms(residuals(x0), n_f, k, pixel_sigma_px)
    rolls, ts, tau = unpack(levenberg_marquardt(residuals, jacobian, x0, max_iterations=max_iterations))
    adapted = generic.adapted(tau)
    rms_after = float(np.mean([
        reprojection_rms(adapted.points, p[i], frontal_rotation(los_a[i], rolls[i]), ts[i], camera) for i in range(n_f)
    ]))
    return ShapeFit(adapted, tau.copy(), float(np.mean(rms_free)), frontal0, rms_after, rolls.copy(), ts.copy())


def levenberg_marquardt(residuals, jacobian, x0: NDArray[np.float64], *, max_iterations: int,
                        tol: float = 1e-10) -> NDArray[np.float64]:
    """Minimise ``|residuals(x)|^2`` from ``x0``: steps ``(J'J + mu diag(J'J)) dx = -J'r``
    (Marquardt's scaling), ``mu`` divided by 3 after a step that lowers the cost, multiplied by 4
    (and the step retried) otherwise; stops when the relative cost decrease is below ``tol``."""
    x = np.array(x0, dtype=float)
    r = residuals(x)
    cost = float(r @ r)
    mu = 1e-3
    for _ in range(max_iterations):
        jac = jacobian(x)
        a = jac.T @ jac
        g = jac.T @ r
        d = np.diag(a).copy()
        d[d <= 0.0] = 1.0
        for _ in range(10):
            try:
                dx = np.linalg.solve(a + mu * np.diag(d), -g)
            except np.linalg.LinAlgError:
                mu *= 4.0
                continue
            r_new = residuals(x + dx)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                break
            mu *= 4.0
        else:
            return x
        x, r = x + dx, r_new
        improvement = (cost - cost_new) / max(cost, 1e-300)
        cost = cost_new
        mu = max(mu / 3.0, 1e-9)
        if improvement < tol:
            break
    return x


def _mean_rms(res: NDArray[np.float64], n_f: int, k: int, sigma: float) -> float:
    r = res[:2 * n_f * k].reshape(n_f, 2, k) * sigma
    return float(np.mean(np.sqrt(np.mean(np.sum(r * r, axis=1), axis=1))))
