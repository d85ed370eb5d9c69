"""The teacher's face in the drone's front camera: a pose with its covariance (thesis §4.7.2).

Thesis §4.7.2: "we make use of the face tracking and pose estimation algorithm developed previously
for estimation of the student state [...] By having the pose of the drone with respect to a
reference system attached to the face of the teacher, we use the same control loop to control the
drone [...] The visual pose is fused as before with inertial measurement in the Kalman filter".

`TeacherFaceTracker` runs the student's pipeline parts on the drone's images: `FaceTracker`
(dlib HOG detection, tracked near the last face, 68 landmarks) and `HeadPoseEstimator` (EPnP, then
Levenberg-Marquardt while tracking) against the 68-point mean face model, with the front camera's
`CameraModel`. No expression cues and no neutral baseline: the teacher's pose is all the mission
needs, and the generic model is kept (its size sets the metric scale: `FaceModel` docstring).

Each image gives a `FaceFix`: the head pose ``head_to_camera`` (head frame H of
`labdrone.perception.faces.model`: x to the subject's left, y down, z into the head, origin
between the outer eye corners; the planar-object convention of `labdrone.perception.
homography_pose`, so the estimator takes it as any landmark-relative pose) and its first-order
covariance in the convention of `homography_pose.pose_covariance` (error of the camera centre in
the head frame, m, and rotation vector applied on the left, rad), ``Sigma = s^2 (J^T J)^-1`` over
the model's landmarks, with ``s`` the larger of ``sigma_px`` and the pose's reprojection RMS (a
model that fits worse is trusted less).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import Mat4, invert_transform
from labdrone.perception.camera import CameraModel
from labdrone.perception.faces.detector import FaceBox, FaceDetector
from labdrone.perception.faces.head_pose import HeadPose, HeadPoseEstimator, PoseParams
from labdrone.perception.faces.landmarks import LandmarkPredictor
from labdrone.perception.faces.model import FaceModel
from labdrone.perception.faces.tracker import FaceSearch, FaceTracker, FaceTrackerParams
from labdrone.perception.homography_pose import pose_covariance
from labdrone.perception.template import to_gray

__all__ = ["TeacherFaceParams", "FaceFix", "TeacherFaceTracker"]


@dataclass(frozen=True)
class TeacherFaceParams:
    """Options of `TeacherFaceTracker`.

    Attributes
    ----------
    upsample : int
        Whole-image detection upsampling (1: faces from 40 px, i.e. a 0.14 m face out to ~2 m in
        the AR.Drone 2.0 front camera; 0: from 80 px, ~1.0 m).
    detect_every : int
        While tracking, the detector runs near the face every n-th frame (`FaceTrackerParams`).
    search_every : int
        While no face is tracked, the whole-image search runs on one image in this many (it costs
        tens of milliseconds at ``upsample = 1``; the others are reported as not searched).
    sigma_px : float
        Smallest landmark noise (px) of the covariance (dlib's landmarks jitter by about a pixel
        on a 70 px face).
    distance_range_m : (float, float)
        Believable camera-face distances (m).
    """

    upsample: int = 1
    detect_every: int = 3
    search_every: int = 2
    sigma_px: float = 1.0
    distance_range_m: tuple[float, float] = (0.3, 4.0)

    def __post_init__(self) -> None:
        if int(self.search_every) != self.search_every or self.search_every < 1:
            raise ValueError(f"TeacherFaceParams.search_every must be an integer >= 1; got {self.search_every!r}")
        if not self.sigma_px > 0.0:
            raise ValueError(f"TeacherFaceParams.sigma_px must be > 0 px; got {self.sigma_px!r}")


@dataclass(frozen=True, eq=False)
class FaceFix:
    """The face in one image.

    Attributes
    ----------
    found : bool
        A face was found, landmarked and posed plausibly.
    pose : HeadPose or None
        ``head_to_camera`` (4, 4), yaw/pitch/roll relative to facing the camera, reprojection RMS.
    covariance : ndarray (6, 6) or None
        Of ``camera_to_head`` (m, rad; module docstring).
    landmarks : ndarray (68, 2) or None
        Landmark pixels in the image.
    box : FaceBox or None
        The box the landmarks came from.
    search : FaceSearch
        How the face was searched for.
    elapsed_s : float
        Processing time (s of CPU wall time: a figure, never used for timing the flight).
    reason : str
        Why nothing was found ("" when found).
    """

    found: bool
    pose: HeadPose | None
    covariance: NDArray[np.float64] | None
    landmarks: NDArray[np.float64] | None
    box: FaceBox | None
    search: FaceSearch
    elapsed_s: float
    reason: str = ""

    @property
    def head_to_camera(self) -> Mat4:
        """(4, 4) head frame -> camera frame (m); only when ``found``."""
        if self.pose is None:
            raise ValueError("FaceFix.head_to_camera: no face in this image")
        return self.pose.head_to_camera

    @property
    def camera_to_head(self) -> Mat4:
        """(4, 4) camera frame -> head frame (m): the landmark-relative camera pose."""
        return invert_transform(self.head_to_camera)

    @property
    def distance(self) -> float:
        """Camera centre to the head origin (m); nan without a face."""
        return math.nan if self.pose is None else self.pose.distance


class TeacherFaceTracker:
    """Detects, tracks and poses one face in a drone camera's images (module docstring).

    Parameters
    ----------
    camera : CameraModel
        The camera the images come from (intrinsics, and distortion when the images carry it).
    model : FaceModel, optional
        3D face model (default: the 68-landmark mean model, `FaceModel.mean68`, generic shape).
    params : TeacherFaceParams, optional
    detector, predictor : optional
        Shared dlib detector / landmark predictor (the predictor takes a second to load).
    """

    def __init__(self, camera: CameraModel, *, model: FaceModel | None = None,
                 params: TeacherFaceParams | None = None, detector: FaceDetector | None = None,
                 predictor: LandmarkPredictor | None = None) -> None:
        if not isinstance(camera, CameraModel):
            raise TypeError(f"TeacherFaceTracker: camera must be a CameraModel; got {type(camera).__name__}")
        self.camera = camera
        self.params = params or TeacherFaceParams()
        p = self.params
        self.model = (model if model is not None else FaceModel.mean68()).generic()
        detector = detector if detector is not None else FaceDetector(upsample=p.upsample)
        self.tracker = FaceTracker(detector, predictor, params=FaceTrackerParams(detect_every=p.detect_every))
        self.pose_estimator = HeadPoseEstimator(self.model, camera,
                                                params=PoseParams(distance_range_m=p.distance_range_m))
        self._since_search = 0

    @property
    def tracking(self) -> bool:
        return self.tracker.tracking

    def reset(self) -> None:
        """Forget the face: the next image is searched whole."""
        self.tracker.reset()
        self.pose_estimator.reset()
        self._since_search = 0

    def process(self, image: Any) -> FaceFix:
        """The `FaceFix` of one uint8 grayscale or BGR image of the camera's size.

        An image of the wrong type or size gives ``found=False`` with the reason (in flight a bad
        frame is a missing measurement, not an exception).
        """
        t0 = time.perf_counter()
        try:
            gray = to_gray(image, name="front camera image")
        except ValueError as exc:
            return self._nothing(t0, str(exc), FaceSearch.NONE)
        if gray.shape != (self.camera.height, self.camera.width):
            return self._nothing(t0, f"image is {gray.shape[1]}x{gray.shape[0]}; the camera model "
                                     f"{self.camera.name} is {self.camera.width}x{self.camera.height}",
                                 FaceSearch.NONE)
        if not self.tracker.tracking:
            skip = self._since_search % self.params.search_every != 0
            self._since_search += 1
            if skip:
                return self._nothing(t0, f"not searched (one image in {self.params.search_every})",
                                     FaceSearch.NONE)
        else:
            self._since_search = 0
        obs = self.tracker.process(gray)
        if not obs.found or obs.landmarks is None:
            self.pose_estimator.reset()
            return self._nothing(t0, obs.reason or "no face", obs.search)
        pose = self.pose_estimator.estimate(obs.landmarks)
        if pose is None:
            self.tracker.request_detection()  # the landmarks may be on something else
            return FaceFix(False, None, None, obs.landmarks, obs.box, obs.search, time.perf_counter() - t0,
                           f"no plausible pose: {self.pose_estimator.last_failure}")
        sigma = max(self.params.sigma_px, pose.reprojection_rms_px)
        cov = pose_covariance(pose.head_to_camera, None, self.camera, corner_sigma_px=sigma,  # type: ignore[arg-type]
                              points_object=self.model.points)
        return FaceFix(True, pose, cov, obs.landmarks, obs.box, obs.search, time.perf_counter() - t0)

    def _nothing(self, t0: float, reason: str, search: FaceSearch) -> FaceFix:
        return FaceFix(False, None, None, None, None, search, time.perf_counter() - t0, reason)
