"""Pose from a homography (thesis §3.7.1) and its covariance."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labdrone.geometry import invert_transform, make_transform, quaternion_to_matrix, rotation_angle
from labdrone.perception.ecc import pixel_translation
from labdrone.perception.homography_pose import (
    check_rigid_transform,
    homography_from_pose,
    pose_covariance,
    pose_from_homography,
    project_object_corners,
    rotation_from_homography,
    skew,
)


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    """An object_to_camera with the object 0.4-4 m in front, seen within 50 deg of its normal."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, math.radians(50.0))
    q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.4, 4.0)])
    return make_transform(quaternion_to_matrix(q), t)


def test_pose_round_trips_through_its_homography(panel, camera):
    """pose -> H = K [r1 r2 t] -> pose is exact (1e-9) for random views, any sign or scale of H."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        o2c = _random_pose(rng)
        h = homography_from_pose(o2c, camera, panel) * rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 10.0)
        for refine in (False, True):
            est = pose_from_homography(h, panel, camera, refine=refine).object_to_camera
            np.testing.assert_allclose(est, o2c, atol=1e-9)


def test_rotation_is_orthonormalised_for_a_noisy_homography(panel, camera):
    """With H perturbed off the rigid manifold, R stays a rotation (R R^T = I, det = +1)."""
    rng = np.random.default_rng(1)
    o2c = _random_pose(rng)
    h = homography_from_pose(o2c, camera, panel) @ panel.object_to_template
    h_noisy = h * (1.0 + 0.05 * rng.normal(size=(3, 3)))
    r, _ = rotation_from_homography(h_noisy, camera)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(r) - 1.0) < 1e-12
    assert rotation_angle(r.T @ o2c[:3, :3]) < math.radians(10.0)


def test_object_frame_convention_fronto_parallel(panel, camera):
    """A camera 1 m straight in front of the panel: identity rotation, t = (0, 0, 1), camera at z = -1."""
    o2c = make_transform(np.eye(3), np.array([0.0, 0.0, 1.0]))
    h = homography_from_pose(o2c, camera, panel)
    corners = project_object_corners(h, panel)
    # top-left corner of the template is up-left of the principal point, x right / y down
    assert corners[0, 0] < camera.cx < corners[1, 0] and corners[0, 1] < camera.cy < corners[3, 1]
    pose = pose_from_homography(h, panel, camera)
    np.testing.assert_allclose(pose.camera_position, [0.0, 0.0, -1.0], atol=1e-9)
    assert math.isclose(pose.distance, 1.0, rel_tol=1e-9)
    # the panel's physical width maps to fx * 0.32 / 1 px
    assert math.isclose(corners[1, 0] - corners[0, 0], camera.fx * 0.32, rel_tol=1e-9)


def test_covariance_matches_monte_carlo_of_corner_noise(panel, camera):
    """The first-order covariance predicts the scatter of poses from noisy corners within 25 %."""
    rng = np.random.default_rng(2)
    sigma = 0.5
    o2c = make_transform(cv2.Rodrigues(np.array([0.1, 0.3, 0.05]))[0], np.array([0.05, -0.02, 1.2]))
    h = homography_from_pose(o2c, camera, panel)
    corners = project_object_corners(h, panel)
    c2o = invert_transform(o2c)
    errors = []
    for _ in range(1500):
        noisy = corners + rng.normal(0.0, sigma, corners.shape)
        hk = cv2.getPerspectiveTransform(panel.corners_px.astype(np.float32), noisy.astype(np.float32))
        est = pose_from_homography(hk, panel, camera).camera_to_object
        dp = est[:3, 3] - c2o[:3, 3]
        phi = cv2.Rodrigues(est[:3, :3] @ c2o[:3, :3].T)[0].ravel()
        errors.append(np.concatenate([dp, phi]))
    sample = np.cov(np.array(errors).T)
    predicted = pose_covariance(o2c, panel, camera, corner_sigma_px=sigma)
    # 1500 samples: the standard error of a variance is ~4 %; the linearisation adds a little
    np.testing.assert_allclose(np.sqrt(np.diag(sample)), np.sqrt(np.diag(predicted)), rtol=0.25)
    # and the dominant correlated direction agrees (depth / tilt coupling)
    w_s, v_s = np.linalg.eigh(sample)
    w_p, v_p = np.linalg.eigh(predicted)
    assert abs(float(v_s[:, -1] @ v_p[:, -1])) > 0.95


def test_skew_is_the_cross_product_and_pixel_translation_shifts():
    """skew(a) @ b == a x b for random vectors; pixel_translation maps (u, v) to (u + dx, v + dy)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-12)
    np.testing.assert_allclose(pixel_translation(3.0, -2.0) @ [10.0, 20.0, 1.0], [13.0, 18.0, 1.0])


def test_check_rigid_transform_refuses_what_is_not_a_pose():
    """A reflection, a scaled rotation, a wrong last row or NaN are refused with what is wrong."""
    good = np.eye(4)
    good[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_array_equal(check_rigid_transform("t", good), good)
    for bad, match in ((np.diag([1.0, 1.0, -1.0, 1.0]), "det"), (np.diag([1.1, 1.0, 1.0, 1.0]), "R'R"),
                       (np.vstack([good[:3], [0.0, 0.0, 1.0, 1.0]]), "last row"), (np.full((4, 4), np.nan), "finite")):
        with pytest.raises(ValueError, match=match):
            check_rigid_transform("t", bad)
