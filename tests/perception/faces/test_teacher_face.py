"""TeacherFaceTracker's contract on bad and empty images (the posing itself: tests/sim/test_teacher_head.py)."""

from __future__ import annotations

import numpy as np
import pytest

from labdrone.perception import CameraModel
from labdrone.perception.faces.teacher_face import TeacherFaceParams, TeacherFaceTracker


@pytest.fixture(scope="module")
def tracker():
    cam = CameraModel(width=640, height=360, fx=569.9, fy=568.0, cx=331.4, cy=135.9, distortion=np.zeros(5), name="front")
    return TeacherFaceTracker(cam, params=TeacherFaceParams(search_every=2))


def test_bad_images_are_missing_measurements_not_exceptions(tracker):
    """A float image, a wrong size: found False with the reason; nothing raised."""
    fix = tracker.process(np.zeros((360, 640), np.float32))
    assert not fix.found and "uint8" in fix.reason
    fix = tracker.process(np.zeros((240, 320), np.uint8))
    assert not fix.found and "320x240" in fix.reason and "640x360" in fix.reason
    with pytest.raises(ValueError, match="no face"):
        _ = fix.head_to_camera
    assert np.isnan(fix.distance)


def test_the_whole_image_search_runs_on_one_image_in_search_every(tracker):
    """No face: the detector searches images 1, 3, 5 (it says no face), skips 2, 4 (not searched)."""
    tracker.reset()
    blank = np.full((360, 640), 128, np.uint8)
    reasons = [tracker.process(blank).reason for _ in range(5)]
    assert ["not searched" in r for r in reasons] == [False, True, False, True, False]
    assert all("no face" in r for r in reasons[::2])


def test_params_are_checked():
    """search_every and sigma_px out of range are refused."""
    with pytest.raises(ValueError, match="search_every"):
        TeacherFaceParams(search_every=0)
    with pytest.raises(ValueError, match="sigma_px"):
        TeacherFaceParams(sigma_px=0.0)
