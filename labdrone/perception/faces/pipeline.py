"""The student's face, frame by frame: detection, tracking, landmarks, head pose, facial cues
(thesis §4.4, Fig. 4.9; the evidence of §4.6.2).

`FacePipeline` owns one `FaceTracker` (detection near the last face, 68 landmarks), one
`HeadPoseEstimator` (EPnP to start, LM tracking), a `HeadMotion` and two `HysteresisEvent`s (AU4,
smile). The caller (the affect service of the executive) hands it each webcam frame with its
capture time, ``process(image, t)``, and reads the `FaceCues`. It never reads a clock.

Neutral baseline. The first ``baseline_s`` seconds with a face (configurable; ``recapture_baseline``
starts again, e.g. for a new student) are taken as neutral: at their end the 3D model is adapted to
the person (eq. 4.3, `adapt_shape`, on up to ``adapt_frames`` of them, taken as facing the camera),
the poses of the window are recomputed with the adapted model, and the baseline measures and their
noise are computed. Until then ``baseline_ready`` is False and the AU4 and smile cues are off with
nan scores; pose and head speed are given from the first frame. From the frame after, yaw and pitch
are those of the adapted model, relative to the neutral head (they may step there by the neutral
head's apparent attitude, e.g. 18 degrees of pitch for the astronaut), and the head speed restarts.
AU4 and the smile are scored only while the head is within ``CueParams.max_yaw_deg`` of facing
the camera (dlib's landmarks on a turned face read a smile that is not there).

Tracking runs the detector near the face every third frame by default (``detect_every=3``; the
thesis ran it every frame), which keeps the median frame under 5 ms of CPU here: dlib's landmarks
alone cost 2-3 ms on this machine.

In flight ``process`` does not raise on the frame's data: an image of the wrong type or size gives
``face_found=False`` with ``reason`` naming the fault. It raises ValueError for a time that is not
finite or goes backwards (a clock error of the caller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labdrone.perception.camera import CameraModel, check_points2d
from labdrone.perception.faces.cues import (
    HeadMotion,
    HysteresisEvent,
    NeutralBaseline,
    au4_change,
    expression_measures,
    frontalise,
    neutral_baseline,
    smile_change,
)
from labdrone.perception.faces.detector import FaceDetector
from labdrone.perception.faces.head_pose import HeadPose, HeadPoseEstimator, PoseParams
from labdrone.perception.faces.landmarks import LandmarkPredictor
from labdrone.perception.faces.model import N_LANDMARKS, FaceModel
from labdrone.perception.faces.shape_fit import ShapeFit, adapt_shape
from labdrone.perception.faces.tracker import FaceSearch, FaceTracker, FaceTrackerParams
from labdrone.perception.template import to_gray

__all__ = ["CueParams", "FacePipelineParams", "FaceCues", "FacePipeline"]


@dataclass(frozen=True)
class CueParams:
    """Thresholds of the AU4 and smile events (scores in inter-ocular distances).

    Attributes
    ----------
    au4_on_min, smile_on_min : float
        Smallest onset thresholds (0.025 IOD is 2.3 mm of brow lowering on a 91 mm face; a clear
        AU4 lowers the brows 3-5 mm, a smile widens the mouth by 5-10 mm).
    k_sigma : float
        The onset threshold is at least this many baseline spreads of the averaged score.
    off_fraction : float
        Offset threshold as a fraction of the onset threshold (hysteresis).
    min_duration_s : float
        The averaged score must stay beyond a threshold this long to switch the event.
    window_s : float
        Trailing average of the scores (s).
    speed_window_s : float
        Window of the head speed regression (s); a speed needs poses spanning 60 % of it (nan
        before). The slope noise falls as the window to the -3/2: on a still real face (integer
        landmarks at 0.9 m) 0.3 s gives up to 0.11 rad/s of jitter, 0.5 s up to 0.04 rad/s.
    max_yaw_deg : float
        AU4 and smile are scored only while the head's |yaw| is at most this (degrees; beyond,
        the frame gives no score, as without a face). The frontalisation is exact for the model's
        points, but dlib's landmarks on a turned face are not: on the synthetic student held at
        +20 to +30 degrees of yaw they read a smile of 0.03-0.13 inter-ocular distances (the onset
        threshold is 0.04) where its true landmarks read -0.01; within 10 degrees, at most 0.014.
        15 degrees is also the head yaw of a student still looking at the screen (`AffectConfig`'s
        psi_min_deg), where the smile and the lowered brow are the evidence of §4.6.2.
    """

    au4_on_min: float = 0.025
    smile_on_min: float = 0.04
    k_sigma: float = 4.0
    off_fraction: float = 0.5
    min_duration_s: float = 0.15
    window_s: float = 0.2
    speed_window_s: float = 0.5
    max_yaw_deg: float = 15.0

    def __post_init__(self) -> None:
        for key in ("au4_on_min", "smile_on_min", "k_sigma", "window_s", "speed_window_s", "max_yaw_deg"):
            if not getattr(self, key) > 0.0:
                raise ValueError(f"CueParams.{key} must be positive; got {getattr(self, key)!r}")
        if not 0.0 < self.off_fraction < 1.0:
            raise ValueError(f"CueParams.off_fraction must be in (0, 1); got {self.off_fraction!r}")
        if not self.min_duration_s >= 0.0:
            raise ValueError(f"CueParams.min_duration_s must be >= 0 s; got {self.min_duration_s!r}")


@dataclass(frozen=True)
class FacePipelineParams:
    """Options of `FacePipeline`.

    Attributes
    ----------
    baseline_s : float
        Duration (s) of the neutral baseline, counted over frames with a face.
    baseline_min_frames : int
        The baseline also needs this many frames with a pose.
    adapt_shape : bool
        Adapt the 3D model to the person at the end of the baseline (eq. 4.3).
    adapt_frames : int
        Frames of the baseline used for the adaptation (evenly spread).
    tracker, pose, cues : FaceTrackerParams, PoseParams, CueParams
        Options of the parts.
    """

    baseline_s: float = 3.0
    baseline_min_frames: int = 15
    adapt_shape: bool = True
    adapt_frames: int = 10
    tracker: FaceTrackerParams = field(default_factory=lambda: FaceTrackerParams(detect_every=3))
    pose: PoseParams = field(default_factory=PoseParams)
    cues: CueParams = field(default_factory=CueParams)

    def __post_init__(self) -> None:
        if not self.baseline_s > 0.0:
            raise ValueError(f"FacePipelineParams.baseline_s must be positive (s); got {self.baseline_s!r}")
        if self.baseline_min_frames < 2 or self.adapt_frames < 1:
            raise ValueError("FacePipelineParams: baseline_min_frames must be >= 2 and adapt_frames >= 1; got "
                             f"{self.baseline_min_frames!r}, {self.adapt_frames!r}")


@dataclass(frozen=True, eq=False)
class FaceCues:
    """What one webcam frame says about the student (the evidence of thesis §4.6.2).

    Attributes
    ----------
    t : float
        Capture time of the frame (s, the caller's clock).
    face_found : bool
        A face was found and landmarked.
    pose : HeadPose or None
        Head pose (None without a face or without a plausible pose).
    au4, smile : bool
        Brow lowering and smile events (False until the baseline is ready).
    au4_score, smile_score : float
        Window-averaged change from the neutral baseline (inter-ocular distances; nan when unknown).
    translation_speed : float
        Head speed (m/s) over the last ``speed_window_s`` (nan when unknown).
    rotation_speed : float
        Head angular speed (rad/s) over the same window (nan when unknown).
    landmarks : ndarray (68, 2) or None
        Landmark pixels in the image.
    faces_seen : int
        Faces the detector found in the region searched this frame.
    search : FaceSearch
        How the face was searched.
    baseline_ready : bool
        The neutral baseline has been captured (AU4 and smile are scored).
    reason : str
        What is missing and why (no face, implausible pose, bad image, baseline capture), or "".
    """

    t: float
    face_found: bool
    pose: HeadPose | None
    au4: bool
    au4_score: float
    smile: bool
    smile_score: float
    translation_speed: float
    rotation_speed: float
    landmarks: NDArray[np.float64] | None
    faces_seen: int
    search: FaceSearch
    baseline_ready: bool
    reason: str = ""


class FacePipeline:
    """Face detection, tracking, landmarks, head pose and cues for one webcam (thesis §4.4).

    Parameters
    ----------
    camera : CameraModel
        The webcam (intrinsics and distortion); frames must be its size.
    model : FaceModel, optional
        3D face model (default `FaceModel.mean68`: the 3D mean of the very landmarks dlib predicts).
    params : FacePipelineParams, optional
        Options.
    detector, predictor : optional
        Shared `FaceDetector` / `LandmarkPredictor` (the predictor takes a second to load).
    """

    def __init__(self, camera: CameraModel, *, model: FaceModel | None = None,
                 params: FacePipelineParams | None = None, detector: FaceDetector | None = None,
                 predictor: LandmarkPredictor | None = None) -> None:
        if not isinstance(camera, CameraModel):
            raise TypeError(f"FacePipeline: camera must be a CameraModel; got {type(camera).__name__}")
        self.camera = camera
        self.params = params or FacePipelineParams()
        self._generic = (model if model is not None else FaceModel.mean68()).generic()
        self.tracker = FaceTracker(detector, predictor, params=self.params.tracker)
        self.estimator = HeadPoseEstimator(self._generic, camera, params=self.params.pose)
        c = self.params.cues
        self.motion = HeadMotion(window_s=c.speed_window_s, min_span_s=0.6 * c.speed_window_s)
        self._au4: HysteresisEvent | None = None
        self._smile: HysteresisEvent | None = None
        self._t_prev = -math.inf
        self.baseline: NeutralBaseline | None = None
        self.shape_fit: ShapeFit | None = None
        self._neutral: list[tuple[float, NDArray[np.float64]]] = []

    # ------------------------------------------------------------------ baseline
    @property
    def baseline_ready(self) -> bool:
        return self.baseline is not None

    @property
    def model(self) -> FaceModel:
        """The 3D model in use (adapted once the baseline is ready and ``adapt_shape`` is on)."""
        return self.estimator.model

    def recapture_baseline(self) -> None:
        """Forget the baseline and the adapted shape; the next frames with a face are the new
        neutral segment."""
        self.baseline = None
        self.shape_fit = None
        self._neutral = []
        self._au4 = self._smile = None
        self.estimator.set_model(self._generic)
        self.motion.reset()

    def reset(self) -> None:
        """Forget the face (tracking, pose, speed) but keep the baseline."""
        self.tracker.reset()
        self.estimator.reset()
        self.motion.reset()
        for ev in (self._au4, self._smile):
            if ev is not None:
                ev.reset()

    # ------------------------------------------------------------------ per frame
    def process(self, image: Any, t: float) -> FaceCues:
        """The `FaceCues` of a uint8 grayscale or BGR frame captured at ``t`` (s)."""
        t = self._check_time(t)
        try:
            gray = to_gray(image, name="webcam frame")
        except ValueError as exc:
            return self._nothing(t, str(exc))
        if gray.shape != (self.camera.height, self.camera.width):
            return self._nothing(t, f"webcam frame is {gray.shape[1]}x{gray.shape[0]}; the camera model "
                                    f"{self.camera.name} is {self.camera.width}x{self.camera.height}")
        obs = self.tracker.process(gray)
        if not obs.found or obs.landmarks is None:
            self.estimator.reset()
            return self._nothing(t, obs.reason, search=obs.search)
        return self._cues(t, obs.landmarks, obs.faces_seen, obs.search)

    def process_landmarks(self, landmarks_px: Any, t: float) -> FaceCues:
        """The `FaceCues` of 68 landmarks (68, 2) (observed pixels of this camera) found by other
        means (another landmark detector, a test); ``None`` means no face in this frame."""
        t = self._check_time(t)
        if landmarks_px is None:
            self.estimator.reset()
            return self._nothing(t, "no face (no landmarks given)")
        lm = check_points2d("landmarks_px", landmarks_px).copy()
        if lm.shape != (N_LANDMARKS, 2):
            raise ValueError(f"FacePipeline.process_landmarks: landmarks_px must be (68, 2) px; got shape {lm.shape}")
        lm.setflags(write=False)
        return self._cues(t, lm, 1, FaceSearch.NONE)

    # ------------------------------------------------------------------ internals
    def _check_time(self, t: float) -> float:
        t = float(t)
        if not math.isfinite(t) or t < self._t_prev:
            raise ValueError(f"FacePipeline: t must be finite and not decrease; got {t!r} after {self._t_prev!r}")
        self._t_prev = t
        return t

    def _cues(self, t: float, landmarks: NDArray[np.float64], faces_seen: int, search: FaceSearch) -> FaceCues:
        ideal = self.camera.undistort_points(landmarks)
        pose = self.estimator.estimate_ideal(ideal[self.estimator.model.landmark_indices])
        reasons = []
        if pose is None:
            self.tracker.request_detection()  # the landmarks may be on something else than the face
            reasons.append(f"no plausible pose: {self.estimator.last_failure}")
        v_t, v_r = self.motion.update(t, pose)
        measures = None
        max_yaw = math.radians(self.params.cues.max_yaw_deg)
        if pose is not None and self.baseline is not None and abs(pose.yaw) > max_yaw:
            reasons.append(f"no cues: head yaw {math.degrees(pose.yaw):+.0f} deg beyond "
                           f"+-{self.params.cues.max_yaw_deg:g} deg")
        elif pose is not None:
            try:
                measures = expression_measures(frontalise(ideal, pose, self.camera))
            except ValueError as exc:
                reasons.append(f"no cues: {exc}")
        au4 = smile = False
        au4_s = smile_s = math.nan
        if self.baseline is None and pose is not None:
            self._neutral.append((t, landmarks))
            if self._baseline_complete():
                # this frame's pose and measures came from the generic model: scoring starts next frame
                self._finish_baseline()
        elif self.baseline is not None and self._au4 is not None and self._smile is not None:
            n = self.baseline.measures
            au4 = self._au4.update(t, None if measures is None else au4_change(measures, n))
            smile = self._smile.update(t, None if measures is None else smile_change(measures, n))
            au4_s, smile_s = self._au4.score, self._smile.score
        if self.baseline is None:
            reasons.append(f"capturing the neutral baseline ({len(self._neutral)} frames)")
        return FaceCues(t, True, pose, au4, au4_s, smile, smile_s, v_t, v_r, landmarks, faces_seen,
                        search, self.baseline is not None, "; ".join(reasons))

    def _nothing(self, t: float, reason: str, *, search: FaceSearch = FaceSearch.NONE) -> FaceCues:
        self.motion.update(t, None)
        for ev in (self._au4, self._smile):
            if ev is not None:
                ev.update(t, None)  # a short gap keeps the event's state, a long one resets it
        # no face, no evidence: both cues read off in this frame
        return FaceCues(t, False, None, False, math.nan, False, math.nan, math.nan, math.nan, None, 0, search,
                        self.baseline is not None, reason)

    def _baseline_complete(self) -> bool:
        span = self._neutral[-1][0] - self._neutral[0][0]
        return span >= self.params.baseline_s and len(self._neutral) >= self.params.baseline_min_frames

    def _finish_baseline(self) -> None:
        p = self.params
        times = np.array([s[0] for s in self._neutral])
        landmarks = np.stack([s[1] for s in self._neutral])
        if p.adapt_shape:
            pick = np.unique(np.linspace(0, len(landmarks) - 1, min(p.adapt_frames, len(landmarks))).round().astype(int))
            try:
                self.shape_fit = adapt_shape(self._generic, landmarks[pick], self.camera)
                self.estimator.set_model(self.shape_fit.model)
            except ValueError:
                self.shape_fit = None
        # the window's measures again, with the model now in use and poses without a track
        est = HeadPoseEstimator(self.estimator.model, self.camera, params=PoseParams(track=False))
        kept_t, measures = [], []
        for ti, lm in zip(times, landmarks):
            ideal = self.camera.undistort_points(lm)
            pose = est.estimate_ideal(ideal[est.model.landmark_indices])
            if pose is None:
                continue
            try:
                measures.append(expression_measures(frontalise(ideal, pose, self.camera)))
            except ValueError:
                continue
            kept_t.append(ti)
        self._neutral = []
        if len(measures) < 2:
            return  # capture again
        c = p.cues
        self.baseline = neutral_baseline(kept_t, measures, window_s=c.window_s)
        on_au4 = max(c.au4_on_min, c.k_sigma * self.baseline.au4_sigma)
        on_smile = max(c.smile_on_min, c.k_sigma * self.baseline.smile_sigma)
        self._au4 = HysteresisEvent(on=on_au4, off=c.off_fraction * on_au4, min_duration_s=c.min_duration_s,
                                    window_s=c.window_s)
        self._smile = HysteresisEvent(on=on_smile, off=c.off_fraction * on_smile, min_duration_s=c.min_duration_s,
                                      window_s=c.window_s)
        self.motion.reset()  # the pose changed model: no speed across the switch
