"""ECC refinement on a pyramid: accuracy, capture range, partial views, failure."""

from __future__ import annotations

import math

import numpy as np

from labdrone.perception.ecc import EccAligner
from labdrone.perception.homography_pose import homography_from_pose, project_object_corners


def _corner_error(h_est, h_true, panel):
    return float(np.abs(project_object_corners(h_est, panel) - project_object_corners(h_true, panel)).max())


def test_ecc_recovers_the_homography_from_a_rough_start(panel, camera, background, synth):
    """From a start 3 cm / 3 deg off at 1 m (about 15 px), ECC lands within 0.3 px of the truth."""
    rng = np.random.default_rng(3)
    aligner = EccAligner(panel)
    for _ in range(5):
        truth = synth.view_pose(1.0, yaw_deg=rng.uniform(-15, 15), pitch_deg=rng.uniform(-8, 8))
        image, h_true = synth.render(panel, camera, truth, background)
        start = truth.copy()
        start[:3, 3] += rng.normal(0.0, 0.03, 3)
        start[:3, :3] = start[:3, :3] @ _small_rotation(rng, math.radians(3.0))
        res = aligner.align(image, homography_from_pose(start, camera, panel))
        assert res.converged, res.reason
        assert res.correlation > 0.95
        assert _corner_error(res.homography, h_true, panel) < 0.3  # sub-pixel: the pose accuracy needs it


def test_ecc_aligns_a_partially_visible_object(panel, camera, background, synth):
    """With 40 % of the panel outside the image, ECC still converges to the truth (mask of valid pixels)."""
    truth = synth.view_pose(0.8, offset=(-0.17, 0.0))  # panel centre near the right edge
    image, h_true = synth.render(panel, camera, truth, background)
    start = truth.copy()
    start[:3, 3] += [0.01, -0.01, 0.02]
    res = EccAligner(panel).align(image, homography_from_pose(start, camera, panel))
    assert res.converged
    assert _corner_error(res.homography, h_true, panel) < 0.5


def test_ecc_fails_without_the_object(panel, camera, background, synth):
    """On a frame without the panel ECC does not report a good alignment (not converged or low rho)."""
    h = homography_from_pose(synth.view_pose(1.0), camera, panel)
    res = EccAligner(panel).align(background, h)
    assert (not res.converged) or res.correlation < 0.5


def _small_rotation(rng, angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
