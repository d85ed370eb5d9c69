"""SIFT re-detection near the object (ratio 0.8, RANSAC, >= 8 inliers)."""

from __future__ import annotations

import numpy as np

from labdrone.perception.detection import TemplateDetector
from labdrone.perception.homography_pose import project_object_corners
from labdrone.perception.sift_matching import SiftMatcher


def test_sift_finds_a_rotated_near_object_template_matching_misses(panel, camera, background, synth):
    """At 0.6 m with a 35 deg roll, template matching falls below 0.8 but SIFT locates the panel to 2 px."""
    pose = synth.view_pose(0.6, roll_deg=35.0, yaw_deg=10.0)
    image, h_true = synth.render(panel, camera, pose, background)
    assert not TemplateDetector(panel, camera).detect(image).detected
    m = SiftMatcher(panel).match(image)
    assert m.found and m.inliers >= 8
    err = np.abs(project_object_corners(m.homography, panel) - project_object_corners(h_true, panel)).max()
    assert err < 2.0  # RANSAC homography from keypoints: ECC refines it afterwards


def test_sift_does_not_find_the_object_in_clutter(panel, synth):
    """On clutter without the panel no consistent, well-spread set of 8 inliers is found."""
    matcher = SiftMatcher(panel)
    found = [matcher.match(synth.draw_background(np.random.default_rng(300 + k))).found for k in range(5)]
    assert not any(found)


def test_reduced_image_search_returns_full_resolution_homography(panel, camera, background, synth):
    """With image_scale 0.5 the homography still maps to full-resolution pixels (within 3 px)."""
    pose = synth.view_pose(0.6, roll_deg=20.0)
    image, h_true = synth.render(panel, camera, pose, background)
    m = SiftMatcher(panel).match(image, image_scale=0.5)
    assert m.found
    err = np.abs(project_object_corners(m.homography, panel) - project_object_corners(h_true, panel)).max()
    assert err < 3.0  # keypoints located at half resolution
