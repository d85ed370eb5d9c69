"""The homography estimation loop of thesis Fig. 3.9: detect, track by ECC, recover, declare loss.

Per frame (`PlanarTracker.process`):

- while tracking: ECC from the previous homography (or the caller's prediction of it, from the
  drone's motion); the frame is *tracked* when ECC converges with enough correlation, the
  homography is a plausible rigid view, and the pose moved less than D = 30 cm and beta = 15 deg
  from the previous (or predicted) pose;
- when ECC does not converge or gives an implausible view, recovery runs in the same frame: SIFT
  (ratio 0.8, RANSAC, at least N = 8 inliers) first when the object is near, template matching on
  the image pyramid (correlation above alpha = 0.8) first when it is far or its distance is
  unknown, the other method second; a candidate is accepted after ECC refinement, with a
  verification correlation and the plausibility checks (a false match rarely survives both);
- the frame is *detected* when recovery succeeds, *lost* when it does not.

The jump test (D, beta) applies to every pose that follows a found frame, tracked or recovered:
two consecutive estimates that far apart mean one of them is wrong, and which one cannot be told
from this frame. Following Fig. 3.9, the frame is then *lost* (reason ``"ecc: jump 0.42 m / 3°"``
or ``"template: jump ..."``), the track is dropped, and the next frame runs a fresh detection,
whose pose is accepted without a prior. A consumer (the estimator) thus sees LOST then DETECTED
around every discontinuity, never a silent jump.

In flight `process` does not raise on the frame's data: an image of the wrong size, type or empty,
a non-finite or singular predicted homography, a numerical failure inside OpenCV are faults of
this frame, reported as a LOST result (or, for a bad prediction, by tracking from the previous
homography instead) with ``fault`` naming it, and counted (`PlanarTracker.counts`). Only the
construction of the tracker raises (programming or configuration errors).

Homographies map template pixels to *ideal* (undistorted) pixels of the camera's K. When the camera
has distortion the tracker undistorts each image first (remap tables computed once); for a camera
without distortion ideal pixels are the image's pixels.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.camera import CameraModel
from labdrone.perception.detection import TemplateDetector, usable_distance
from labdrone.perception.ecc import EccAligner
from labdrone.perception.homography_pose import (
    ObjectPose,
    check_homography,
    pose_difference,
    pose_from_homography,
    predict_homography,
    project_object_corners,
)
from labdrone.perception.plausibility import check_homography_geometry, check_pose_geometry
from labdrone.perception.sift_matching import SiftMatcher
from labdrone.perception.tracker_params import SIMULATOR_CORNER_SIGMA_PX, TrackerParams
from labdrone.perception.template import Template, to_gray

__all__ = ["TrackStatus", "TrackMethod", "TrackResult", "TrackerParams", "PlanarTracker", "SIMULATOR_CORNER_SIGMA_PX"]


class TrackStatus(Enum):
    """What the frame gave."""

    DETECTED = "detected"  # found without a prior (first detection or recovery after a loss)
    TRACKED = "tracked"  # followed from the previous frame by ECC
    LOST = "lost"  # not found in this frame


class TrackMethod(Enum):
    """Which method produced the homography (all are refined by ECC before use)."""

    TEMPLATE = "template"
    ECC = "ecc"
    SIFT = "sift"
    NONE = "none"


@dataclass(frozen=True, eq=False)
class TrackResult:
    """One frame's answer.

    Attributes
    ----------
    status : TrackStatus
    method : TrackMethod
    score : float
        The method's own criterion: template: normalised correlation of the best match (thesis
        alpha test); ecc: the ECC correlation; sift: the number of RANSAC inliers (thesis N test).
        0 when lost.
    correlation : float
        Verification correlation of the final (ECC-refined) homography: template vs. the image
        warped back (`EccAligner.correlation`), 0 when lost.
    homography : ndarray (3, 3) or None
        Template pixels to ideal image pixels (module docstring), as observed (a rolling shutter's
        shear included); None when lost.
    pose : ObjectPose or None
        Camera pose relative to the object with its (6, 6) covariance, at the frame's capture
        instant (the rolling-shutter shear removed when the camera rate was given); None when lost.
    corners_px : ndarray (4, 2) or None
        The object's outer corners in the *observed* (distorted) image (px), for display.
    elapsed_s : float
        Processing time of this frame (s), measured with the tracker's timer.
    reason : str
        Why the frame was lost, or which failure preceded a recovery; empty when tracked. A pose
        jump reads ``"<method>: jump 0.42 m / 3°"``.
    fault : str
        The data fault met in this frame (bad image, unusable prediction, numerical failure),
        empty when none (module docstring).
    jumped : bool
        The frame is LOST because its pose failed the jump test (D, beta of Fig. 3.9) against
        the previous (or predicted) one; the next frame runs a fresh detection.
    """

    status: TrackStatus
    method: TrackMethod
    score: float
    correlation: float
    homography: NDArray[np.float64] | None = field(repr=False)
    pose: ObjectPose | None = field(repr=False)
    corners_px: NDArray[np.float64] | None = field(repr=False)
    elapsed_s: float
    reason: str = ""
    fault: str = ""
    jumped: bool = False

    @property
    def found(self) -> bool:
        return self.status is not TrackStatus.LOST

    @property
    def object_to_camera(self) -> NDArray[np.float64] | None:
        return None if self.pose is None else self.pose.object_to_camera

    @property
    def camera_to_object(self) -> NDArray[np.float64] | None:
        return None if self.pose is None else self.pose.camera_to_object

    @property
    def covariance(self) -> NDArray[np.float64] | None:
        """(6, 6) pose covariance (``homography_pose`` convention), None when lost."""
        return None if self.pose is None else self.pose.covariance

    @property
    def distance(self) -> float | None:
        return None if self.pose is None else self.pose.distance


class PlanarTracker:
    """Detects and tracks one planar object in one camera's images (thesis Fig. 3.9).

    Parameters
    ----------
    template : Template
        The object (instrument front panel, landing pad).
    camera : CameraModel
        The camera that sees it; images must be ``camera.width x camera.height``.
    params : TrackerParams
        Thresholds.
    undistort : bool, optional
        Remap images to the ideal pinhole before processing; default: when the camera has
        distortion.
    use_sift : bool
        Allow SIFT recovery (off for textures too poor for keypoints).
    timer : callable
        Monotonic seconds, used only to report ``elapsed_s`` (default ``time.perf_counter``).
    """

    def __init__(
        self,
        template: Template,
        camera: CameraModel,
        *,
        params: TrackerParams | None = None,
        undistort: bool | None = None,
        use_sift: bool = True,
        timer: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.template = template
        self.camera = camera
        self.params = params or TrackerParams()
        p = self.params
        self.undistort = camera.has_distortion if undistort is None else bool(undistort)
        # Everything downstream works in ideal pixels: the pinhole model of the same K.
        self.model = camera.without_distortion() if self.undistort else camera
        self._maps = camera.undistortion_maps() if self.undistort else None
        self.detector = TemplateDetector(template, self.model, max_distance_m=p.max_distance_m,
                                         threshold=p.template_threshold)
        self.ecc = EccAligner(template, max_template_width_px=p.ecc_max_template_width_px)
        self.sift = (
            SiftMatcher(template, ratio=p.sift_ratio, min_inliers=p.sift_min_inliers) if use_sift else None
        )
        self._timer = timer
        self._h: NDArray[np.float64] | None = None
        self._pose: ObjectPose | None = None
        self._last_distance: float | None = None
        self._pending_fault = ""
        self._counts = dict.fromkeys(
            ("frames", "tracked", "detected", "lost", "jumps", "bad_image", "bad_prediction", "bad_rate", "numerical"), 0)

    # ------------------------------------------------------------------ state
    @property
    def tracking(self) -> bool:
        """True while the tracker holds a homography to start ECC from: the last found frame (a
        frame rejected for bad data keeps it; a loss or a jump drops it)."""
        return self._h is not None

    @property
    def last_homography(self) -> NDArray[np.float64] | None:
        return None if self._h is None else self._h.copy()

    @property
    def counts(self) -> dict[str, int]:
        """Frames and outcomes since construction (a copy): ``frames``, ``tracked``, ``detected``,
        ``lost``, ``jumps`` (lost by the jump test), and the data faults ``bad_image``,
        ``bad_prediction``, ``bad_rate``, ``numerical`` (module docstring)."""
        return dict(self._counts)

    def predict_homography(self, previous_camera_to_camera: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The homography to pass as ``predicted_homography`` after the camera moved by
        ``previous_camera_to_camera`` (4x4, previous camera frame -> current one) since the last
        found frame; None when the object is not being tracked, or when the motion is not a finite
        rigid transform (a fault: counted as ``bad_prediction`` and named in the next result's
        ``fault``; the next frame then tracks from the previous homography)."""
        if self._pose is None:
            return None
        try:
            h = predict_homography(self._pose.object_to_camera, previous_camera_to_camera, self.model, self.template)
            return check_homography("predicted homography", h)
        except (ValueError, np.linalg.LinAlgError) as exc:
            self._counts["bad_prediction"] += 1
            self._pending_fault = f"prediction: {exc}"
            return None

    def reset(self) -> None:
        """Forget the object (next frame runs a full detection)."""
        self._h = None
        self._pose = None
        self._last_distance = None

    # ------------------------------------------------------------------ helpers
    def _prepare(self, image: object) -> tuple[NDArray[np.uint8] | None, str]:
        """(ideal-pixel grayscale image, "") or (None, what is wrong with the frame)."""
        try:
            gray = to_gray(image, name="image")
        except (ValueError, TypeError) as exc:
            return None, str(exc)
        if gray.shape != (self.camera.height, self.camera.width):
            return None, (
                f"image is {gray.shape[1]}x{gray.shape[0]}, expected {self.camera.width}x{self.camera.height} "
                f"for camera {self.camera.name!r}"
            )
        if self._maps is not None:
            gray = cv2.remap(gray, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        return gray, ""

    def _jump(self, pose: ObjectPose, ref_pose: ObjectPose | None) -> str:
        """The jump test of Fig. 3.9: "" when ``pose`` is within D and beta of ``ref_pose`` (or
        there is no reference), else ``"jump 0.42 m / 3°"``.

        D is measured on the object's position in the camera frame (``object_to_camera``), which
        the homography fixes well at any range (its direction to a fraction of a pixel, its depth
        from the apparent size), not on the camera's position in the object frame: that one is
        the object position turned by the plane's orientation (-R^T t), so a tilt error of a few
        degrees at 5 m moves it by half a metre, and far detections would fail the test on tilt
        noise alone (docs/thesis.md, Fig. 3.9). beta, the rotation angle, is the same in both
        frames."""
        if ref_pose is None:
            return ""
        dt, da = pose_difference(pose.object_to_camera, ref_pose.object_to_camera)
        if dt > self.params.jump_distance_m or da > math.radians(self.params.jump_angle_deg):
            return f"jump {dt:.2f} m / {math.degrees(da):.0f}°"
        return ""

    def _verify(self, gray: NDArray[np.uint8], h_init: NDArray[np.float64], min_corr: float, *,
                shutter: tuple[NDArray[np.float64] | None, float], robust: bool = False
                ) -> tuple[NDArray[np.float64] | None, ObjectPose | None, float, float, str]:
        """ECC-refine, check correlation and plausibility, compute the pose:
        (h, pose, ECC rho, verification correlation, reason). ``robust`` (tracking): occluded
        pixels are left out of the fit and of the correlation, and at least
        ``min_inlier_fraction`` of the template must remain."""
        res = self.ecc.align(gray, h_init, robust=robust)
        if not res.converged:
            return None, None, 0.0, 0.0, res.reason
        # Only when ECC had to reject occluded pixels (its robust refit ran) are they left out of
        # the verification too, and enough of the template must remain.
        occluded = robust and res.inlier_fraction < 1.0
        corr, used = self.ecc.correlation(gray, res.homography, robust=occluded)
        if corr < min_corr:
            return None, None, res.correlation, corr, f"correlation {corr:.2f} < {min_corr:.2f}"
        if occluded and used < self.params.min_inlier_fraction:
            return None, None, res.correlation, corr, (
                f"only {100 * used:.0f} % of the template matches (< {100 * self.params.min_inlier_fraction:.0f} %)"
            )
        why = check_homography_geometry(res.homography, self.template, self.model, self.params.limits)
        if why:
            return None, None, res.correlation, corr, why
        pose = self._pose_of(res.homography, corr, used, shutter)
        why = check_pose_geometry(pose, self.params.limits)
        if why:
            return None, None, res.correlation, corr, why
        return res.homography, pose, res.correlation, corr, ""

    def _shutter(self, rate: object) -> tuple[tuple[NDArray[np.float64] | None, float], str]:
        """((rolling-shutter map to undo or None, rate uncertainty (rad/s)), fault)."""
        p = self.params
        if rate is None:
            return (None, p.rate_std_rad_s), ""
        try:
            a = self.model.rolling_shutter_map(rate, p.rolling_shutter_s)
        except (ValueError, TypeError) as exc:
            self._counts["bad_rate"] += 1
            return (None, p.rate_std_rad_s), f"rate ignored: {exc}"
        return (a if p.rolling_shutter_s > 0.0 else None, p.rate_error_std_rad_s), ""

    def _pose_of(self, h: NDArray[np.float64], corr: float, used: float,
                 shutter: tuple[NDArray[np.float64] | None, float]) -> ObjectPose:
        """The pose of a verified homography: rolling shutter removed when the rate is known, corner
        noise from `corner_sigma_px` scaled by the fit's residual (verification correlation
        ``corr``) and the matched share ``used``, plus the rolling-shutter term (`TrackerParams`)."""
        p = self.params
        a, rate_std = shutter
        # residual share of the fit relative to a clean view (`TrackerParams.clean_correlation`)
        residual = max(1.0 - corr**2, 1.0 - p.clean_correlation**2) / (1.0 - p.clean_correlation**2)
        sigma2 = p.corner_sigma_px**2 * residual / max(used, 0.25)
        if p.rolling_shutter_s > 0.0:
            corners = project_object_corners(h, self.template)
            rms_rows = math.sqrt(float(np.mean((corners[:, 1] - 0.5 * self.model.height) ** 2)))
            f = 0.5 * (self.model.fx + self.model.fy)
            sigma2 += (f * rate_std * p.rolling_shutter_s * rms_rows / self.model.height) ** 2
        h_pose = h if a is None else np.linalg.solve(a, h)  # observed = A ideal  =>  ideal = A^-1 observed
        return pose_from_homography(h_pose, self.template, self.model, corner_sigma_px=math.sqrt(sigma2))

    def _result(self, status: TrackStatus, method: TrackMethod, score: float, corr: float,
                h: NDArray[np.float64] | None, pose: ObjectPose | None, t0: float, reason: str, *,
                fault: str = "", jumped: bool = False, keep_track: bool = False) -> TrackResult:
        """The frame's result; updates the track (kept as it was with ``keep_track``: a frame
        rejected for bad data) and the counts."""
        self._counts[status.value] += 1
        self._counts["jumps"] += int(jumped)
        if self._pending_fault:
            fault = "; ".join(f for f in (self._pending_fault, fault) if f)
            self._pending_fault = ""
        if keep_track:
            corners = None
        elif h is not None and pose is not None:
            self._h, self._pose, self._last_distance = h, pose, pose.distance
            corners = project_object_corners(h, self.template)
            if self.undistort:
                corners = self.camera.distort_points(corners)
        else:
            self._h = None
            self._pose = None
            corners = None
        return TrackResult(status, method, float(score), float(corr), h, pose, corners, self._timer() - t0, reason,
                           fault, jumped)

    def _try_template(self, gray, predicted_distance, shutter):
        """(h, pose, score, correlation, reason) of the best verified template candidate."""
        cands = self.detector.detect_candidates(gray, predicted_distance=predicted_distance)
        best_score = cands[0].score if cands else -1.0
        reasons = []
        for det in cands[: self.params.max_candidates]:
            if not det.detected:
                break
            h, pose, _, corr, why = self._verify(gray, det.homography, self.params.min_detect_correlation, shutter=shutter)
            if h is not None:
                return h, pose, det.score, corr, ""
            reasons.append(why)
        if best_score < self.params.template_threshold:
            return None, None, 0.0, 0.0, (
                f"template: best correlation {best_score:.2f} < {self.params.template_threshold:.2f}"
            )
        return None, None, 0.0, 0.0, "template: no candidate verified (" + "; ".join(reasons) + ")"

    def _try_sift(self, gray, shutter):
        # never below 320 px wide: a 320x240 bottom camera is searched at full resolution
        scale = min(1.0, max(self.params.sift_image_scale, 320.0 / gray.shape[1]))
        m = self.sift.match(gray, image_scale=scale)
        if not m.found:
            if m.inliers >= self.params.sift_min_inliers:
                return None, None, 0.0, 0.0, f"sift: {m.inliers} inliers, but bunched or a degenerate homography"
            return None, None, 0.0, 0.0, f"sift: {m.inliers} inliers < {self.params.sift_min_inliers}"
        # Many well-spread inliers are evidence on their own: then the tracking correlation suffices
        # (a partly occluded object is recovered), otherwise the strict detection one applies.
        confident = m.inliers >= self.params.sift_confident_inliers
        min_corr = self.params.min_track_correlation if confident else self.params.min_detect_correlation
        h, pose, _, corr, why = self._verify(gray, m.homography, min_corr, shutter=shutter, robust=confident)
        if h is None:
            return None, None, 0.0, 0.0, f"sift: {m.inliers} inliers but {why}"
        return h, pose, float(m.inliers), corr, ""

    # ------------------------------------------------------------------ the loop
    def process(
        self,
        image: NDArray[np.uint8],
        *,
        predicted_homography: NDArray[np.float64] | None = None,
        predicted_distance: float | None = None,
        camera_rate_rad_s: NDArray[np.float64] | None = None,
    ) -> TrackResult:
        """Run Fig. 3.9 on one frame.

        Parameters
        ----------
        image : ndarray (H, W) or (H, W, 3) uint8
            The camera image as captured (distorted if the camera is). Anything else (wrong size,
            type, empty) gives a LOST result with ``fault`` set; the track is kept for the next
            frame.
        predicted_homography : ndarray (3, 3), optional
            Template px -> ideal px expected in this frame (the previous one moved by the drone's
            motion); used as ECC's start and as the reference of the jump test.
        predicted_distance : float, optional
            Expected camera-object distance (m): narrows the template search and chooses
            SIFT (near) or template matching (far) for recovery. Ignored unless finite and
            positive.
        camera_rate_rad_s : ndarray (3,), optional
            Angular velocity of the camera at capture (rad/s, camera frame: the body rates
            rotated by ``camera_to_body``), e.g. from the gyros. With ``rolling_shutter_s`` > 0 the
            pose is computed with the rolling-shutter shear removed; without it the covariance
            assumes ``rate_std_rad_s``. A non-finite rate is ignored (a fault).
        """
        t0 = self._timer()
        self._counts["frames"] += 1
        gray, why = self._prepare(image)
        if gray is None:
            self._counts["bad_image"] += 1
            return self._result(TrackStatus.LOST, TrackMethod.NONE, 0.0, 0.0, None, None, t0, f"bad image: {why}",
                                fault=f"image: {why}", keep_track=True)
        fault = ""
        if predicted_homography is not None and self._h is not None:
            try:
                predicted_homography = check_homography("predicted_homography", predicted_homography)
            except (ValueError, TypeError) as exc:
                self._counts["bad_prediction"] += 1
                fault = f"prediction ignored: {exc}"
                predicted_homography = None
        shutter, why = self._shutter(camera_rate_rad_s)
        fault = "; ".join(f for f in (fault, why) if f)
        try:
            return self._track_or_recover(gray, predicted_homography, usable_distance(predicted_distance), shutter,
                                          t0, fault)
        except (cv2.error, np.linalg.LinAlgError) as exc:
            # OpenCV or LAPACK failing on this frame's numbers: a fault of the frame, not of the flight
            self._counts["numerical"] += 1
            text = str(exc).strip().splitlines()
            msg = f"{type(exc).__name__}: {text[-1] if text else ''}"
            return self._result(TrackStatus.LOST, TrackMethod.NONE, 0.0, 0.0, None, None, t0, f"numerical failure ({msg})",
                                fault="; ".join(f for f in (fault, f"numerical: {msg}") if f))

    def _track_or_recover(self, gray: NDArray[np.uint8], predicted_homography: NDArray[np.float64] | None,
                          predicted_distance: float | None, shutter: tuple[NDArray[np.float64] | None, float],
                          t0: float, fault: str) -> TrackResult:
        """Fig. 3.9 on a prepared image (see `process`)."""
        p = self.params
        lost_reason = ""
        ref_pose = None
        if self._h is not None:
            h_start = self._h if predicted_homography is None else predicted_homography
            ref_pose = self._pose
            if predicted_homography is not None:
                ref_pose = pose_from_homography(h_start, self.template, self.model, refine=False)
            h, pose, rho, corr, why = self._verify(gray, h_start, p.min_track_correlation, shutter=shutter, robust=True)
            if h is not None:
                jump = self._jump(pose, ref_pose)
                if jump:  # Fig. 3.9: tracking lost; a fresh detection on the next frame
                    return self._result(TrackStatus.LOST, TrackMethod.NONE, 0.0, 0.0, None, None, t0, f"ecc: {jump}",
                                        fault=fault, jumped=True)
                return self._result(TrackStatus.TRACKED, TrackMethod.ECC, rho, corr, h, pose, t0, "", fault=fault)
            lost_reason = f"ecc: {why}"
        # Detection / recovery.
        hint = predicted_distance if predicted_distance is not None else self._last_distance
        near = hint is not None and hint < p.near_distance_m
        # Near: SIFT first (thesis Fig. 3.9), far or unknown: template matching first; the other
        # method second in both cases (the template search is not rotation invariant, e.g. the pad
        # seen at any heading, and SIFT on a reduced image costs about as much as the search).
        if self.sift is None:
            order = [TrackMethod.TEMPLATE]
        elif near:
            order = [TrackMethod.SIFT, TrackMethod.TEMPLATE]
        else:
            order = [TrackMethod.TEMPLATE, TrackMethod.SIFT]
        reasons = [lost_reason] if lost_reason else []
        for method in order:
            if method is TrackMethod.SIFT:
                h, pose, score, corr, why = self._try_sift(gray, shutter)
            else:
                h, pose, score, corr, why = self._try_template(gray, predicted_distance, shutter)
            if h is not None:
                # a recovery right after a found frame is a consecutive estimate too
                jump = self._jump(pose, ref_pose)
                if jump:
                    return self._result(TrackStatus.LOST, TrackMethod.NONE, 0.0, 0.0, None, None, t0,
                                        "; ".join(reasons + [f"{method.value}: {jump}"]), fault=fault, jumped=True)
                return self._result(TrackStatus.DETECTED, method, score, corr, h, pose, t0, "; ".join(reasons),
                                    fault=fault)
            reasons.append(why)
        return self._result(TrackStatus.LOST, TrackMethod.NONE, 0.0, 0.0, None, None, t0, "; ".join(reasons),
                            fault=fault)
