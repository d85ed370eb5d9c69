"""Metric world pose of the drone from the lab's ArUco marker boards (the real lab's world source).

The boards (`labdrone.lab.markers.MarkerBoardConfig`, ``[[markers]]`` of the lab description) are
grid boards of square fiducials fixed on the walls (or the ceiling, the floor) at surveyed poses.
One camera frame gives one pose, from every board in view at once:

1. detection (`labdrone.perception.markers_detection`): OpenCV's ArUco detector per dictionary of
   the lab, markers of ids no board lists left out (a board of another dictionary or id range is
   invisible here); each marker's corners are the intersections of its four edge lines, located
   to sub-pixel by their grey-level crossings (`labdrone.perception.markers_edges`: OpenCV's
   ``cornerSubPix`` is biased into the black square at a marker's L-shaped corners), in the ideal
   (undistorted) image;
2. for a rolling-shutter camera whose angular rate is known, the corners are moved to where they
   were at the capture instant (the inverse of `CameraModel.rolling_shutter_map`, the tracker's
   model);
3. one joint PnP over every corner in world coordinates (a marker corner's world point is known
   from its board's pose): ``cv2.solvePnPGeneric`` with ``SOLVEPNP_IPPE`` when all the points lie
   in one plane (its two solutions: the planar ambiguity; T. Collins, A. Bartoli, "Infinitesimal
   Plane-based Pose Estimation", IJCV 109, 2014) and ``SOLVEPNP_SQPNP`` always (G. Terzakis,
   M. Lourakis, "A consistently fast and globally optimal solution to the perspective-n-point
   problem", ECCV 2020); of the candidates the lowest reprojection error wins, and when two are
   within `MarkerParams.ambiguity_ratio` of each other (a single far board) the one whose roll
   and pitch agree with the prior attitude (navdata, good to a fraction of a degree); the chosen
   one is refined by Levenberg-Marquardt on all corners (``cv2.solvePnPRefineLM``; OpenCV
   "Perspective-n-Point (PnP) pose computation" docs);
4. outlier rejection: the marker with the largest reprojection residual is dropped and the pose
   refitted while that residual exceeds `MarkerParams.outlier_px` (a misread id, a corner on an
   occluder's edge); then the reprojection check: the RMS residual of what is left must be within
   `MarkerParams.max_rms_px`, and with a prior its roll and pitch within
   `MarkerParams.max_tilt_deg` of the prior's, else no pose;
5. covariance: first order, from the PnP Jacobian and a corner-noise model,
   ``Sigma = (J' W J)^-1`` with ``W = diag(1 / sigma_i^2)`` (Gauss-Newton; Hartley & Zisserman,
   "Multiple View Geometry", 2nd ed., §5.2), ``sigma_i^2 = sigma_0^2 + (a / s_i^2)^2 +
   sigma_rs,i^2``: the corner noise ``sigma_0`` of a large marker (`MarkerParams.corner_sigma_px`,
   calibrated against the simulator's truth: `SIMULATOR_MARKER_SIGMA_PX`), the excess of a small
   one of side ``s_i`` px (`MarkerParams.small_marker_px2`), and the rolling-shutter displacement
   the angular rate's uncertainty leaves at the corner's row (as `TrackerParams`). ``Sigma`` is
   scaled up by the fit's own variance factor ``chi2 / (2n - 6)`` when ``chi2`` exceeds its 99 %
   quantile (a real camera noisier than the model says; a consistent frame keeps the model's).

The covariance convention is `labdrone.perception.homography_pose`'s with the world as the
object: error ``(delta_p, phi)`` of ``camera_to_world``, ``delta_p`` (m) the camera centre's error
in the world frame, ``phi`` (rad) a rotation vector applied on the left in the world frame. So a
fix is an object pose whose object is the world itself, and the estimator takes it as such:
``Estimator.add_object_pose(fix.t_capture, fix.camera_to_world, identity, fix.covariance,
source="world")`` -- metric and already in the world frame, it bypasses the map alignment and the
map-scale estimation that an up-to-scale SLAM map (`VisualPose`) needs. `MarkerFix.visual_pose`
gives the same pose as a `VisualPose` for consumers of the SLAM interface.

Why grid boards and not ChArUco: the localiser must work from 1.5 m to 10 m in 640x360 frames
within a few milliseconds. A grid board's corners are its markers' own corners, so the whole sheet
is markers (no chessboard squares between them: larger markers for the same sheet, hence range)
and every marker is usable on its own (a partly occluded or cropped board still gives its visible
markers). ChArUco's interpolated chessboard corners are more precise at close range (which is why
it is the calibration target), but need the neighbouring markers found, cost a second detection
stage, and fail first at range, where the pose needs the help most.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import VisualPose
from labdrone.geometry import Mat4, invert_transform, make_transform, matrix_to_euler
from labdrone.lab.markers import MarkerBoardConfig, aruco_dictionary
from labdrone.perception.camera import CameraModel, check_finite, check_positive
from labdrone.perception.markers_detection import MarkerDetection, detect_markers, detector_parameters

__all__ = [
    "SIMULATOR_MARKER_SIGMA_PX",
    "MarkerParams",
    "MarkerFix",
    "MarkerDetection",
    "MarkerLocaliser",
    "detect_markers",
    "world_pose_covariance",
]

SIMULATOR_MARKER_SIGMA_PX = 0.085
"""Corner noise (px per coordinate, large markers; `MarkerParams.small_marker_px2` adds the small
ones' excess) of the edge-line ArUco corners in the simulator's front-camera frames (sensor noise,
exposure drift, rolling shutter compensated from the true rate), calibrated against the
simulator's truth: the mean NEES of the 6-dof pose over 6 x 60 seeded views of the marker lab was
5.5-7.1 at 0.08 px and 5.2-6.3 at 0.09 px (the expected 6 between); tests/perception/test_markers.py
checks it on views it was not tuned on."""


@dataclass(frozen=True)
class MarkerParams:
    """Options of `MarkerLocaliser`.

    Attributes
    ----------
    corner_sigma_px : float
        Corner noise of one detected marker corner (px, per coordinate) of a large marker. The
        default is an uncalibrated allowance for a real camera (H.264, calibration error);
        `SIMULATOR_MARKER_SIGMA_PX` holds for the simulator (`MarkerParams.for_camera`).
    small_marker_px2 : float
        The noise of a small marker's corners: ``sigma^2 = corner_sigma_px^2 + (small_marker_px2 /
        side^2)^2`` with ``side`` the marker's size in the image (px, square root of its area):
        its edge lines are fitted through fewer pixels and its bit cells blur into the border.
        On the simulator's frames the corner RMS per coordinate was 0.28 px at 8-14 px markers,
        0.22 at 14-20 px, 0.11 at 20-28 px and 0.08-0.1 from 28 px up; 50 px^2 follows that.
    min_markers : int
        Fewest markers a pose is computed from (one marker alone gives a poorly determined and
        ambiguous pose).
    outlier_px : float
        A marker whose largest corner residual exceeds this (px) after the joint fit is dropped.
    max_rms_px : float
        Reprojection check: the RMS corner residual of the final fit must be within this (px).
    max_tilt_deg : float
        With a prior attitude, the fit's roll and pitch must each be within this of the prior's
        (a planar-ambiguity flip or a wrong fit, not a tilt the navdata missed).
    ambiguity_ratio : float
        Two candidate poses whose RMS residuals are within this factor are ambiguous: the prior
        decides.
    rolling_shutter_s : float
        Top-to-bottom readout time (s); 0 for a global shutter (see `TrackerParams`).
    rate_std_rad_s, rate_error_std_rad_s : float
        Angular-rate spread assumed when no rate is given / error of a given rate (rad/s, per
        axis), for the rolling-shutter term of the corner noise.
    """

    corner_sigma_px: float = 0.3
    small_marker_px2: float = 50.0
    min_markers: int = 2
    outlier_px: float = 2.5
    max_rms_px: float = 1.5
    max_tilt_deg: float = 8.0
    ambiguity_ratio: float = 1.5
    rolling_shutter_s: float = 0.0
    rate_std_rad_s: float = 0.35
    rate_error_std_rad_s: float = 0.02

    def __post_init__(self) -> None:
        for name in ("corner_sigma_px", "outlier_px", "max_rms_px", "max_tilt_deg"):
            check_positive(f"MarkerParams.{name}", getattr(self, name))
        if not (isinstance(self.min_markers, int) and self.min_markers >= 1):
            raise ValueError(f"MarkerParams.min_markers must be an integer >= 1; got {self.min_markers!r}")
        if not check_finite("MarkerParams.ambiguity_ratio", self.ambiguity_ratio) >= 1.0:
            raise ValueError(f"MarkerParams.ambiguity_ratio must be >= 1; got {self.ambiguity_ratio!r}")
        for name in ("rolling_shutter_s", "rate_std_rad_s", "rate_error_std_rad_s"):
            if check_finite(f"MarkerParams.{name}", getattr(self, name)) < 0.0:
                raise ValueError(f"MarkerParams.{name} must be >= 0; got {getattr(self, name)!r}")

    @classmethod
    def for_camera(cls, camera: Any, *, video: Any = None, **overrides: Any) -> "MarkerParams":
        """Options for one camera of the lab description: with ``video`` (the simulator's
        ``lab.sim.video``) its rolling shutter and `SIMULATOR_MARKER_SIGMA_PX`; a
        ``rolling_shutter_s`` field on the camera config, if any, wins."""
        values: dict[str, Any] = {}
        if video is not None:
            values["corner_sigma_px"] = SIMULATOR_MARKER_SIGMA_PX
            values["rolling_shutter_s"] = float(video.rolling_shutter_s)
        v = getattr(camera, "rolling_shutter_s", None)
        if v is not None:
            values["rolling_shutter_s"] = float(v)
        values.update(overrides)
        return cls(**values)


@dataclass(frozen=True, eq=False)
class MarkerFix:
    """The localiser's answer for one frame.

    Attributes
    ----------
    t_capture : float
        Capture time of the image (s): the estimator applies the pose there.
    found : bool
        Whether a pose passed every check; the pose fields are None otherwise.
    reason : str
        Why there is no pose ("" when found).
    camera_to_world : ndarray (4, 4) or None
        Camera pose (OpenCV axes) in the world.
    body_to_world : ndarray (4, 4) or None
        The drone's body pose in the world, through the camera's extrinsics.
    covariance : ndarray (6, 6) or None
        Of ``camera_to_world``: (delta_p m, phi rad), both in the world frame (module docstring).
    marker_ids : tuple of int
        Markers the pose was computed from.
    rejected_ids : tuple of int
        Markers detected but dropped as outliers.
    boards : tuple of str
        Boards the pose used (each once).
    rms_px : float
        RMS reprojection residual of the used corners (px); nan without a pose.
    """

    t_capture: float
    found: bool
    reason: str = ""
    camera_to_world: Mat4 | None = field(default=None, repr=False)
    body_to_world: Mat4 | None = field(default=None, repr=False)
    covariance: NDArray[np.float64] | None = field(default=None, repr=False)
    marker_ids: tuple[int, ...] = ()
    rejected_ids: tuple[int, ...] = ()
    boards: tuple[str, ...] = ()
    rms_px: float = math.nan

    @property
    def n_corners(self) -> int:
        return 4 * len(self.marker_ids)

    def visual_pose(self, *, source: str = "marker_board") -> VisualPose:
        """This fix as a world-source `VisualPose` (map frame = world frame, scale 1, one map)."""
        if not self.found or self.camera_to_world is None:
            return VisualPose(self.t_capture, np.full(3, np.nan), np.eye(3), False, 0.0, source)
        quality = float(min(1.0, len(self.marker_ids) / 8.0))
        return VisualPose(self.t_capture, self.camera_to_world[:3, 3].copy(), self.camera_to_world[:3, :3].copy(),
                          True, quality, source, map_id=0)


def world_pose_covariance(world_to_camera: Mat4, points_world: NDArray[np.float64], camera: CameraModel,
                          sigma_px: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """(6, 6) Gauss-Newton covariance of ``camera_to_world`` from corners with noise ``sigma_px``.

    The vectorised form of `labdrone.perception.homography_pose.pose_covariance` with the world as
    the object and a noise per point (the tests check the two agree). With ``R`` the rotation of
    ``world_to_camera`` and ``c`` the camera centre, ``p_cam = R (P - c)``; a camera-centre error
    ``delta_p`` moves it by ``-R delta_p``, a left rotation error ``phi`` of ``camera_to_world``
    by ``R [P - c]x phi``; the pinhole derivative maps that to pixels.

    Parameters
    ----------
    world_to_camera : ndarray (4, 4)
    points_world : ndarray (n, 3)
        Corner points (m, world).
    camera : CameraModel
        Its fx, fy (the pixels are ideal, undistorted ones).
    sigma_px : float or ndarray (n,)
        Noise of each point's two pixel coordinates (px).
    """
    r = world_to_camera[:3, :3]
    p = np.asarray(points_world, dtype=float)
    p_cam = p @ r.T + world_to_camera[:3, 3]
    x, y, z = p_cam[:, 0], p_cam[:, 1], p_cam[:, 2]
    n = len(p)
    d_proj = np.zeros((n, 2, 3))  # d pixel / d p_cam
    d_proj[:, 0, 0] = camera.fx / z
    d_proj[:, 0, 2] = -camera.fx * x / z**2
    d_proj[:, 1, 1] = camera.fy / z
    d_proj[:, 1, 2] = -camera.fy * y / z**2
    c = -r.T @ world_to_camera[:3, 3]
    q = p - c  # (n, 3)
    skew_q = np.zeros((n, 3, 3))
    skew_q[:, 0, 1], skew_q[:, 0, 2] = -q[:, 2], q[:, 1]
    skew_q[:, 1, 0], skew_q[:, 1, 2] = q[:, 2], -q[:, 0]
    skew_q[:, 2, 0], skew_q[:, 2, 1] = -q[:, 1], q[:, 0]
    jac = np.concatenate([d_proj @ -r, d_proj @ (r @ skew_q)], axis=2)  # (n, 2, 6)
    w = 1.0 / np.broadcast_to(np.asarray(sigma_px, dtype=float), (n,))
    j = (jac * w[:, None, None]).reshape(2 * n, 6)
    cov = np.linalg.pinv(j.T @ j)
    return 0.5 * (cov + cov.T)


_LM_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)


def _chi2_99(dof: int) -> float:
    """99 % quantile of chi-square with ``dof`` degrees of freedom (Wilson-Hilferty, within 1 %
    from 5 dof up)."""
    a = 2.0 / (9.0 * dof)
    return dof * (1.0 - a + 2.3263 * math.sqrt(a)) ** 3


def _quad_area(quads: NDArray[np.float64]) -> NDArray[np.float64]:
    """Signed areas (n,) (px^2) of quadrilaterals (n, 4, 2) (shoelace formula)."""
    x, y = quads[..., 0], quads[..., 1]
    return 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)


class MarkerLocaliser:
    """The marker-board world localiser of one camera (module docstring).

    Parameters
    ----------
    boards : sequence of MarkerBoardConfig
        The lab's boards (``lab.markers``); those facing away are simply never seen.
    camera : CameraModel
        Intrinsics of the images it will be given (with the distortion they carry).
    camera_to_body : ndarray (4, 4)
        The camera's extrinsics (``CameraConfig.camera_to_body``).
    params : MarkerParams, optional
    """

    def __init__(self, boards: Sequence[MarkerBoardConfig], camera: CameraModel, camera_to_body: Mat4, *,
                 params: MarkerParams | None = None) -> None:
        if not boards:
            raise ValueError("MarkerLocaliser: expected at least one marker board; got none")
        self.boards = tuple(boards)
        self.camera = camera
        self.pinhole = camera.without_distortion()
        self.camera_to_body = np.asarray(camera_to_body, dtype=float)
        if self.camera_to_body.shape != (4, 4):
            raise ValueError(f"MarkerLocaliser: camera_to_body must be (4, 4); got {self.camera_to_body.shape}")
        self.body_to_camera = invert_transform(self.camera_to_body)
        self.params = params or MarkerParams()
        self._corners_world: dict[int, NDArray[np.float64]] = {}
        by_dictionary: dict[str, dict[int, str]] = {}
        for board in self.boards:
            for marker_id, corners in zip(board.ids, board.corners_world()):
                self._corners_world[marker_id] = corners
                by_dictionary.setdefault(board.dictionary, {})[marker_id] = board.name
        parameters = detector_parameters()
        self.detectors = tuple((cv2.aruco.ArucoDetector(aruco_dictionary(name), parameters), known)
                               for name, known in by_dictionary.items())

    def detect(self, image: Any) -> MarkerDetection:
        """The lab's markers in ``image``."""
        return detect_markers(image, self.detectors, camera=self.camera)

    def localise(self, image: Any, *, t_capture: float, prior_body_to_world: Mat4 | None = None,
                 camera_rate_rad_s: Any = None) -> MarkerFix:
        """The drone's world pose from the boards in ``image``.

        Parameters
        ----------
        image : ndarray (H, W) or (H, W, 3) uint8
            A frame of this camera.
        t_capture : float
            Its capture time (s), passed through to the fix.
        prior_body_to_world : ndarray (4, 4), optional
            The estimate at the capture time: it resolves the planar ambiguity and checks the
            fit's roll and pitch.
        camera_rate_rad_s : array (3,), optional
            Angular rate of the camera (rad/s, camera frame) at the capture time, to remove the
            rolling shutter; without it the covariance assumes `MarkerParams.rate_std_rad_s`.
        """
        return self.localise_detection(self.detect(image), t_capture=t_capture,
                                       prior_body_to_world=prior_body_to_world,
                                       camera_rate_rad_s=camera_rate_rad_s)

    def localise_detection(self, detection: MarkerDetection, *, t_capture: float,
                           prior_body_to_world: Mat4 | None = None, camera_rate_rad_s: Any = None) -> MarkerFix:
        """`localise` from markers already detected (tests feed corrupted detections)."""
        p = self.params
        n = len(detection.ids)
        if n < p.min_markers:
            what = "no marker of the lab's boards in view" if n == 0 else f"{n} marker(s) in view"
            return MarkerFix(t_capture, False, f"{what}; at least {p.min_markers} needed")
        ideal = detection.ideal_px.reshape(-1, 2)
        rate_std = p.rate_std_rad_s
        if p.rolling_shutter_s > 0.0 and camera_rate_rad_s is not None:
            a = self.camera.rolling_shutter_map(np.asarray(camera_rate_rad_s, dtype=float), p.rolling_shutter_s)
            ideal = (ideal - a[:2, 2]) @ np.linalg.inv(a[:2, :2]).T  # back to the capture instant
            rate_std = p.rate_error_std_rad_s
        image_pts = ideal.reshape(n, 4, 2)
        world_pts = np.stack([self._corners_world[int(i)] for i in detection.ids])
        # per marker: the corner noise grows as the marker shrinks (fewer edge pixels per line)
        side = np.sqrt(np.abs(_quad_area(image_pts)))  # (n,) px
        sigma = np.repeat((p.corner_sigma_px ** 2 + (p.small_marker_px2 / np.maximum(side, 1.0) ** 2) ** 2)[:, None],
                          4, axis=1)
        if p.rolling_shutter_s > 0.0:
            rows = np.abs(detection.corners_px[:, :, 1] - self.camera.height / 2.0) / self.camera.height
            f = 0.5 * (self.camera.fx + self.camera.fy)
            sigma = sigma + (f * rate_std * p.rolling_shutter_s * rows) ** 2
        sigma = np.sqrt(sigma)
        prior_tilt = None
        if prior_body_to_world is not None:
            prior_tilt = matrix_to_euler(np.asarray(prior_body_to_world, dtype=float)[:3, :3])[:2]

        keep = np.ones(n, bool)
        w2c = self._solve(world_pts, image_pts, prior_tilt)
        if w2c is None:
            return MarkerFix(t_capture, False, "PnP found no pose")
        while True:
            residual = self._residuals(w2c, world_pts, image_pts)  # (n, 4) px
            worst_per_marker = np.where(keep, residual.max(axis=1), -1.0)
            worst = int(np.argmax(worst_per_marker))
            if worst_per_marker[worst] <= p.outlier_px or keep.sum() <= p.min_markers:
                break
            keep[worst] = False
            refit = self._solve(world_pts[keep], image_pts[keep], prior_tilt)
            if refit is None:
                return MarkerFix(t_capture, False, "PnP found no pose after outlier rejection")
            w2c = refit
        used_res = residual[keep]
        rms = float(np.sqrt(np.mean(used_res ** 2)))
        ids_used = tuple(int(i) for i in detection.ids[keep])
        rejected = tuple(int(i) for i in detection.ids[~keep])
        if rms > p.max_rms_px or used_res.max() > p.outlier_px:
            return MarkerFix(t_capture, False, f"reprojection check failed: RMS {rms:.2f} px (max {p.max_rms_px} px)",
                             marker_ids=ids_used, rejected_ids=rejected, rms_px=rms)
        c2w = invert_transform(w2c)
        b2w = c2w @ self.body_to_camera
        if prior_tilt is not None:
            roll, pitch, _ = matrix_to_euler(b2w[:3, :3])
            d = max(abs(roll - prior_tilt[0]), abs(pitch - prior_tilt[1]))
            if d > math.radians(p.max_tilt_deg):
                return MarkerFix(t_capture, False, f"roll/pitch disagree with the prior by {math.degrees(d):.1f} deg "
                                                   f"(max {p.max_tilt_deg} deg)", marker_ids=ids_used,
                                 rejected_ids=rejected, rms_px=rms)
        pts = world_pts[keep].reshape(-1, 3)
        s = sigma[keep].reshape(-1)
        cov = world_pose_covariance(w2c, pts, self.pinhole, s)
        chi2 = float(np.sum((used_res.reshape(-1) / s) ** 2))  # residual norms: 2 coordinates per corner
        dof = 2 * len(pts) - 6
        if dof > 0 and chi2 > _chi2_99(dof):
            cov = cov * (chi2 / dof)  # the residuals say the corners were noisier than modelled
        boards = tuple(dict.fromkeys(b for b, k in zip(detection.boards, keep) if k))
        return MarkerFix(t_capture, True, "", c2w, b2w, cov, ids_used, rejected, boards, rms)

    # ------------------------------------------------------------------ PnP
    def _residuals(self, w2c: Mat4, world_pts: NDArray[np.float64], image_pts: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 4) reprojection distances (px) of the corners under ``w2c``."""
        p_cam = world_pts @ w2c[:3, :3].T + w2c[:3, 3]
        z = np.maximum(p_cam[..., 2], 1e-6)
        u = self.pinhole.fx * p_cam[..., 0] / z + self.pinhole.cx
        v = self.pinhole.fy * p_cam[..., 1] / z + self.pinhole.cy
        r = np.hypot(u - image_pts[..., 0], v - image_pts[..., 1])
        return np.where(p_cam[..., 2] > 0.0, r, 1e6)

    def _solve(self, world_pts: NDArray[np.float64], image_pts: NDArray[np.float64],
               prior_tilt: tuple[float, float] | None) -> Mat4 | None:
        """``world_to_camera`` (4, 4) of the corners (n, 4, 3) world / (n, 4, 2) ideal px (step 3
        of the module docstring), or None."""
        obj = np.ascontiguousarray(world_pts.reshape(-1, 1, 3))
        img = np.ascontiguousarray(image_pts.reshape(-1, 1, 2))
        k = self.pinhole.K
        candidates: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        centred = obj.reshape(-1, 3) - obj.reshape(-1, 3).mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[2] < 1e-6 * max(sv[0], 1e-12):  # one plane
            try:
                _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, k, None, flags=cv2.SOLVEPNP_IPPE)
                candidates.extend(zip(rvecs, tvecs))
            except cv2.error:
                pass
        try:
            ok, rvec, tvec = cv2.solvePnP(obj, img, k, None, flags=cv2.SOLVEPNP_SQPNP)
            if ok:
                candidates.append((rvec, tvec))
        except cv2.error:
            pass
        scored = []
        for rvec, tvec in candidates:
            r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float))
            w2c = make_transform(r, np.asarray(tvec, dtype=float).ravel())
            res = self._residuals(w2c, world_pts, image_pts)
            scored.append((float(np.sqrt(np.mean(res ** 2))), w2c))
        if not scored:
            return None
        scored.sort(key=lambda s: s[0])
        chosen = scored[0][1]
        if prior_tilt is not None:
            close = [w for rms, w in scored if rms <= self.params.ambiguity_ratio * scored[0][0] + 0.05]

            def tilt_error(w2c: Mat4) -> float:
                b2w = invert_transform(w2c) @ self.body_to_camera
                roll, pitch, _ = matrix_to_euler(b2w[:3, :3])
                return max(abs(roll - prior_tilt[0]), abs(pitch - prior_tilt[1]))

            chosen = min(close, key=tilt_error)
        # only the chosen candidate is refined: IPPE and SQPnP are already at (IPPE) or near the
        # minimum they belong to, and one LM run is most of the pose's cost
        rvec, _ = cv2.Rodrigues(chosen[:3, :3])
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, None, rvec, chosen[:3, 3].reshape(3, 1).copy(), _LM_CRITERIA)
        r, _ = cv2.Rodrigues(rvec)
        return make_transform(r, tvec.ravel())
