"""Thresholds and noise model of the tracking loop (`PlanarTracker`, thesis Fig. 3.9).

The geometric thresholds are the thesis' (alpha, N, D, beta); the noise model gives each pose its
covariance: the corner noise of an ECC homography plus, for a rolling-shutter camera, the corner
displacement an unknown (or uncertain) angular rate leaves (`TrackerParams`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from labdrone.perception.camera import check_finite, check_positive
from labdrone.perception.plausibility import PlausibilityLimits

__all__ = ["TrackerParams", "SIMULATOR_CORNER_SIGMA_PX"]


@dataclass(frozen=True)
class TrackerParams:
    """Thresholds of the Fig. 3.9 loop.

    Attributes
    ----------
    max_distance_m : float
        Farthest detection distance (sizes the matching template, see `TemplateDetector`).
    near_distance_m : float
        Below this (predicted or last known) distance, SIFT is tried first on recovery.
    jump_distance_m, jump_angle_deg : float
        Loss when consecutive poses differ by more (thesis D = 30 cm, beta = 15 deg; the angle is
        the full rotation angle, which bounds each of the roll, pitch, yaw differences).
    min_track_correlation : float
        Lowest verification correlation (`EccAligner.correlation`: template vs. the image warped
        back, unsmoothed, occluded pixels left out) accepted while tracking.
    min_detect_correlation : float
        The same, to confirm a new detection: high, because a false detection is worse than a
        late one (8 free ECC parameters fit clutter up to about 0.84 on our cluttered frames).
    template_threshold : float
        Template matching alpha (thesis 0.8).
    sift_ratio : float
        Lowe ratio (thesis 0.8).
    sift_min_inliers : int
        SIFT inliers needed (thesis N = 8).
    sift_image_scale : float
        SIFT searches the image reduced by this factor, but not below 320 px wide (near, the
        object is large: 0.5 keeps enough keypoints at 640x360 and costs ~12 ms instead of ~45 ms);
        ECC then refines at full resolution.
    sift_confident_inliers : int
        With this many inliers a SIFT detection is confirmed at ``min_track_correlation`` instead
        of ``min_detect_correlation`` (clutter gave at most 14 spread inliers in our tests).
    min_inlier_fraction : float
        While tracking, the share of the template's fixed pixels that must still match after
        occluded pixels are rejected.
    max_candidates : int
        Template candidates verified by ECC per frame.
    corner_sigma_px : float
        Effective corner noise of an ECC homography for the covariance (px), before the
        rolling-shutter term (see `rolling_shutter_s`); divided by the square root of the share of
        the template that matched (an occluded view carries less information). The default 0.5 px
        is an uncalibrated allowance for a real camera (H.264 compression, calibration error);
        `SIMULATOR_CORNER_SIGMA_PX` is calibrated on the simulator's camera pipeline
        (test_sim_pipeline: mean NEES within its chi-square bounds).
    clean_correlation : float
        Verification correlation of a clean view, at which ``corner_sigma_px`` holds. Below it
        the corner noise grows as ``sqrt((1 - rho^2) / (1 - clean_correlation^2))``: the
        least-squares fit's parameter variance scales with the residual variance, which is the
        share ``1 - rho^2`` of the image's the template does not explain (a corrupted slice, blur,
        an occluder). It is never made smaller than at ``clean_correlation``. Measured on the
        simulator: clean views 0.98 (2 m) to 0.99 (1 m); a frame whose lower third was a corrupted
        slice, 0.83, with a 2.8 cm error at 1 m (ten times the usual).
    rolling_shutter_s : float
        Top-to-bottom readout time of the camera (s); 0 for a global shutter. With it, a pose is
        computed from the homography with the rolling-shutter shear removed when the frame's
        angular rate is given (`PlanarTracker.process`), and the covariance carries the corner
        displacement that the remaining rate uncertainty causes: per corner at row v,
        ``f sigma_w rolling_shutter_s |v - H/2| / H`` px, added in quadrature
        (`CameraModel.rolling_shutter_map`).
    rate_std_rad_s : float
        Spread of the camera's angular rate (rad/s, per axis) assumed for the rolling-shutter
        term when no rate is given: inspection yaws reach about 25 deg/s (0.35 rad/s is their RMS
        plus margin), so the covariance stays honest, if loose, while the drone turns.
    rate_error_std_rad_s : float
        Error of a given angular rate (rad/s, per axis): gyro noise and the rate's timing against
        the exposure.
    ecc_max_template_width_px : int
        Template width cap for ECC (px).
    limits : PlausibilityLimits
    """

    max_distance_m: float = 4.5
    near_distance_m: float = 1.2
    jump_distance_m: float = 0.30
    jump_angle_deg: float = 15.0
    min_track_correlation: float = 0.5
    min_detect_correlation: float = 0.85
    template_threshold: float = 0.8
    sift_ratio: float = 0.8
    sift_min_inliers: int = 8
    sift_confident_inliers: int = 30
    sift_image_scale: float = 0.5
    min_inlier_fraction: float = 0.6
    max_candidates: int = 3
    corner_sigma_px: float = 0.5
    rolling_shutter_s: float = 0.0
    rate_std_rad_s: float = 0.35
    rate_error_std_rad_s: float = 0.02
    clean_correlation: float = 0.98
    ecc_max_template_width_px: int = 160
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)

    def __post_init__(self) -> None:
        for name in ("corner_sigma_px", "jump_distance_m", "jump_angle_deg", "max_distance_m"):
            check_positive(f"TrackerParams.{name}", getattr(self, name))
        if not 0.0 < check_finite("TrackerParams.clean_correlation", self.clean_correlation) < 1.0:
            raise ValueError(f"TrackerParams.clean_correlation must be in (0, 1); got {self.clean_correlation!r}")
        for name in ("rolling_shutter_s", "rate_std_rad_s", "rate_error_std_rad_s"):
            if check_finite(f"TrackerParams.{name}", getattr(self, name)) < 0.0:
                raise ValueError(f"TrackerParams.{name} must be >= 0; got {getattr(self, name)!r}")

    @classmethod
    def for_camera(cls, camera: Any, *, video: Any = None, **overrides: Any) -> "TrackerParams":
        """Parameters for one camera of the lab description.

        Parameters
        ----------
        camera : CameraConfig
            ``labdrone.lab.CameraConfig``; a ``corner_sigma_px`` or ``rolling_shutter_s`` field on
            it, if the lab description has one, is used.
        video : VideoConfig, optional
            The simulator's camera pipeline (``lab.sim.video``) when the images come from it: then
            its ``rolling_shutter_s`` and `SIMULATOR_CORNER_SIGMA_PX` apply (unless the camera
            config sets them).
        **overrides
            Any other `TrackerParams` field.
        """
        values: dict[str, Any] = {}
        if video is not None:
            values["corner_sigma_px"] = SIMULATOR_CORNER_SIGMA_PX
            values["rolling_shutter_s"] = float(video.rolling_shutter_s)
        for name in ("corner_sigma_px", "rolling_shutter_s"):
            v = getattr(camera, name, None)
            if v is not None:
                values[name] = float(v)
        values.update(overrides)
        return cls(**values)


# Calibrated on the simulator's front camera pipeline (rolling shutter compensated from the true
# rate, motion blur, exposure drift, 2 grey-level noise), 1-2 m, hover and +-12 deg yaws: the value
# that makes the mean NEES of the 6-dof pose 6 with the correlation scaling (`clean_correlation`)
# (measured 5.9 at 0.05 px, 5.4 at 0.055, over 13 flights of 80-120 frames, flight means 3.7-8.8;
# benchmarks/bench_perception.py prints the value its own flights call for).
SIMULATOR_CORNER_SIGMA_PX = 0.05
