"""Head pose by PnP (thesis §4.4.4): angle convention, Table 4.1 on synthetic projections, checks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labdrone.geometry import rotation_angle, transform_points
from labdrone.perception.camera import CameraModel
from labdrone.perception.faces.head_pose import (
    HeadPoseEstimator,
    PoseMethod,
    PoseParams,
    head_to_camera_from_angles,
    line_of_sight_rotation,
    pose_angles,
    refine_lm,
    solve_epnp,
)
from labdrone.perception.faces.model import FaceModel

RANGES_DEG = {"yaw": 40.0, "pitch": 25.0, "roll": 15.0}


def test_angles_round_trip_and_frontal_is_zero():
    """`head_to_camera_from_angles` and `pose_angles` invert each other; a head on the optical axis
    looking at the camera has the identity rotation."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        ang = np.radians(rng.uniform([-80, -60, -40], [80, 60, 40]))
        t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.4, 2.0)])
        np.testing.assert_allclose(pose_angles(head_to_camera_from_angles(*ang, t)), ang, atol=1e-9)
    np.testing.assert_allclose(head_to_camera_from_angles(0.0, 0.0, 0.0, [0.0, 0.0, 0.7])[:3, :3], np.eye(3), atol=1e-15)


def test_angle_signs_follow_the_documented_convention(webcam, synth):
    """yaw > 0 moves the nose tip to the image right, pitch > 0 down, roll > 0 lowers the image-left eye."""
    nose, eyes = synth.mean68_head()[[30]], synth.mean68_head()[[36, 45]]
    at = np.array([0.0, 0.0, 0.7])
    c0 = synth.project(nose, head_to_camera_from_angles(0, 0, 0, at), webcam)[0]
    assert synth.project(nose, head_to_camera_from_angles(0.3, 0, 0, at), webcam)[0, 0] > c0[0] + 5
    assert synth.project(nose, head_to_camera_from_angles(0, 0.3, 0, at), webcam)[0, 1] > c0[1] + 5
    e = synth.project(eyes, head_to_camera_from_angles(0, 0, 0.3, at), webcam)
    assert e[0, 1] > e[1, 1] + 5


def test_facing_the_camera_off_axis_is_zero_yaw_and_pitch(webcam, synth):
    """A head off the optical axis that looks at the camera centre reads yaw = pitch = 0: the nose
    tip, the eye midpoint and the camera centre are aligned."""
    t = np.array([0.25, -0.15, 0.8])
    h2c = head_to_camera_from_angles(0.0, 0.0, 0.0, t)
    forward = -h2c[:3, 2]  # out of the face
    assert np.degrees(math.acos(float(forward @ (-t / np.linalg.norm(t))))) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(line_of_sight_rotation(t)[:, 2], t / np.linalg.norm(t), atol=1e-15)


def test_refine_lm_really_refines():
    """OpenCV's LM works in place only on (3, 1) float64 vectors; `refine_lm` from a 3-degree,
    2-cm-off start lands on the exact pose of noise-free points (a silent no-op would not)."""
    model = FaceModel.mean68()
    k = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    truth = head_to_camera_from_angles(0.3, -0.2, 0.1, [0.05, 0.02, 0.7])
    x = transform_points(truth, model.points)
    px = (x[:, :2] / x[:, 2:3]) * 600.0 + [319.5, 239.5]
    rvec0 = cv2.Rodrigues(truth[:3, :3] @ cv2.Rodrigues(np.radians([2.0, -2.0, 1.0]))[0])[0].reshape(3)
    out = refine_lm(model.points, px, k, rvec0, truth[:3, 3] + 0.02, iterations=5)
    assert out is not None
    assert rotation_angle(cv2.Rodrigues(out[0])[0].T @ truth[:3, :3]) < 1e-6
    np.testing.assert_allclose(out[1].ravel(), truth[:3, 3], atol=1e-7)
    assert solve_epnp(model.points, px, k) is not None


def _sequences(rng: np.random.Generator, n_seq: int, n_frames: int) -> list[list[np.ndarray]]:
    """Head trajectories within the test ranges: from one random pose to another in ``n_frames``
    frames at 30 Hz (up to 80 degrees/s of yaw), the face kept inside a 640x480 image."""
    lim = np.radians([RANGES_DEG["yaw"], RANGES_DEG["pitch"], RANGES_DEG["roll"]])
    seqs = []
    for _ in range(n_seq):
        ends = []
        for _ in range(2):
            z = rng.uniform(0.5, 1.0)
            ends.append(np.concatenate([rng.uniform(-lim, lim), [rng.uniform(-0.12, 0.12) * z, rng.uniform(-0.08, 0.08) * z, z]]))
        a, b = ends
        seqs.append([head_to_camera_from_angles(*(x := a + (b - a) * k / (n_frames - 1))[:3], x[3:]) for k in range(n_frames)])
    return seqs


def _errors(estimator: HeadPoseEstimator, seqs, webcam, synth, rng, *, reset_each_frame: bool):
    model = estimator.model
    errs, methods = [], []
    shape = synth.mean68_head()
    for seq in seqs:
        estimator.reset()
        for truth in seq:
            if reset_each_frame:
                estimator.reset()
            lm = synth.project(shape, truth, webcam, rng=rng, sigma_px=1.0)
            pose = estimator.estimate(lm)
            assert pose is not None, estimator.last_failure
            methods.append(pose.method)
            e_ang = np.abs(np.array(pose_angles(pose.head_to_camera)) - np.array(pose_angles(truth)))
            errs.append(np.concatenate([np.degrees(e_ang), 1e3 * np.abs(pose.translation - truth[:3, 3])]))
    assert model is estimator.model
    return np.mean(errs, axis=0), methods


def test_table_4_1_on_synthetic_projections(webcam, synth):
    """Mean errors on 40 seeded trajectories (yaw +-40, pitch +-25, roll +-15 deg, 0.5-1.0 m), 1 px
    landmark noise, 640x480, f = 600 px: EPnP alone and LM tracking both within 2.5 deg of yaw and
    1.5 deg of pitch (the thesis' NLM on UPNA: 2.28 and 1.45), and tracking no worse than EPnP.

    Measured here: EPnP 0.6 / 0.6 / 0.3 deg, LM tracking 0.6 / 0.55 / 0.25 deg (yaw / pitch / roll).
    The bound on "no worse" allows 10 % for the sampling noise of 1200 frames.
    """
    seqs = _sequences(np.random.default_rng(2024), 40, 30)
    model = FaceModel.mean68()
    rows = {}
    for name, params, reset in (("EPnP", PoseParams(track=False, refine_epnp=False), True),
                                ("EPnP + LM", PoseParams(track=False), True),
                                ("LM tracking", PoseParams(), False)):
        rows[name] = _errors(HeadPoseEstimator(model, webcam, params=params), seqs, webcam, synth,
                             np.random.default_rng(7), reset_each_frame=reset)
    print("\nTable 4.1 (synthetic, mean68 model, 1 px noise): mean |error|")
    print(f"{'method':12s} {'yaw':>6s} {'pitch':>6s} {'roll':>6s} {'tx mm':>6s} {'ty mm':>6s} {'tz mm':>6s}")
    for name, (e, _) in rows.items():
        print(f"{name:12s} " + " ".join(f"{v:6.2f}" for v in e))
    for name, (e, _) in rows.items():
        assert e[0] <= 2.5 and e[1] <= 1.5, name
    epnp, lm = rows["EPnP"][0], rows["LM tracking"][0]
    assert lm[0] <= 1.1 * epnp[0] and lm[1] <= 1.1 * epnp[1]
    methods = rows["LM tracking"][1]
    assert methods.count(PoseMethod.LM) >= 0.95 * (len(methods) - len(seqs))  # tracking, not re-solving
    assert set(rows["EPnP"][1]) == {PoseMethod.EPNP}


def test_candide_model_meets_the_same_bounds_on_its_own_projections(webcam):
    """CANDIDE-3's 37 non-contour points, projected with 1 px noise: LM tracking within the same
    2.5 / 1.5 degree bounds (fewer points than the mean model's 51: slightly larger errors)."""
    model = FaceModel.candide3()
    rng = np.random.default_rng(11)
    est = HeadPoseEstimator(model, webcam)
    errs = []
    for seq in _sequences(np.random.default_rng(5), 20, 30):
        est.reset()
        for truth in seq:
            px = webcam.project(transform_points(truth, model.points)) + rng.normal(0.0, 1.0, (model.n_points, 2))
            lm = np.zeros((68, 2))
            lm[model.landmark_indices] = px
            pose = est.estimate(lm)
            errs.append(np.degrees(np.abs(np.array(pose_angles(pose.head_to_camera)) - pose_angles(truth))))
    e = np.mean(errs, axis=0)
    assert e[0] <= 2.5 and e[1] <= 1.5


def test_distorted_landmarks_are_undistorted_before_pnp(synth):
    """With a strongly distorted webcam (AR.Drone-like k1 = -0.5), noise-free distorted landmarks
    give the exact pose (1e-3 deg; without undistortion the error is degrees)."""
    cam = CameraModel(640, 480, 600.0, 600.0, 319.5, 239.5, np.array([-0.5, 0.27, 0.0, 0.0, 0.0]), name="fisheye")
    truth = head_to_camera_from_angles(0.4, -0.2, 0.1, [0.12, 0.06, 0.6])
    lm = synth.project(synth.mean68_head(), truth, cam)
    pose = HeadPoseEstimator(FaceModel.mean68(), cam).estimate(lm)
    assert rotation_angle(pose.rotation.T @ truth[:3, :3]) < math.radians(1e-3)
    np.testing.assert_allclose(pose.translation, truth[:3, 3], atol=1e-6)
    naive = HeadPoseEstimator(FaceModel.mean68(), cam.without_distortion()).estimate(lm)
    assert naive is None or rotation_angle(naive.rotation.T @ truth[:3, :3]) > math.radians(1.0)


def test_a_jump_falls_back_to_epnp(webcam, synth):
    """Tracking from a pose 60 degrees away: the LM result fails the jump check (or converges
    elsewhere) and the frame is re-solved by EPnP + LM, accurately."""
    est = HeadPoseEstimator(FaceModel.mean68(), webcam)
    rng = np.random.default_rng(3)
    first = synth.landmarks_at(math.radians(-30), 0.0, 0.0, [0.0, 0.0, 0.7], webcam, rng=rng, sigma_px=1.0)
    assert est.estimate(first).method is PoseMethod.EPNP_LM
    truth = head_to_camera_from_angles(math.radians(30), math.radians(10), 0.0, [0.05, 0.0, 0.8])
    pose = est.estimate(synth.project(synth.mean68_head(), truth, webcam, rng=rng, sigma_px=1.0))
    assert pose.method is PoseMethod.EPNP_LM
    assert rotation_angle(pose.rotation.T @ truth[:3, :3]) < math.radians(2.0)


def test_implausible_landmarks_give_no_pose_and_a_reason(webcam, synth):
    """Scrambled landmarks (not a face) and a face 8 m away give None, the reason, and a reset track."""
    est = HeadPoseEstimator(FaceModel.mean68(), webcam)
    good = synth.landmarks_at(0.1, 0.0, 0.0, [0.0, 0.0, 0.7], webcam)
    assert est.estimate(good) is not None and est.tracking
    scrambled = good[np.random.default_rng(0).permutation(68)]
    assert est.estimate(scrambled) is None
    assert "reprojection RMS" in est.last_failure and not est.tracking
    far = synth.landmarks_at(0.0, 0.0, 0.0, [0.0, 0.0, 8.0], webcam)
    assert est.estimate(far) is None and "outside 0.15-5.0 m" in est.last_failure
    with pytest.raises(ValueError, match="landmarks_px must be an"):
        est.estimate(np.zeros((68, 3)))
