"""The marker-board world localiser (labdrone.perception.markers) on the simulator's frames.

Ground truth is the simulator's: the views are rendered by `labdrone.drone.sim.render.Renderer`
through the front camera's full image pipeline (sensor noise, exposure drift, rolling shutter) at
seeded poses of the marker lab (``trees/lab_markers.toml``) spread over where the mission flies
(0 to 8.3 m down the room, 0.8 to 1.9 m up, +-34 deg of yaw). The views' seeds (100, 101) are not
the ones the corner noise was calibrated on (1-6).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from labdrone.drone.sim.camera import CameraPipeline
from labdrone.drone.sim.render import Renderer
from labdrone.drone.types import CameraId, Frame
from labdrone.geometry import concat, invert_transform, make_transform, matrix_to_euler, pose_to_transform
from labdrone.lab import default_lab_path, load_lab
from labdrone.lab.markers import MarkerBoardConfig
from labdrone.perception.camera import CameraModel
from labdrone.perception.homography_pose import pose_covariance
from labdrone.perception.markers import (MarkerDetection, MarkerLocaliser, MarkerParams,
                                         world_pose_covariance)
from labdrone.perception.markers_edges import refine_marker_corners
from labdrone.perception.markers_source import MarkerWorldSource

MARKER_LAB = default_lab_path().with_name("lab_markers.toml")


@pytest.fixture(scope="module")
def lab():
    return load_lab(MARKER_LAB)


@pytest.fixture(scope="module")
def renderer(lab):
    return Renderer(lab)


def _localiser(lab, **params) -> MarkerLocaliser:
    cam = lab.front_camera
    return MarkerLocaliser(lab.markers, CameraModel.from_config(cam, images_are_pinhole=True), cam.camera_to_body,
                           params=MarkerParams.for_camera(cam, video=lab.sim.video, **params))


def _views(seed: int, n: int):
    """``n`` seeded (body_to_world, body angular rate) pairs where the mission flies."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pos = np.array([rng.uniform(0.0, 8.3), rng.uniform(-1.5, 2.0), rng.uniform(0.8, 1.9)])
        yaw = rng.uniform(-0.6, 0.6)
        roll, pitch = rng.normal(0.0, 0.03, 2)
        rate = np.array([rng.normal(0.0, 0.05), rng.normal(0.0, 0.05), rng.normal(0.0, 0.3)])
        out.append((pose_to_transform(pos, roll, pitch, yaw), rate))
    return out


def _frame(renderer, lab, body_to_world, rate, *, seed: int = 0) -> np.ndarray:
    cam = lab.front_camera
    pipe = CameraPipeline(cam, lab.sim.video, renderer, np.random.default_rng(seed))
    c2w = concat(cam.camera_to_body, body_to_world)
    return pipe.develop(pipe.take(1.0, 1.1, c2w, rate, cam.camera_to_body)).image


def _error(fix, body_to_world, camera_to_body):
    """(6,) error (delta_p m, phi rad) of the fix's camera pose against the truth, the
    covariance's convention: estimate minus truth, R_est = exp([phi]x) R_true."""
    c2w = concat(camera_to_body, body_to_world)
    dp = fix.camera_to_world[:3, 3] - c2w[:3, 3]
    phi = Rotation.from_matrix(fix.camera_to_world[:3, :3] @ c2w[:3, :3].T).as_rotvec()
    return np.concatenate([dp, phi])


@pytest.fixture(scope="module")
def flown_views(lab, renderer):
    """Fixes of 80 seeded views (seed 100) and their truth."""
    loc = _localiser(lab)
    cam = lab.front_camera
    out = []
    for i, (b2w, rate) in enumerate(_views(100, 80)):
        img = _frame(renderer, lab, b2w, rate, seed=i)
        fix = loc.localise(img, t_capture=1.0, prior_body_to_world=b2w,
                           camera_rate_rad_s=cam.camera_to_body[:3, :3].T @ rate)
        out.append((fix, b2w))
    return out


def test_covariance_is_homography_pose_covariance_with_the_world_as_object(lab):
    """world_pose_covariance equals perception.homography_pose.pose_covariance (oracle) for one noise."""
    board = lab.markers[0]
    pts = board.corners_world().reshape(-1, 3)
    cam = CameraModel.from_config(lab.front_camera, images_are_pinhole=True)
    c2w = concat(lab.front_camera.camera_to_body, pose_to_transform(np.array([6.0, -1.0, 1.4]), 0.02, -0.01, -0.2))
    w2c = invert_transform(c2w)
    ours = world_pose_covariance(w2c, pts, cam, 0.3)
    theirs = pose_covariance(w2c, None, cam, corner_sigma_px=0.3, points_object=pts)  # type: ignore[arg-type]
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-15)


def test_views_position_and_yaw_against_simulator_truth(flown_views):
    """Over 80 views: a pose from nearly every one; body position within 1 cm and yaw within 0.1 deg
    in the median; each view within 4 sigma of its own covariance (or 2 cm, 0.2 deg).

    Tolerances: at 2-10 m with ~0.1 px corners a joint fit over 10-25 markers is good to a few
    millimetres across the view and 1-4 cm in depth (the covariance says so per view); two far
    markers alone give decimetres along the view ray and a degree or two of yaw, which the
    covariance carries: hence the per-view 4-sigma bound rather than one figure for all views.
    """
    found = [(f, b) for f, b in flown_views if f.found]
    assert len(found) >= 76  # a view or two sees no board (yawed at a bare wall)
    pos_err = []
    yaw_err = []
    for fix, b2w in found:
        d = fix.body_to_world[:3, 3] - b2w[:3, 3]
        pos_err.append(float(np.linalg.norm(d)))
        yaw_err.append(abs(math.degrees(matrix_to_euler(fix.body_to_world[:3, :3])[2] - matrix_to_euler(b2w[:3, :3])[2])))
        sd = math.sqrt(float(np.trace(fix.covariance[:3, :3])))  # camera-centre position, all axes
        assert pos_err[-1] <= max(4.0 * sd, 0.02), (pos_err[-1], sd, fix.boards)
        sd_yaw = math.degrees(math.sqrt(float(fix.covariance[5, 5])))  # rotation about the world's z
        assert yaw_err[-1] <= max(4.0 * sd_yaw, 0.2), (yaw_err[-1], sd_yaw, fix.boards)
    assert np.median(pos_err) < 0.01
    assert np.median(yaw_err) < 0.1


def test_covariance_is_consistent_nees_within_chi2_bounds(flown_views, lab):
    """The mean NEES of the 6-dof camera pose over the views is inside chi-square's two-sided 95 % bounds."""
    nees = []
    for fix, b2w in flown_views:
        if fix.found:
            e = _error(fix, b2w, lab.front_camera.camera_to_body)
            nees.append(float(e @ np.linalg.solve(fix.covariance, e)))
    n = len(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * n) / n
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)


def test_no_board_in_view_gives_no_pose(lab, renderer):
    """Looking at the back wall (no boards there) there is no pose, and the reason says so."""
    b2w = pose_to_transform(np.array([2.0, 0.0, 1.2]), 0.0, 0.0, math.pi)
    fix = _localiser(lab).localise(_frame(renderer, lab, b2w, np.zeros(3)), t_capture=2.0)
    assert not fix.found and fix.camera_to_world is None and fix.covariance is None
    assert "no marker" in fix.reason
    assert fix.t_capture == 2.0


def _board_polygon(lab, board: MarkerBoardConfig, b2w) -> np.ndarray:
    cam = lab.front_camera
    w2c = invert_transform(concat(cam.camera_to_body, b2w))
    pts = board.corners_world().reshape(-1, 3) @ w2c[:3, :3].T + w2c[:3, 3]
    return np.stack([cam.fx * pts[:, 0] / pts[:, 2] + cam.cx, cam.fy * pts[:, 1] / pts[:, 2] + cam.cy], axis=1)


def test_partly_occluded_board_still_localises(lab, renderer):
    """The right third of the only board in view hidden by an occluder: the visible markers still
    give the pose, within 3 sigma of its covariance and 3 cm of the truth (four markers of 0.36 m
    at 3.3 m: ~1 cm across, a few cm along the view), from fewer markers than the whole board."""
    board = next(b for b in lab.markers if b.name == "front_right")
    b2w = pose_to_transform(np.array([7.0, -2.0, 1.7]), 0.0, 0.0, 0.0)  # 3.3 m before it, square on
    img = _frame(renderer, lab, b2w, np.zeros(3))
    loc = _localiser(lab)
    whole = loc.localise(img, t_capture=1.0, prior_body_to_world=b2w, camera_rate_rad_s=np.zeros(3))
    assert whole.found and set(board.ids) <= set(whole.marker_ids)
    uv = _board_polygon(lab, board, b2w)
    x_cut = float(uv[:, 0].min() + 0.714 * (uv[:, 0].max() - uv[:, 0].min()))  # through the gap after column 2
    occluded = img.copy()
    cv2.rectangle(occluded, (int(x_cut), 0), (img.shape[1] - 1, img.shape[0] - 1), 90, -1)  # a person walks in
    fix = loc.localise(occluded, t_capture=1.0, prior_body_to_world=b2w, camera_rate_rad_s=np.zeros(3))
    assert fix.found
    assert 2 <= len(set(fix.marker_ids) & set(board.ids)) < len(board.ids)
    e = _error(fix, b2w, lab.front_camera.camera_to_body)
    assert np.all(np.abs(e) <= 3.0 * np.sqrt(np.diag(fix.covariance)))
    assert np.linalg.norm(fix.body_to_world[:3, 3] - b2w[:3, 3]) < 0.03
    assert abs(matrix_to_euler(fix.body_to_world[:3, :3])[2]) < math.radians(0.5)


def test_board_of_another_dictionary_or_range_is_ignored(lab, renderer):
    """Boards the lab does not list -- one of DICT_5X5_50, one of the lab's dictionary with ids
    beyond its boards' -- are rendered in view but contribute no marker and do not move the pose."""
    extra = (
        MarkerBoardConfig("foreign", "DICT_5X5_50", (2, 2), 0.2, 0.05, 0, (10.5, -0.9, 2.35), 180.0),
        MarkerBoardConfig("stray", "DICT_4X4_100", (2, 2), 0.2, 0.05, 60, (10.5, 1.5, 2.35), 180.0),
    )
    seen_lab = dataclasses.replace(lab, markers=lab.markers + extra)
    b2w = pose_to_transform(np.array([5.0, 0.3, 1.6]), 0.0, 0.0, 0.0)
    with_extra = _frame(Renderer(seen_lab), seen_lab, b2w, np.zeros(3))
    without = _frame(renderer, lab, b2w, np.zeros(3))
    assert np.count_nonzero(with_extra != without) > 2000  # the extra boards are in the picture
    loc = _localiser(lab)
    a = loc.localise(with_extra, t_capture=1.0, prior_body_to_world=b2w, camera_rate_rad_s=np.zeros(3))
    b = loc.localise(without, t_capture=1.0, prior_body_to_world=b2w, camera_rate_rad_s=np.zeros(3))
    assert a.found and b.found
    assert set(a.marker_ids) == set(b.marker_ids)
    assert not set(a.marker_ids) & {60, 61, 62, 63, 0, 1, 2, 3} - set(range(0, 50))
    np.testing.assert_allclose(a.body_to_world[:3, 3], b.body_to_world[:3, 3], atol=2e-3)  # occlusion of wall px only


def test_outlier_marker_is_rejected(lab, renderer):
    """A marker whose corners are 6 px off (a misread, an occluder's edge) is dropped; the pose stays within 1 cm."""
    b2w = pose_to_transform(np.array([4.0, 0.2, 1.5]), 0.0, 0.0, 0.05)
    img = _frame(renderer, lab, b2w, np.zeros(3))
    loc = _localiser(lab)
    det = loc.detect(img)
    assert len(det.ids) >= 8
    bad = det.corners_px.copy()
    bad[2] += np.array([6.0, -4.0])
    corrupted = MarkerDetection(det.ids, bad, det.boards, bad)
    fix = loc.localise_detection(corrupted, t_capture=1.0, prior_body_to_world=b2w, camera_rate_rad_s=np.zeros(3))
    assert fix.found
    assert fix.rejected_ids == (int(det.ids[2]),)
    assert np.linalg.norm(fix.body_to_world[:3, 3] - b2w[:3, 3]) < 0.01


def test_reprojection_check_refuses_an_inconsistent_view(lab, renderer):
    """Corners scattered by 3 px (no rigid pose explains them) give no pose: the reprojection check fails."""
    b2w = pose_to_transform(np.array([4.0, 0.2, 1.5]), 0.0, 0.0, 0.05)
    loc = _localiser(lab)
    det = loc.detect(_frame(renderer, lab, b2w, np.zeros(3)))
    noisy = det.corners_px + np.random.default_rng(3).normal(0.0, 3.0, det.corners_px.shape)
    fix = loc.localise_detection(MarkerDetection(det.ids, noisy, det.boards, noisy), t_capture=1.0)
    assert not fix.found and "reprojection" in fix.reason


def test_prior_attitude_refuses_a_tilted_solution(lab, renderer):
    """A prior whose roll is 15 deg off the view's makes the fix refuse itself (a flip, not a tilt)."""
    b2w = pose_to_transform(np.array([4.0, 0.2, 1.5]), 0.0, 0.0, 0.05)
    img = _frame(renderer, lab, b2w, np.zeros(3))
    wrong = pose_to_transform(np.array([4.0, 0.2, 1.5]), math.radians(15.0), 0.0, 0.05)
    fix = _localiser(lab).localise(img, t_capture=1.0, prior_body_to_world=wrong)
    assert not fix.found and "roll/pitch" in fix.reason


def test_rolling_shutter_is_removed_with_the_rate(lab, renderer):
    """Yawing at 0.6 rad/s the rolling shutter shears the frame by ~5 px; given the rate the pose
    keeps its accuracy (< 1 cm), without it the pose is worse or its covariance wider."""
    b2w = pose_to_transform(np.array([5.0, 0.3, 1.5]), 0.0, 0.0, 0.0)
    rate = np.array([0.0, 0.0, 0.6])
    img = _frame(renderer, lab, b2w, rate)
    loc = _localiser(lab)
    cam_rate = lab.front_camera.camera_to_body[:3, :3].T @ rate
    good = loc.localise(img, t_capture=1.0, prior_body_to_world=b2w, camera_rate_rad_s=cam_rate)
    blind = loc.localise(img, t_capture=1.0, prior_body_to_world=b2w)
    assert good.found
    err_good = np.linalg.norm(good.body_to_world[:3, 3] - b2w[:3, 3])
    assert err_good < 0.01
    assert not blind.found or np.trace(blind.covariance) > 4.0 * np.trace(good.covariance)


def test_distorted_images_localise_with_the_calibrated_lens(lab):
    """With the front camera's plumb-bob distortion rendered (as the emulator does) and the model
    keeping it, the pose is as good as on pinhole frames (within 2 cm)."""
    cam = dataclasses.replace(lab.front_camera, render_distortion=True)
    dlab = dataclasses.replace(lab, front_camera=cam)
    b2w = pose_to_transform(np.array([4.5, 0.5, 1.4]), 0.0, 0.0, 0.1)
    img = Renderer(dlab).render("front", concat(cam.camera_to_body, b2w))
    loc = MarkerLocaliser(lab.markers, CameraModel.from_config(cam, images_are_pinhole=False), cam.camera_to_body,
                          params=MarkerParams.for_camera(cam, video=lab.sim.video))
    fix = loc.localise(img, t_capture=0.0, prior_body_to_world=b2w, camera_rate_rad_s=np.zeros(3))
    assert fix.found and len(fix.marker_ids) >= 8
    assert np.linalg.norm(fix.body_to_world[:3, 3] - b2w[:3, 3]) < 0.02


def test_edge_line_corners_remove_the_corner_subpix_bias():
    """On a blurred synthetic marker (truth known to the pixel), the edge-line corners are within
    0.05 px of the truth, where OpenCV's cornerSubPix refinement is pulled 0.2 px or more into the
    black square."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    side = 60
    marker = cv2.aruco.generateImageMarker(dictionary, 7, side, borderBits=1)
    img = np.full((200, 200), 235, np.uint8)
    x0, y0 = 70, 60
    img[y0:y0 + side, x0:x0 + side] = np.where(marker < 128, 20, 235)
    img = cv2.GaussianBlur(img, (0, 0), 1.2)
    truth = np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]], float) - 0.5
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, p).detectMarkers(img)
    subpix = np.asarray(corners[0]).reshape(4, 2)
    refined, ok = refine_marker_corners(img, subpix[None], cells=6)
    assert ok[0]
    assert np.abs(refined[0] - truth).max() < 0.05
    centre = truth.mean(axis=0)
    inward = np.einsum("ij,ij->i", subpix - truth, (centre - truth) / np.linalg.norm(centre - truth, axis=1)[:, None])
    assert inward.mean() > 0.2


def test_world_source_reads_the_front_camera_only_with_wall_boards(lab):
    """The lab's wall boards give a front-camera localiser and no bottom one; no boards, no source;
    a bottom frame is not localised."""
    source = MarkerWorldSource.from_lab(lab, simulated=True)
    assert source is not None and source.cameras == (CameraId.FRONT,)
    assert MarkerWorldSource.from_lab(load_lab(default_lab_path()), simulated=True) is None
    bottom = Frame(0.0, 0.0, CameraId.BOTTOM, 1, np.zeros((240, 320), np.uint8))
    assert source.localise(bottom) is None


def test_floor_board_gives_the_bottom_camera_a_localiser(lab, renderer):
    """A board on the floor under the drone is read by the bottom camera: pose within 1 cm."""
    floor = MarkerBoardConfig("floor", "DICT_4X4_50", (2, 2), 0.2, 0.05, 0, (1.0, 0.0, 0.0), 0.0, "floor")
    flab = dataclasses.replace(lab, markers=(floor,))
    source = MarkerWorldSource.from_lab(flab, simulated=True)
    assert source.cameras == (CameraId.BOTTOM,)
    b2w = pose_to_transform(np.array([1.05, 0.03, 1.2]), 0.0, 0.0, 0.3)
    img = Renderer(flab).render("bottom", concat(flab.bottom_camera.camera_to_body, b2w))
    fix = source.localise(Frame(1.0, 1.0, CameraId.BOTTOM, 1, img), prior_body_to_world=b2w)
    assert fix is not None and fix.found
    assert np.linalg.norm(fix.body_to_world[:3, 3] - b2w[:3, 3]) < 0.01


def test_fix_as_visual_pose_is_the_camera_pose_in_the_world(flown_views):
    """MarkerFix.visual_pose: the world-frame camera centre and rotation, tracking, map 0."""
    fix = next(f for f, _ in flown_views if f.found)
    vp = fix.visual_pose()
    np.testing.assert_allclose(vp.position_map, fix.camera_to_world[:3, 3])
    np.testing.assert_allclose(vp.camera_to_map, fix.camera_to_world[:3, :3])
    assert vp.tracking and vp.map_id == 0 and vp.source == "marker_board"


def test_params_are_checked():
    """Bad localiser options are refused naming the field."""
    with pytest.raises(ValueError, match="MarkerParams.corner_sigma_px"):
        MarkerParams(corner_sigma_px=0.0)
    with pytest.raises(ValueError, match="MarkerParams.min_markers"):
        MarkerParams(min_markers=0)
    with pytest.raises(ValueError, match="at least one marker board"):
        MarkerLocaliser((), CameraModel.ardrone2_front(), make_transform(np.eye(3), np.zeros(3)))
