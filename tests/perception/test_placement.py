"""Placing the object in the world from the drone, and the drone from a known object."""

from __future__ import annotations

import math

import cv2
import numpy as np

from labdrone.geometry import (
    FRONT_CAMERA_TO_BODY_ROTATION,
    camera_to_body,
    concat,
    invert_transform,
    make_transform,
    pose_to_transform,
)
from labdrone.perception.placement import (
    body_covariance_in_world,
    body_to_world_from_object,
    camera_to_world_from_object,
    object_to_world_from_drone,
)


def _scene(rng):
    c2b = camera_to_body(FRONT_CAMERA_TO_BODY_ROTATION, np.array([0.2, 0.0, 0.0]))
    b2w = pose_to_transform(rng.uniform(-2, 2, 3), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-3, 3))
    o2w = make_transform(cv2.Rodrigues(rng.normal(0, 1, 3))[0], rng.uniform(-3, 3, 3))
    # object_to_camera as the homography would measure it: o -> w -> b -> c
    o2c = concat(concat(o2w, invert_transform(b2w)), invert_transform(c2b))
    return c2b, b2w, o2w, o2c


def test_object_and_drone_placement_round_trip():
    """object_to_world from the drone pose, and body_to_world from the object, invert each other."""
    rng = np.random.default_rng(20)
    for _ in range(20):
        c2b, b2w, o2w, o2c = _scene(rng)
        np.testing.assert_allclose(object_to_world_from_drone(o2c, c2b, b2w), o2w, atol=1e-12)
        np.testing.assert_allclose(body_to_world_from_object(invert_transform(o2c), c2b, o2w), b2w, atol=1e-12)
        np.testing.assert_allclose(camera_to_world_from_object(invert_transform(o2c), o2w), b2w @ c2b, atol=1e-12)


def test_body_covariance_in_world_matches_sampling():
    """Camera-pose noise in the object frame maps to the body pose in the world as predicted (10 %)."""
    rng = np.random.default_rng(21)
    c2b, b2w, o2w, o2c = _scene(rng)
    c2o = invert_transform(o2c)
    a = rng.normal(size=(6, 6))
    cov = 1e-5 * (a @ a.T + 6 * np.eye(6))  # ~3 mm, ~3 mrad
    predicted = body_covariance_in_world(cov, c2o, c2b, o2w)
    chol = np.linalg.cholesky(cov)
    samples = []
    for _ in range(4000):
        e = chol @ rng.normal(size=6)
        c2o_k = make_transform(cv2.Rodrigues(e[3:])[0] @ c2o[:3, :3], c2o[:3, 3] + e[:3])
        b2w_k = body_to_world_from_object(c2o_k, c2b, o2w)
        dp = b2w_k[:3, 3] - b2w[:3, 3]
        phi = cv2.Rodrigues(b2w_k[:3, :3] @ b2w[:3, :3].T)[0].ravel()
        samples.append(np.concatenate([dp, phi]))
    sample = np.cov(np.array(samples).T)
    # 4000 samples: ~2 % standard error on variances; second-order terms are negligible at mrad
    np.testing.assert_allclose(np.sqrt(np.diag(sample)), np.sqrt(np.diag(predicted)), rtol=0.1)
    # the lever arm couples rotation into the body position: the off-diagonal block is not zero
    assert np.abs(predicted[:3, 3:]).max() > 0.1 * math.sqrt(predicted[0, 0] * predicted[3, 3])
