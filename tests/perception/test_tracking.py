"""The Fig. 3.9 loop on synthetic frames: detect, track, lose, recover, refuse false detections."""

from __future__ import annotations

import dataclasses
import math
import re
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from labdrone.geometry import invert_transform
from labdrone.perception.homography_pose import (
    homography_from_pose,
    pose_difference,
    pose_from_homography,
    predict_homography,
)
from labdrone.lab import default_lab_path, load_lab
from labdrone.perception.tracking import (
    SIMULATOR_CORNER_SIGMA_PX,
    PlanarTracker,
    TrackerParams,
    TrackMethod,
    TrackStatus,
)


def _noisy(image, rng, sigma=2.0):
    return np.clip(image + rng.normal(0.0, sigma, image.shape), 0, 255).astype(np.uint8)


def _error(result, object_to_camera):
    return pose_difference(result.camera_to_object, invert_transform(object_to_camera))


def test_detect_then_track_with_pose_accuracy(panel, camera, background, synth):
    """First frame detected by template matching, then tracked by ECC; at ~1 m error < 2 cm and < 1 deg."""
    rng = np.random.default_rng(6)
    tracker = PlanarTracker(panel, camera)
    results, errors = [], []
    for i in range(30):
        pose = synth.view_pose(1.3 - 0.01 * i, yaw_deg=8 * math.sin(i / 6), offset=(0.02 * math.sin(i / 5), 0.0))
        image, _ = synth.render(panel, camera, pose, background)
        r = tracker.process(_noisy(image, rng))
        results.append(r)
        errors.append(_error(r, pose))
    assert (results[0].status, results[0].method) == (TrackStatus.DETECTED, TrackMethod.TEMPLATE)
    assert all(r.status is TrackStatus.TRACKED and r.method is TrackMethod.ECC for r in results[1:])
    pos = np.array([e[0] for e in errors])
    ang = np.degrees([e[1] for e in errors])
    assert np.median(pos) < 0.02 and np.median(ang) < 1.0  # the figures at 1 m
    r = results[-1]
    assert r.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(r.covariance) > 0)
    assert r.elapsed_s > 0 and r.corners_px.shape == (4, 2)


def test_loss_when_the_object_leaves_and_redetection_when_it_returns(panel, camera, background, synth):
    """Sliding out of view ends in LOST (never a wrong pose); sliding back gives DETECTED again."""
    rng = np.random.default_rng(7)
    tracker = PlanarTracker(panel, camera)
    offsets = list(np.linspace(0.0, 0.9, 18)) + list(np.linspace(0.9, 0.0, 18))
    statuses = []
    for x in offsets:
        pose = synth.view_pose(1.0, offset=(x, 0.0))
        image, _ = synth.render(panel, camera, pose, background)
        r = tracker.process(_noisy(image, rng))
        statuses.append(r.status)
        if r.found:
            assert _error(r, pose)[0] < 0.05, (x, r.status, r.method)
    assert statuses[:5] == [TrackStatus.DETECTED] + [TrackStatus.TRACKED] * 4
    assert TrackStatus.LOST in statuses[10:24]  # out of view around x > 0.55 m
    first_lost = statuses.index(TrackStatus.LOST)
    back = [i for i, s in enumerate(statuses) if i > first_lost and s is TrackStatus.DETECTED]
    assert back, "re-detection never happened"
    assert statuses[-1] is TrackStatus.TRACKED


def test_pose_jump_is_reported_lost_then_redetected_on_the_next_frame(panel, camera, background, synth):
    """A 40 cm jump in depth: that frame is LOST with "ecc: jump 0.40 m / ..°" (D = 30 cm), the next DETECTED."""
    rng = np.random.default_rng(8)
    tracker = PlanarTracker(panel, camera)
    for d in (1.5, 1.5, 1.5):
        tracker.process(_noisy(synth.render(panel, camera, synth.view_pose(d), background)[0], rng))
    pose = synth.view_pose(1.1)
    r = tracker.process(_noisy(synth.render(panel, camera, pose, background)[0], rng))
    assert r.status is TrackStatus.LOST and r.jumped and r.pose is None, r.reason
    assert re.fullmatch(r"ecc: jump 0\.(39|40|41) m / \d+°", r.reason), r.reason
    assert not tracker.tracking and tracker.counts["jumps"] == 1
    r = tracker.process(_noisy(synth.render(panel, camera, pose, background)[0], rng))
    assert r.status is TrackStatus.DETECTED and not r.jumped, r.reason
    assert _error(r, pose)[0] < 0.03


def test_recovery_after_an_ecc_failure_is_jump_tested_too(panel, camera, background, synth):
    """ECC loses a 40 cm sideways jump; SIFT finds the panel, but 40 cm > D: LOST (jump), then DETECTED."""
    rng = np.random.default_rng(10)
    tracker = PlanarTracker(panel, camera)
    tracker.process(_noisy(synth.render(panel, camera, synth.view_pose(1.0, offset=(-0.1, 0.0)), background)[0], rng))
    pose = synth.view_pose(1.0, offset=(0.3, 0.0))
    image = synth.render(panel, camera, pose, background)[0]
    r = tracker.process(_noisy(image, rng))
    assert r.status is TrackStatus.LOST and r.jumped, r.reason
    assert r.reason.startswith("ecc:") and re.search(r"(sift|template): jump 0\.(39|40|41) m / [01]°$", r.reason), r.reason
    r = tracker.process(_noisy(image, rng))
    assert r.status is TrackStatus.DETECTED, r.reason
    assert _error(r, pose)[0] < 0.02


def test_prediction_keeps_tracking_through_a_fast_motion(panel, camera, background, synth):
    """A 20 cm sideways move at 1 m in one frame: with the predicted homography ECC still tracks."""
    rng = np.random.default_rng(9)
    tracker = PlanarTracker(panel, camera)
    p0 = synth.view_pose(1.0, offset=(-0.1, 0.0))
    tracker.process(_noisy(synth.render(panel, camera, p0, background)[0], rng))
    p1 = synth.view_pose(1.0, offset=(0.1, 0.0))
    # the drone's estimate of the camera motion, 1 cm off: previous camera frame -> current one
    motion = synth.view_pose(1.0, offset=(0.09, 0.005)) @ invert_transform(p0)
    predicted = tracker.predict_homography(motion)
    np.testing.assert_allclose(predicted, homography_from_pose(motion @ tracker_pose(tracker), camera, panel))
    r = tracker.process(_noisy(synth.render(panel, camera, p1, background)[0], rng), predicted_homography=predicted)
    assert (r.status, r.method) == (TrackStatus.TRACKED, TrackMethod.ECC)
    assert _error(r, p1)[0] < 0.02


def tracker_pose(tracker):
    return pose_from_homography(tracker.last_homography, tracker.template, tracker.model).object_to_camera


def test_sift_recovers_near_after_a_loss(panel, camera, background, synth):
    """Tracking at 0.6 m, a frame without the panel (LOST), then the panel rolled 35 deg: recovery near uses SIFT."""
    rng = np.random.default_rng(10)
    tracker = PlanarTracker(panel, camera)
    tracker.process(_noisy(synth.render(panel, camera, synth.view_pose(0.6), background)[0], rng))
    assert tracker.process(_noisy(background, rng)).status is TrackStatus.LOST
    pose = synth.view_pose(0.6, roll_deg=35.0)
    r = tracker.process(_noisy(synth.render(panel, camera, pose, background)[0], rng))
    assert (r.status, r.method) == (TrackStatus.DETECTED, TrackMethod.SIFT), r.reason
    assert r.score >= 8  # the inlier count
    assert _error(r, pose)[0] < 0.02


def test_no_false_detection_on_clutter(panel, camera, synth):
    """Cluttered frames without the panel: every result is LOST (150 such frames: 0 false, see the benchmark)."""
    tracker = PlanarTracker(panel, camera)
    results = [tracker.process(synth.draw_background(np.random.default_rng(700 + k))) for k in range(12)]
    assert all(r.status is TrackStatus.LOST and r.pose is None and r.homography is None for r in results)
    assert all(r.reason for r in results)


def _tracking(panel, camera, background, synth, rng):
    """A tracker locked on the panel at 1 m, and that frame's image."""
    tracker = PlanarTracker(panel, camera)
    image = _noisy(synth.render(panel, camera, synth.view_pose(1.0), background)[0], rng)
    assert tracker.process(image).found
    return tracker, image


def test_bad_frames_are_lost_with_a_fault_and_keep_the_track(panel, camera, background, synth):
    """Wrong size, empty, float, None images: LOST with the fault named and counted, never an exception;
    the track survives them (the next good frame is TRACKED)."""
    tracker, image = _tracking(panel, camera, background, synth, np.random.default_rng(12))
    bad = [np.zeros((240, 320), np.uint8), np.zeros((0, 0), np.uint8), image.astype(np.float32), None]
    results = [tracker.process(b) for b in bad]
    assert all(r.status is TrackStatus.LOST and r.pose is None for r in results)
    assert all(r.fault.startswith("image:") and r.reason.startswith("bad image:") for r in results)
    assert "320x240" in results[0].fault and "640x360" in results[0].fault
    assert "float32" in results[2].fault
    assert tracker.counts["bad_image"] == 4 and tracker.counts["lost"] == 4
    r = tracker.process(image)
    assert (r.status, r.fault) == (TrackStatus.TRACKED, "")


def test_bad_predicted_homography_is_ignored_and_counted(panel, camera, background, synth):
    """A NaN or singular predicted homography: tracking continues from the last homography, fault named."""
    tracker, image = _tracking(panel, camera, background, synth, np.random.default_rng(13))
    nan = np.full((3, 3), np.nan)
    singular = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]])
    for h in (nan, singular, np.eye(2)):
        r = tracker.process(image, predicted_homography=h)
        assert r.status is TrackStatus.TRACKED and r.fault.startswith("prediction ignored:"), (r.reason, r.fault)
    assert tracker.counts["bad_prediction"] == 3


def test_predict_homography_validates_the_motion(panel, camera, background, synth):
    """predict_homography raises on a NaN, non-rigid or misshaped motion; the tracker's returns None and counts."""
    tracker, image = _tracking(panel, camera, background, synth, np.random.default_rng(14))
    o2c = synth.view_pose(1.0)
    for motion, what in ((np.full((4, 4), np.nan), "finite"), (2.0 * np.eye(4), "rotation"), (np.eye(3), "shape")):
        with pytest.raises(ValueError, match=what):
            predict_homography(o2c, motion, camera, panel)
    behind = np.eye(4)
    behind[2, 3] = -2.0  # the camera moved 2 m forward, past the object
    with pytest.raises(ValueError, match="depth"):
        predict_homography(o2c, behind, camera, panel)
    assert tracker.predict_homography(np.full((4, 4), np.nan)) is None
    assert tracker.counts["bad_prediction"] == 1
    r = tracker.process(image)
    assert r.status is TrackStatus.TRACKED and r.fault.startswith("prediction:")


def test_numerical_failure_inside_opencv_is_a_lost_frame(panel, camera, background, synth, monkeypatch):
    """A cv2.error raised while processing a frame gives LOST with a 'numerical' fault, not an exception."""
    tracker, image = _tracking(panel, camera, background, synth, np.random.default_rng(15))

    def failing_align(*args, **kwargs):
        raise cv2.error("OpenCV(5.1) error: (-7:Iterations do not converge)")

    monkeypatch.setattr(tracker.ecc, "align", failing_align)
    r = tracker.process(image)
    assert r.status is TrackStatus.LOST and r.fault.startswith("numerical: error:"), r.fault
    assert tracker.counts["numerical"] == 1


def test_non_finite_predicted_distance_is_ignored(panel, camera, background, synth):
    """predicted_distance = inf, NaN, 0 or -1 is no hint: the panel at 1.3 m is found by template matching
    (tried first without a hint; inf used to narrow the search to 4.5 m, -1 to count as near: SIFT first)."""
    rng = np.random.default_rng(16)
    pose = synth.view_pose(1.3)
    image = _noisy(synth.render(panel, camera, pose, background)[0], rng)
    for d in (math.inf, math.nan, 0.0, -1.0):
        r = PlanarTracker(panel, camera).process(image, predicted_distance=d)
        assert (r.status, r.method) == (TrackStatus.DETECTED, TrackMethod.TEMPLATE), (d, r.method, r.reason)
        assert _error(r, pose)[0] < 0.03


def test_tracker_params_for_a_camera_of_the_lab():
    """for_camera: the simulator's video gives the calibrated corner noise and the readout time; a field on
    the camera config wins; invalid values are refused with the field named."""
    lab = load_lab(default_lab_path())
    p = TrackerParams.for_camera(lab.front_camera, video=lab.sim.video)
    assert (p.corner_sigma_px, p.rolling_shutter_s) == (
        SIMULATOR_CORNER_SIGMA_PX, lab.sim.video.rolling_shutter_s)
    assert TrackerParams.for_camera(lab.front_camera) == TrackerParams()  # a real camera: the defaults
    assert TrackerParams.for_camera(SimpleNamespace(corner_sigma_px=0.3), video=lab.sim.video).corner_sigma_px == 0.3
    assert TrackerParams.for_camera(lab.front_camera, jump_distance_m=0.2).jump_distance_m == 0.2
    with pytest.raises(ValueError, match="corner_sigma_px"):
        TrackerParams(corner_sigma_px=0.0)
    with pytest.raises(ValueError, match="rolling_shutter_s"):
        TrackerParams(rolling_shutter_s=-0.01)


def test_camera_rate_removes_the_rolling_shutter_shear(panel, camera, background, synth):
    """A frame sheared as a rolling shutter turning at 0.5 rad/s: with the rate given the pose error is the
    unsheared one; a NaN rate is ignored, named as a fault and counted."""
    rng = np.random.default_rng(17)
    params = TrackerParams(rolling_shutter_s=0.03)
    pose = synth.view_pose(1.0, offset=(0.0, 0.12))  # the panel below the middle row: the shear moves it
    image = _noisy(synth.render(panel, camera, pose, background)[0], rng)
    omega = np.array([0.0, 0.5, 0.0])
    a = camera.rolling_shutter_map(omega, 0.03)
    sheared = cv2.warpAffine(image, a[:2], camera.size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    err = {}
    for name, rate in (("none", None), ("rate", omega)):
        r = PlanarTracker(panel, camera, params=params).process(sheared, camera_rate_rad_s=rate)
        assert r.found, r.reason
        err[name] = _error(r, pose)
    assert err["rate"][0] < 0.005 and err["rate"][0] < 0.3 * err["none"][0], err  # measured 0.1 cm vs 1.4 cm
    tracker = PlanarTracker(panel, camera, params=params)
    r = tracker.process(sheared, camera_rate_rad_s=np.array([np.nan, 0.0, 0.0]))
    assert r.found and r.fault.startswith("rate ignored:") and tracker.counts["bad_rate"] == 1


def test_covariance_grows_with_the_residual_of_a_corrupted_frame(panel, camera, background, synth):
    """A frame whose lower third is a corrupted H.264 slice: correlation drops, the corner noise grows as
    sqrt((1 - rho^2) / (1 - 0.98^2)), so the frame's NEES drops by that factor (it stays an outlier:
    measured 804 -> 212; the covariance is widened, not made right, by the residual)."""
    from labdrone.drone.sim.camera import CameraPipeline

    rng = np.random.default_rng(18)
    params = TrackerParams(corner_sigma_px=SIMULATOR_CORNER_SIGMA_PX)
    pose = synth.view_pose(1.0)
    clean = _noisy(synth.render(panel, camera, pose, background)[0], rng)
    corrupted = CameraPipeline._corrupt(clean, 160, 24)  # the simulator's slice loss over the panel's lower third
    out = {}
    for name, p in (("scaled", params), ("unscaled", dataclasses.replace(params, clean_correlation=1e-6))):
        tracker = PlanarTracker(panel, camera, params=p)
        assert tracker.process(clean).found
        r = tracker.process(corrupted)
        assert r.status is TrackStatus.TRACKED, r.reason
        est = r.camera_to_object
        truth = invert_transform(pose)
        e = np.concatenate([truth[:3, 3] - est[:3, 3], cv2.Rodrigues(truth[:3, :3] @ est[:3, :3].T)[0].ravel()])
        out[name] = (r, float(e @ np.linalg.solve(r.covariance, e)))
    r, nees = out["scaled"]
    print(f"\ncorrupted slice: correlation {r.correlation:.3f}, NEES {out['unscaled'][1]:.0f} -> {nees:.0f}")
    assert r.correlation < 0.95  # the slice is not explained by the template
    ratio = (1.0 - r.correlation**2) / (1.0 - 0.98**2)
    np.testing.assert_allclose(np.trace(r.covariance) / np.trace(out["unscaled"][0].covariance), ratio, rtol=1e-6)
    assert nees < out["unscaled"][1] / 3.0
