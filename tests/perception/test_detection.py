"""Template-matching detection on the image pyramid: fast search versus the thesis' exhaustive one."""

from __future__ import annotations

import math

import numpy as np

from labdrone.perception.detection import TemplateDetector, usable_distance
from labdrone.perception.homography_pose import project_object_corners


def _frames(panel, camera, synth, distances, rng):
    """(image, truth H) of the panel at the given distances, fully in view, +-15 deg yaw."""
    out = []
    for k, d in enumerate(distances):
        bg = synth.draw_background(np.random.default_rng(100 + k))
        lateral = 0.35 * (camera.width / camera.fx) * d / 2 * rng.uniform(-1, 1) * max(0.0, 1 - 0.5 / d)
        pose = synth.view_pose(d, yaw_deg=rng.uniform(-15, 15), pitch_deg=rng.uniform(-6, 6),
                               offset=(lateral, -0.02))
        out.append(synth.render(panel, camera, pose, bg))
    return out


def _hit(det, h_true, panel):
    """Detected, and the box within a quarter of the object's width of the truth."""
    c_true = project_object_corners(h_true, panel)
    c_est = project_object_corners(det.homography, panel)
    return det.detected and float(np.abs(c_est - c_true).max()) < 0.25 * float(np.ptp(c_true[:, 0]))


def test_fast_search_finds_what_the_exhaustive_search_finds(panel, camera, synth):
    """Over 0.6-4 m the coarse-to-fine search detects at least every object the 25-level search does."""
    rng = np.random.default_rng(4)
    det = TemplateDetector(panel, camera)
    frames = _frames(panel, camera, synth, np.linspace(0.6, 4.0, 16), rng)
    exhaustive = [_hit(det.detect_exhaustive(img), h, panel) for img, h in frames]
    fast = [_hit(det.detect(img), h, panel) for img, h in frames]
    assert sum(fast) >= sum(exhaustive) >= 13  # the exhaustive grid is coarse (37 %) near 0.5 m
    assert sum(fast) >= 15


def test_fast_search_makes_fewer_and_smaller_correlations(panel, camera, synth):
    """The fast search correlates less image area than the exhaustive one (what makes it faster)."""
    det = TemplateDetector(panel, camera)
    full = camera.width * camera.height
    exhaustive_area = sum(full * s * s for s in det.exhaustive_scales())
    coarse_area = sum(full / det.coarse_factor**2 * s * s for s in det.coarse_scales())
    assert coarse_area < exhaustive_area / 4.0


def test_predicted_distance_narrows_the_scales(panel, camera, synth):
    """With the distance predicted the search tries fewer levels and still finds the object."""
    rng = np.random.default_rng(5)
    det = TemplateDetector(panel, camera)
    (img, h), = _frames(panel, camera, synth, [2.0], rng)
    narrowed = det.detect(img, predicted_distance=2.1)
    assert len(det.coarse_scales(2.1)) < len(det.coarse_scales()) / 2
    assert _hit(narrowed, h, panel)
    assert abs(det.distance_for_scale(narrowed.scale) - 2.0) < 0.3


def test_no_detection_on_frames_without_the_object(panel, camera, synth):
    """Background-only frames: the 0.8 threshold is rarely passed (the tracker's ECC check does the rest)."""
    det = TemplateDetector(panel, camera)
    false = sum(det.detect(synth.draw_background(np.random.default_rng(900 + k))).detected for k in range(20))
    assert false <= 2  # raw template matching; the tracker's verification brings this to 0 (test_tracking)


def test_predicted_distance_that_is_not_finite_and_positive_is_ignored(panel, camera):
    """inf, NaN, 0, -1 give the full coarse ladder (an infinite distance used to narrow it to the far end)."""
    det = TemplateDetector(panel, camera)
    full = det.coarse_scales(None)
    for d in (math.inf, math.nan, 0.0, -1.0):
        np.testing.assert_array_equal(det.coarse_scales(d), full)
    assert usable_distance(math.inf) is None and usable_distance("1.5") == 1.5 and usable_distance(2) == 2.0
