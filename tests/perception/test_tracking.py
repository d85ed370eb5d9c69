"""The Fig. 3.9 loop on synthetic frames: detect, track, lose, recover, refuse false detections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.estimation.frames import invert_transform
from labdrone.perception.homography_pose import homography_from_pose, pose_difference, pose_from_homography
from labdrone.perception.tracking import PlanarTracker, TrackMethod, TrackStatus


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


def test_pose_jump_declares_loss_and_recovers_in_the_same_frame(panel, camera, background, synth):
    """A 40 cm jump in depth between frames: the ECC pose is rejected (D = 30 cm) and recovery detects."""
    rng = np.random.default_rng(8)
    tracker = PlanarTracker(panel, camera)
    for d in (1.5, 1.5, 1.5):
        tracker.process(_noisy(synth.render(panel, camera, synth.view_pose(d), background)[0], rng))
    pose = synth.view_pose(1.1)
    r = tracker.process(_noisy(synth.render(panel, camera, pose, background)[0], rng))
    assert r.status is TrackStatus.DETECTED, r.reason
    assert r.reason.startswith("ecc:")
    assert _error(r, pose)[0] < 0.03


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
    """Tracking at 0.6 m, then a 35 deg roll breaks ECC: recovery near uses SIFT."""
    rng = np.random.default_rng(10)
    tracker = PlanarTracker(panel, camera)
    tracker.process(_noisy(synth.render(panel, camera, synth.view_pose(0.6), background)[0], rng))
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


def test_wrong_image_size_is_refused(panel, camera):
    """An image that is not the camera's size raises ValueError naming both sizes."""
    with pytest.raises(ValueError, match="320x240.*640x360"):
        PlanarTracker(panel, camera).process(np.zeros((240, 320), np.uint8))
