"""The real dlib detector and predictor on a real face (scikit-image's astronaut), tracking, and
bad input: no face, two faces, black frame, tiny image, wrong dtype."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from skimage.data import coins

from labdrone.geometry import rot_z, rotation_angle
from labdrone.perception.faces.detector import FaceBox
from labdrone.perception.faces.head_pose import HeadPoseEstimator, PoseParams
from labdrone.perception.faces.model import FaceModel
from labdrone.perception.faces.pipeline import FacePipeline, FacePipelineParams
from labdrone.perception.faces.shape_fit import adapt_shape
from labdrone.perception.faces.tracker import FaceSearch, FaceTracker, FaceTrackerParams

# dlib index -> its mirror image (the subject's right <-> left)
MIRROR = np.array(list(range(16, -1, -1)) + list(range(26, 16, -1)) + [27, 28, 29, 30, 35, 34, 33, 32, 31]
                  + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40] + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55]
                  + [64, 63, 62, 61, 60, 67, 66, 65])
FACE_IN_ASTRONAUT = (222.5, 126.5)  # centre of dlib's box on the 512x512 image


def _canvas(face_img: np.ndarray, centre: tuple[float, float], *, size=(640, 480), grey=60) -> np.ndarray:
    """A size[0] x size[1] frame with the astronaut pasted so that her face centre is at ``centre``."""
    w, h = size
    out = np.full((h, w, 3), grey, np.uint8)
    m = np.float32([[1, 0, centre[0] - FACE_IN_ASTRONAUT[0]], [0, 1, centre[1] - FACE_IN_ASTRONAUT[1]]])
    mask = cv2.warpAffine(np.full(face_img.shape[:2], 255, np.uint8), m, size)
    warped = cv2.warpAffine(face_img, m, size)
    out[mask > 0] = warped[mask > 0]
    return out


@pytest.fixture
def tracker(detector, predictor) -> FaceTracker:
    return FaceTracker(detector, predictor, params=FaceTrackerParams(detect_every=1))


def test_one_face_with_plausible_landmarks(detector, predictor, astronaut_bgr):
    """One face, about 87 px wide, where she is; eyes above the nose above the mouth, outer eye
    corners 55-70 px apart, mouth corners between the eyes' outer corners, brows above the eyes."""
    boxes = detector.detect(astronaut_bgr)
    assert len(boxes) == 1 and boxes[0].score > 0.5
    b = boxes[0]
    assert 70 < b.width < 110
    np.testing.assert_allclose(b.centre, FACE_IN_ASTRONAUT, atol=10)
    lm = predictor.predict(astronaut_bgr, b)
    assert lm.shape == (68, 2)
    eye_y, nose_y, mouth_y = lm[36:48, 1].mean(), lm[30, 1], lm[48:68, 1].mean()
    assert lm[17:27, 1].mean() < eye_y < nose_y < mouth_y < lm[8, 1]
    assert 55 < np.linalg.norm(lm[45] - lm[36]) < 70
    assert lm[36, 0] < lm[48, 0] < lm[54, 0] < lm[45, 0]
    assert np.all((lm[17:] >= [b.left - 5, b.top - 5]) & (lm[17:] <= [b.right + 5, b.bottom + 25]))


def test_grey_bgr_and_bgra_give_the_same_landmarks(predictor, astronaut_bgr):
    """The predictor takes grayscale, BGR and BGRA images alike (gray conversion inside)."""
    box = FaceBox(179, 83, 266, 170)
    gray = cv2.cvtColor(astronaut_bgr, cv2.COLOR_BGR2GRAY)
    bgra = cv2.cvtColor(astronaut_bgr, cv2.COLOR_BGR2BGRA)
    a = predictor.predict(astronaut_bgr, box)
    np.testing.assert_array_equal(predictor.predict(gray, box), a)
    np.testing.assert_array_equal(predictor.predict(bgra, box), a)


def test_pose_of_the_astronaut_is_roughly_frontal(webcam, detector, predictor, astronaut_bgr):
    """Generic mean model: yaw and roll within 10 deg of frontal; pitch within 35 deg, since her
    pitch is confounded with her face proportions (and her open smile): the mean model reads about
    +18 deg, inside the 13.8 deg mean pitch error published for dlib + PnP on BIWI. Taking this
    frame as neutral (eq. 4.3) makes it nearly frontal: |yaw| < 1.5 deg, |pitch| < 5 deg (one frame
    does not outweigh the shape prior entirely; measured 3.9 deg), at half the reprojection error."""
    frame = _canvas(astronaut_bgr, (319.5, 239.5))
    box = detector.detect(frame)[0]
    lm = predictor.predict(frame, box)
    pose = HeadPoseEstimator(FaceModel.mean68(), webcam).estimate(lm)
    assert pose is not None
    assert abs(math.degrees(pose.yaw)) < 10 and abs(math.degrees(pose.roll)) < 10
    assert abs(math.degrees(pose.pitch)) < 35
    assert 0.5 < pose.distance < 1.3  # her outer eye corners are 60 px apart at f = 600 px: ~0.9 m
    fit = adapt_shape(FaceModel.mean68(), [lm], webcam)
    adapted = HeadPoseEstimator(fit.model, webcam, params=PoseParams(track=False)).estimate(lm)
    assert abs(math.degrees(adapted.yaw)) < 1.5 and abs(math.degrees(adapted.pitch)) < 5.0
    assert adapted.reprojection_rms_px < 0.5 * pose.reprojection_rms_px


def test_rotating_the_image_rolls_the_head(webcam, tracker, astronaut_bgr):
    """Turning the whole image by 12 deg about the principal point is a rotation of the camera about
    its optical axis: the head rotation changes by exactly that (oracle). Through the real detector,
    predictor and PnP the rotation about the optical axis is found within 1 deg and the whole
    rotation within 3 deg (measured 2.3: the landmarks of a turned face shift a little in pitch)."""
    frame = _canvas(astronaut_bgr, (330.0, 250.0))
    est = HeadPoseEstimator(FaceModel.mean68(), webcam, params=PoseParams(track=False))
    r0 = est.estimate(tracker.process(frame).landmarks).rotation
    angle = 12.0
    m = cv2.getRotationMatrix2D((webcam.cx, webcam.cy), angle, 1.0)  # counter-clockwise on screen
    turned = cv2.warpAffine(frame, m, webcam.size, borderValue=(60, 60, 60))
    tracker.reset()
    r1 = est.estimate(tracker.process(turned).landmarks).rotation
    expected = rot_z(math.radians(-angle)) @ r0  # y down: counter-clockwise on screen is -z
    assert rotation_angle(r1.T @ expected) < math.radians(3.0)
    in_plane = math.atan2(r1[1, 0], r1[0, 0]) - math.atan2(r0[1, 0], r0[0, 0])  # turn of the head's x axis
    assert math.degrees(in_plane) == pytest.approx(-angle, abs=1.0)


def test_shifted_copies_are_tracked_through_the_roi(tracker, astronaut_bgr):
    """The face moving 6 px per frame: every frame after the first is found by detection near the
    last face, and the landmarks move with the image (median error below 1.5 px)."""
    first = None
    for k in range(10):
        centre = (260.0 + 6 * k, 220.0 + 3 * k)
        obs = tracker.process(_canvas(astronaut_bgr, centre))
        assert obs.found
        assert obs.search is (FaceSearch.FULL if k == 0 else FaceSearch.ROI)
        if first is None:
            first = obs.landmarks - centre
        else:
            assert np.median(np.linalg.norm(obs.landmarks - centre - first, axis=1)) < 1.5


def test_landmark_prediction_path_follows_and_verifies(detector, predictor, astronaut_bgr):
    """With detect_every = 3 the frames between detections are landmarked from the predicted box;
    the landmarks still follow the moving face (median error below 2 px)."""
    tr = FaceTracker(detector, predictor, params=FaceTrackerParams(detect_every=3))
    searches, first = [], None
    for k in range(12):
        centre = (250.0 + 5 * k, 230.0 - 2 * k)
        obs = tr.process(_canvas(astronaut_bgr, centre))
        assert obs.found
        searches.append(obs.search)
        if first is None:
            first = obs.landmarks - centre
        else:
            assert np.median(np.linalg.norm(obs.landmarks - centre - first, axis=1)) < 2.0
    assert searches[0] is FaceSearch.FULL
    assert searches.count(FaceSearch.LANDMARKS) >= 6 and FaceSearch.ROI in searches


def test_a_mirrored_face_gives_mirrored_landmarks_and_pose(webcam, tracker, astronaut_bgr):
    """The image flipped left-right (face kept centred): found by the ROI search, its landmarks are
    the mirror of the original's (median 2 px), yaw and roll change sign and pitch stays (2 deg)."""
    centre = (319.5, 240.0)
    frame = _canvas(astronaut_bgr, centre)
    flipped = np.ascontiguousarray(frame[:, ::-1])
    est = HeadPoseEstimator(FaceModel.mean68(), webcam, params=PoseParams(track=False))
    a = tracker.process(frame)
    b = tracker.process(flipped)
    assert b.found and b.search is FaceSearch.ROI
    mirrored = a.landmarks[MIRROR] * [-1, 1] + [webcam.width - 1, 0]
    assert np.median(np.linalg.norm(b.landmarks - mirrored, axis=1)) < 2.0
    pa, pb = est.estimate(a.landmarks), est.estimate(b.landmarks)
    assert math.degrees(abs(pa.yaw + pb.yaw)) < 2.0
    assert math.degrees(abs(pa.roll + pb.roll)) < 2.0
    assert math.degrees(abs(pa.pitch - pb.pitch)) < 2.0


def test_pipeline_on_a_still_real_face(webcam, detector, predictor, astronaut_bgr):
    """4 s of the astronaut still, 2 grey levels of noise: the baseline is ready after 3 s, then
    the pose reads her as facing the camera (yaw, pitch within 4 deg: the neutral head is the zero),
    no AU4 or smile fires, and the head speed stays at the noise floor of integer landmarks at 0.9 m
    (0.5 s window: measured up to 0.6 cm/s and 0.04 rad/s; bounds 3 cm/s and 0.1 rad/s)."""
    rng = np.random.default_rng(0)
    frame = _canvas(astronaut_bgr, (330.0, 250.0))
    pipe = FacePipeline(webcam, detector=detector, predictor=predictor)
    after = []
    for k in range(120):
        noisy = np.clip(frame + rng.normal(0.0, 2.0, frame.shape), 0, 255).astype(np.uint8)
        c = pipe.process(noisy, k / 30.0)
        assert c.face_found and c.pose is not None and c.landmarks.shape == (68, 2)
        if c.baseline_ready and k / 30.0 > 3.1:
            after.append(c)
    assert len(after) > 20 and pipe.model.is_adapted
    assert not any(c.au4 or c.smile for c in after)
    assert all(abs(math.degrees(c.pose.yaw)) < 4 and abs(math.degrees(c.pose.pitch)) < 4 for c in after)
    speeds = [(c.translation_speed, c.rotation_speed) for c in after if math.isfinite(c.rotation_speed)]
    assert len(speeds) > 0.5 * len(after)  # nan only while the window refills after the model switch
    v_t, v_r = np.max(speeds, axis=0)
    print(f"\nstill face: max head speed {100 * v_t:.1f} cm/s, {v_r:.3f} rad/s")
    assert v_t < 0.03 and v_r < 0.1


# ------------------------------------------------------------------------------ bad input
def test_no_face_and_black_frames_are_results_not_errors(webcam, detector, predictor, astronaut_bgr):
    """Coins (no face) and a black frame give face_found False with the reason; after a loss the
    next frame with a face is found again by a full-frame search."""
    pipe = FacePipeline(webcam, detector=detector, predictor=predictor)
    no_face = cv2.resize(coins(), webcam.size)
    for k, img in enumerate((no_face, np.zeros((480, 640), np.uint8))):
        c = pipe.process(img, 0.1 * k)
        assert not c.face_found and c.pose is None and c.landmarks is None
        assert "no face in the 640x480 frame" in c.reason and c.faces_seen == 0
    c = pipe.process(_canvas(astronaut_bgr, (320.0, 240.0)), 0.3)
    assert c.face_found and c.search is FaceSearch.FULL and c.pose is not None
    c = pipe.process(np.zeros((480, 640, 3), np.uint8), 0.4)
    assert not c.face_found and math.isnan(c.rotation_speed)
    c = pipe.process(_canvas(astronaut_bgr, (320.0, 240.0)), 0.5)
    assert c.face_found and c.search is FaceSearch.FULL


def test_two_faces_take_the_largest_then_stay_on_it(detector, predictor, astronaut_bgr):
    """Two astronauts side by side (the left one 20 % larger): both are seen and the larger is taken
    at start; tracking stays on it; after a loss, the re-detection takes the face nearest the lost
    one even when the other is now the larger."""
    big = cv2.resize(astronaut_bgr, None, fx=1.2, fy=1.2, interpolation=cv2.INTER_LINEAR)
    n = big.shape[1]
    pair = np.full((n, n + 512, 3), 60, np.uint8)
    pair[:, :n] = big
    pair[:512, n:] = astronaut_bgr
    boxes = detector.detect(pair)
    assert len(boxes) == 2
    tr = FaceTracker(detector, predictor, params=FaceTrackerParams(detect_every=1))
    obs = tr.process(pair)
    assert obs.found and obs.faces_seen == 2 and obs.search is FaceSearch.FULL
    assert obs.box.centre[0] < n and obs.box.width == pytest.approx(max(b.width for b in boxes))
    obs = tr.process(np.roll(pair, 5, axis=1))
    assert obs.found and obs.search is FaceSearch.ROI and obs.box.centre[0] < n
    assert not tr.process(np.zeros_like(pair)).found  # lost
    swapped = np.full_like(pair, 60)
    swapped[:512, :512] = astronaut_bgr
    swapped[:, 512:512 + n] = big
    obs = tr.process(swapped)
    assert obs.found and obs.faces_seen == 2 and obs.box.centre[0] < 512
    tr.reset()
    assert tr.process(swapped).box.centre[0] > 512  # no track to prefer: the largest


def test_tiny_and_wrong_dtype_images(webcam, detector, predictor):
    """A 1x1 image and a float image raise ValueError from the detector with what was expected; the
    pipeline turns them, and a frame of the wrong size, into face_found False with that reason."""
    with pytest.raises(ValueError, match="too small"):
        detector.detect(np.zeros((1, 1), np.uint8))
    with pytest.raises(ValueError, match="must be a uint8"):
        detector.detect(np.zeros((480, 640), np.float64))
    assert detector.detect(np.zeros((40, 60), np.uint8)) == []  # smaller than the 80 px window
    pipe = FacePipeline(webcam, detector=detector, predictor=predictor)
    assert "too small" in pipe.process(np.zeros((1, 1), np.uint8), 0.0).reason
    assert "must be a uint8" in pipe.process(np.zeros((480, 640, 3), np.float32), 0.1).reason
    c = pipe.process(np.zeros((360, 640), np.uint8), 0.2)
    assert not c.face_found and "640x360; the camera model webcam is 640x480" in c.reason
    with pytest.raises(ValueError, match="not decrease"):
        pipe.process(np.zeros((480, 640), np.uint8), 0.1)


def test_missing_predictor_package_is_named(monkeypatch):
    """Without face-recognition-models the error says which package to install (nothing downloads)."""
    import importlib.util

    from labdrone.perception.faces import landmarks

    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(FileNotFoundError, match="pip install face-recognition-models"):
        landmarks.predictor_path()
    with pytest.raises(FileNotFoundError, match="no predictor file"):
        landmarks.LandmarkPredictor("/no/such/predictor.dat")


def test_pipeline_with_params_rejects_bad_configuration():
    """Configuration errors raise at construction with the field and what was expected."""
    with pytest.raises(ValueError, match="detect_every must be an integer >= 1"):
        FaceTrackerParams(detect_every=0)
    with pytest.raises(ValueError, match="baseline_s must be positive"):
        FacePipelineParams(baseline_s=0.0)
    with pytest.raises(ValueError, match="distance_range_m must be 0 < near < far"):
        PoseParams(distance_range_m=(1.0, 0.5))
