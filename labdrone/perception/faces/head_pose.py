"""Head pose from 2D landmarks and a 3D face model by PnP (thesis §4.4.4, Table 4.1).

EPnP (Lepetit et al. 2009) gives the pose without a prior, at the first frame and after a loss;
while tracking, Levenberg-Marquardt starts from the previous frame's pose (the thesis' "NLM", its
best method in Table 4.1: same accuracy as EPnP + NLM, cheaper). A tracked pose that fails the
plausibility checks (reprojection error, distance, jump from the previous pose) is recomputed by
EPnP + LM in the same frame.

Frames and angles
-----------------
``head_to_camera`` maps the head frame H (`labdrone.perception.faces.model`: x to the subject's
left, y down, z into the head, origin between the outer eye corners; metres) into the OpenCV camera
frame (x right, y down, z forward).

Yaw, pitch and roll are the head's attitude relative to *facing the camera*: the reference
orientation F has its z axis along the line of sight from the camera centre to the head origin
(`line_of_sight_rotation`), so a face that looks at the camera has yaw = pitch = 0 wherever it is
in the image. They are `labdrone.geometry`'s z-y'-x'' Euler angles of the head written in
forward-left-up axes (``head_flu_to_F = Rz(yaw) Ry(pitch) Rx(roll)``), hence:

- yaw > 0: the head turns to the subject's left (the nose moves to the image right);
- pitch > 0: the head tilts down (nose down);
- roll > 0: the head tilts towards the subject's right shoulder (the image-left eye goes lower).

After shape adaptation on a neutral segment (eq. 4.3, `labdrone.perception.faces.shape_fit`) the
neutral head is the zero of yaw and pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import Mat3, Mat4, euler_to_matrix, make_transform, matrix_to_euler, rotation_angle
from labdrone.perception.camera import CameraModel, check_points2d
from labdrone.perception.faces.model import FaceModel

__all__ = [
    "HEAD_FLU_TO_H",
    "PoseMethod",
    "HeadPose",
    "PoseParams",
    "HeadPoseEstimator",
    "line_of_sight_rotation",
    "pose_angles",
    "head_to_camera_from_angles",
    "reprojection_rms",
    "solve_epnp",
    "refine_lm",
]

# Forward-left-up head axes written in H: forward = -z_H, left = +x_H, up = -y_H.
HEAD_FLU_TO_H: Mat3 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


class PoseMethod(Enum):
    """How the pose of a frame was obtained (Table 4.1's rows)."""

    EPNP = "epnp"  # EPnP alone
    EPNP_LM = "epnp+lm"  # EPnP, then Levenberg-Marquardt from it
    LM = "lm"  # Levenberg-Marquardt from the previous frame's pose (tracking)


def line_of_sight_rotation(translation: Any) -> Mat3:
    """Rotation (3, 3), camera frame, of the head orientation that faces the camera from
    ``translation`` (3,) (head origin in the camera frame, m): its z axis points along the line
    of sight away from the camera, its x axis is horizontal in the camera (perpendicular to y_cam).
    Identity on the optical axis.
    """
    t = np.asarray(translation, dtype=float).reshape(3)
    n = math.sqrt(float(t @ t))
    if not math.isfinite(n) or n == 0.0:
        raise ValueError(f"line_of_sight_rotation: translation must be finite and non-zero (m); got {t}")
    z = t / n
    # x = e_y x z, y = z x x, written out (np.cross costs 20 us)
    nx = math.hypot(z[0], z[2])
    if nx < 1e-9:  # looking straight up or down the camera's y axis
        x = np.array([1.0, 0.0, 0.0])
    else:
        x = np.array([z[2] / nx, 0.0, -z[0] / nx])
    y = np.array([z[1] * x[2], z[2] * x[0] - z[0] * x[2], -z[1] * x[0]])
    return np.column_stack([x, y, z])


def pose_angles(head_to_camera: Any) -> tuple[float, float, float]:
    """(yaw, pitch, roll) in rad of a head pose, relative to facing the camera (module docstring)."""
    t = np.asarray(head_to_camera, dtype=float)
    q = line_of_sight_rotation(t[:3, 3]).T @ t[:3, :3]
    roll, pitch, yaw = matrix_to_euler(HEAD_FLU_TO_H.T @ q @ HEAD_FLU_TO_H)
    return yaw, pitch, roll


def head_to_camera_from_angles(yaw: float, pitch: float, roll: float, translation: Any) -> Mat4:
    """(4, 4) ``head_to_camera`` with the head origin at ``translation`` (3,) (m, camera frame) and
    attitude (yaw, pitch, roll) in rad relative to facing the camera; inverse of `pose_angles`."""
    t = np.asarray(translation, dtype=float).reshape(3)
    r = line_of_sight_rotation(t) @ HEAD_FLU_TO_H @ euler_to_matrix(roll, pitch, yaw) @ HEAD_FLU_TO_H.T
    return make_transform(r, t)


def reprojection_rms(points_h: NDArray[np.float64], ideal_px: NDArray[np.float64], rotation: Mat3,
                     translation: NDArray[np.float64], camera: CameraModel) -> float:
    """RMS (px) of the distances between ideal pixels (K, 2) and the pinhole projection of the
    model points (K, 3) (m, head frame) at the pose; inf when a point is not in front."""
    x = points_h @ rotation.T + translation.reshape(1, 3)
    if np.any(x[:, 2] <= 0.0):
        return math.inf
    u = camera.fx * x[:, 0] / x[:, 2] + camera.cx - ideal_px[:, 0]
    v = camera.fy * x[:, 1] / x[:, 2] + camera.cy - ideal_px[:, 1]
    return float(np.sqrt(np.mean(u * u + v * v)))


def solve_epnp(points_h: NDArray[np.float64], ideal_px: NDArray[np.float64], k: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """EPnP (``cv2.SOLVEPNP_EPNP``): (rvec (3, 1), tvec (3, 1) m) of ``head_to_camera`` from model
    points (K, 3) and ideal pixels (K, 2), or None when OpenCV fails."""
    try:
        ok, rvec, tvec = cv2.solvePnP(points_h, ideal_px, k, None, flags=cv2.SOLVEPNP_EPNP)
    except cv2.error:
        return None
    if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        return None
    return rvec.reshape(3, 1).astype(float), tvec.reshape(3, 1).astype(float)


def refine_lm(points_h: NDArray[np.float64], ideal_px: NDArray[np.float64], k: NDArray[np.float64],
              rvec: NDArray[np.float64], tvec: NDArray[np.float64], *, iterations: int
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Levenberg-Marquardt (``cv2.solvePnPRefineLM``) from (rvec, tvec), at most ``iterations``
    iterations; returns the refined copies, or None when OpenCV fails or the result is not finite.
    """
    # OpenCV refines rvec/tvec in place, and only when they are (3, 1) float64 arrays: a (3,)
    # array is silently copied and comes back unchanged.
    r = np.array(rvec, dtype=np.float64).reshape(3, 1)
    t = np.array(tvec, dtype=np.float64).reshape(3, 1)
    try:
        cv2.solvePnPRefineLM(points_h, ideal_px, k, None, r, t, (cv2.TERM_CRITERIA_COUNT, int(iterations), 0.0))
    except cv2.error:
        return None
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(t))):
        return None
    return r, t


@dataclass(frozen=True, eq=False)
class HeadPose:
    """The pose of a head in one frame.

    Attributes
    ----------
    head_to_camera : ndarray (4, 4)
        Rigid transform head frame H -> camera frame (m).
    yaw, pitch, roll : float
        Attitude (rad) relative to facing the camera (module docstring for the signs).
    reprojection_rms_px : float
        RMS distance (px, ideal pinhole pixels) between the landmarks and the projected model.
    method : PoseMethod
        EPnP, EPnP + LM, or LM from the previous pose.
    n_points : int
        Number of 2D-3D correspondences used.
    """

    head_to_camera: Mat4
    yaw: float
    pitch: float
    roll: float
    reprojection_rms_px: float
    method: PoseMethod
    n_points: int

    @property
    def rotation(self) -> Mat3:
        """(3, 3) head -> camera rotation."""
        return self.head_to_camera[:3, :3]

    @property
    def translation(self) -> NDArray[np.float64]:
        """(3,) head origin in the camera frame (m)."""
        return self.head_to_camera[:3, 3]

    @property
    def distance(self) -> float:
        """Camera centre to head origin (m)."""
        return float(np.linalg.norm(self.head_to_camera[:3, 3]))


@dataclass(frozen=True)
class PoseParams:
    """Options of `HeadPoseEstimator`.

    Attributes
    ----------
    track : bool
        Levenberg-Marquardt from the previous pose while tracking (Table 4.1's NLM); False runs
        the prior-free solution every frame.
    refine_epnp : bool
        Refine the EPnP pose by LM (EPnP + NLM) at the first frame and after a loss.
    lm_iterations : int
        LM iterations while tracking (2 converge to 1e-4 rad from a 2-degree start, 0.12 ms).
    init_lm_iterations : int
        LM iterations after EPnP.
    max_rms_fraction : float
        Largest reprojection RMS accepted, as a fraction of the outer-eye-corner distance in the
        image (model mismatch and expressions give 0.02-0.05; a landmark failure more).
    min_max_rms_px : float
        The RMS limit is never below this (px), so that small faces keep a noise margin.
    distance_range_m : (float, float)
        Believable camera-head distances (m).
    max_step_rad, max_step_m : float
        Largest change from the previous pose accepted from tracking before EPnP re-runs.
    """

    track: bool = True
    refine_epnp: bool = True
    lm_iterations: int = 2
    init_lm_iterations: int = 10
    max_rms_fraction: float = 0.12
    min_max_rms_px: float = 2.5
    distance_range_m: tuple[float, float] = (0.15, 5.0)
    max_step_rad: float = math.radians(25.0)
    max_step_m: float = 0.25

    def __post_init__(self) -> None:
        if self.lm_iterations < 1 or self.init_lm_iterations < 1:
            raise ValueError(f"PoseParams: LM iterations must be >= 1; got {self.lm_iterations}, "
                             f"{self.init_lm_iterations}")
        lo, hi = self.distance_range_m
        if not (0.0 < lo < hi):
            raise ValueError(f"PoseParams.distance_range_m must be 0 < near < far (m); got {self.distance_range_m}")
        for key in ("max_rms_fraction", "min_max_rms_px", "max_step_rad", "max_step_m"):
            if not getattr(self, key) > 0.0:
                raise ValueError(f"PoseParams.{key} must be positive; got {getattr(self, key)!r}")


class HeadPoseEstimator:
    """Stateful head pose from landmarks: EPnP to start, LM tracking after (thesis §4.4.4).

    Parameters
    ----------
    model : FaceModel
        3D points of the landmarks used (`FaceModel.mean68` by default in the pipeline).
    camera : CameraModel
        Intrinsics and distortion of the camera the landmarks come from; landmarks are undistorted
        to ideal pinhole pixels before PnP.
    params : PoseParams
        Options.

    ``estimate`` keeps the accepted pose for the next frame; ``reset`` forgets it (call it when the
    face is lost). ``last_failure`` says why the last call returned None.
    """

    def __init__(self, model: FaceModel, camera: CameraModel, *, params: PoseParams | None = None) -> None:
        if not isinstance(model, FaceModel):
            raise TypeError(f"HeadPoseEstimator: model must be a FaceModel; got {type(model).__name__}")
        if not isinstance(camera, CameraModel):
            raise TypeError(f"HeadPoseEstimator: camera must be a CameraModel; got {type(camera).__name__}")
        self.camera = camera
        self.params = params or PoseParams()
        self._k = camera.K
        self._prev: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._prev_r: Mat3 = np.eye(3)
        self.last_failure = ""
        self.set_model(model)

    @property
    def model(self) -> FaceModel:
        return self._model

    def set_model(self, model: FaceModel) -> None:
        """Use ``model`` from the next frame on (e.g. after shape adaptation); forgets the track."""
        self._model = model
        self._points = np.ascontiguousarray(model.points, dtype=np.float64)
        where = {int(d): i for i, d in enumerate(model.landmark_indices)}
        self._eyes = (where.get(36), where.get(45))
        self.reset()

    def reset(self) -> None:
        """Forget the previous pose: the next frame starts from EPnP."""
        self._prev = None

    @property
    def tracking(self) -> bool:
        return self._prev is not None

    def ideal_points(self, landmarks_px: Any) -> NDArray[np.float64]:
        """The model's landmarks (K, 2) of observed landmarks (68, 2) px, undistorted."""
        return self.camera.undistort_points(self._model.select(check_points2d("landmarks_px", landmarks_px)))

    def estimate(self, landmarks_px: Any) -> HeadPose | None:
        """Pose of the head whose 68 landmarks (68, 2) (observed pixels) are given, or None with
        ``last_failure`` set when no plausible pose is found (the track is then forgotten)."""
        return self.estimate_ideal(self.ideal_points(landmarks_px))

    def estimate_ideal(self, ideal_px: NDArray[np.float64]) -> HeadPose | None:
        """As `estimate`, from the model's landmarks (K, 2) already in ideal pinhole pixels."""
        p = self.params
        pts = np.ascontiguousarray(ideal_px, dtype=np.float64)
        if pts.shape != self._points.shape[:1] + (2,):
            raise ValueError(f"HeadPoseEstimator: expected ({self._points.shape[0]}, 2) ideal pixels for model "
                             f"{self._model.name}; got shape {pts.shape}")
        limit = self._rms_limit(pts)
        if p.track and self._prev is not None:
            guess = refine_lm(self._points, pts, self._k, *self._prev, iterations=p.lm_iterations)
            if guess is not None:
                checked = self._check(guess, pts, limit, check_step=True)
                if isinstance(checked, tuple):
                    return self._accept(guess, checked, PoseMethod.LM)
        sol = solve_epnp(self._points, pts, self._k)
        method = PoseMethod.EPNP
        if sol is not None and p.refine_epnp:
            refined = refine_lm(self._points, pts, self._k, *sol, iterations=p.init_lm_iterations)
            if refined is not None:
                sol, method = refined, PoseMethod.EPNP_LM
        if sol is None:
            return self._fail("EPnP failed")
        checked = self._check(sol, pts, limit, check_step=False)
        if isinstance(checked, str):
            return self._fail(checked)
        return self._accept(sol, checked, method)

    # ------------------------------------------------------------------ internals
    def _rms_limit(self, pts: NDArray[np.float64]) -> float:
        a, b = self._eyes
        scale = float(np.linalg.norm(pts[a] - pts[b])) if a is not None and b is not None else float(np.ptp(pts[:, 0]))
        return max(self.params.min_max_rms_px, self.params.max_rms_fraction * scale)

    def _check(self, sol: tuple[NDArray[np.float64], NDArray[np.float64]], pts: NDArray[np.float64],
               limit: float, *, check_step: bool) -> str | tuple[Mat3, NDArray[np.float64], float]:
        """(R, t, rms) of a plausible solution, else the reason it is not."""
        rvec, tvec = sol
        t = tvec.reshape(3)
        lo, hi = self.params.distance_range_m
        d = math.sqrt(float(t @ t))
        if not lo <= d <= hi or t[2] <= 0.0:
            return f"head at {d:.2f} m (z {t[2]:.2f} m), outside {lo}-{hi} m in front of the camera"
        r = cv2.Rodrigues(rvec)[0]
        rms = reprojection_rms(self._points, pts, r, t, self.camera)
        if rms > limit:
            return f"reprojection RMS {rms:.1f} px above {limit:.1f} px"
        if check_step and self._prev is not None:
            dr = rotation_angle(self._prev_r.T @ r)
            dt = float(np.linalg.norm(t - self._prev[1].reshape(3)))
            if dr > self.params.max_step_rad or dt > self.params.max_step_m:
                return f"jump of {math.degrees(dr):.0f} deg / {dt:.2f} m from the previous pose"
        return r, t.copy(), rms

    def _accept(self, sol: tuple[NDArray[np.float64], NDArray[np.float64]],
                checked: tuple[Mat3, NDArray[np.float64], float], method: PoseMethod) -> HeadPose:
        r, t, rms = checked
        self._prev = sol
        self._prev_r = r
        self.last_failure = ""
        h2c = make_transform(r, t)
        h2c.setflags(write=False)
        yaw, pitch, roll = pose_angles(h2c)
        return HeadPose(h2c, yaw, pitch, roll, rms, method, int(self._points.shape[0]))

    def _fail(self, why: str) -> None:
        self._prev = None
        self.last_failure = why
        return None
