"""Landmark-relative poses as world pose observations: value and covariance propagation."""

import math

import numpy as np
import pytest

from labdrone.estimation.frames import (FRONT_CAMERA_TO_BODY_ROTATION, camera_to_body,
                                        invert_transform, make_transform, matrix_to_euler,
                                        pose_to_transform, rot_z)
from labdrone.estimation.object_pose import object_pose_observation

C2B = camera_to_body(FRONT_CAMERA_TO_BODY_ROTATION, np.array([0.2, 0.0, 0.0]))


def _exp(w):
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx


def _scene():
    b2w = pose_to_transform(np.array([1.0, -0.5, 1.2]), 0.05, -0.08, 2.9)
    o2w = make_transform(rot_z(2.5) @ np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]]),
                         np.array([-1.0, 0.5, 1.0]))
    c2o = invert_transform(o2w) @ b2w @ C2B
    return b2w, o2w, c2o


def test_cascade_recovers_the_body_pose():
    """concat(body_to_camera, camera_to_object, object_to_world) gives back the body pose."""
    b2w, o2w, c2o = _scene()
    z, _ = object_pose_observation(c2o, o2w, np.eye(6) * 1e-4, C2B)
    np.testing.assert_allclose(z[:3], b2w[:3, 3], atol=1e-12)
    np.testing.assert_allclose(z[3:], matrix_to_euler(b2w[:3, :3]), atol=1e-12)


def test_covariance_matches_monte_carlo():
    """The first-order covariance equals the sample covariance of perturbed relative poses (8%)."""
    rng = np.random.default_rng(7)
    b2w, o2w, c2o = _scene()
    a = rng.normal(size=(6, 6))
    cov = a @ a.T * 1e-5 + np.diag([1e-4] * 3 + [3e-5] * 3)
    z0, R = object_pose_observation(c2o, o2w, cov, C2B)
    L = np.linalg.cholesky(cov)
    samples = []
    for _ in range(4000):
        d = L @ rng.standard_normal(6)
        c2o_d = make_transform(_exp(d[3:]) @ c2o[:3, :3], c2o[:3, 3] + d[:3])
        z, _ = object_pose_observation(c2o_d, o2w, cov, C2B)
        e = z - z0
        e[5] = math.remainder(e[5], 2 * math.pi)
        samples.append(e)
    emp = np.cov(np.array(samples).T)
    # 4000 samples: ~2.2% standard error on a variance; 8% (3.6 sigma) leaves room for it.
    np.testing.assert_allclose(np.diag(emp), np.diag(R), rtol=0.08)
    corr_emp = emp / np.sqrt(np.outer(np.diag(emp), np.diag(emp)))
    corr = R / np.sqrt(np.outer(np.diag(R), np.diag(R)))
    np.testing.assert_allclose(corr_emp, corr, atol=0.05)


def test_bad_inputs_are_rejected_with_a_clear_message():
    """A non-rigid transform or a wrong covariance shape raises ValueError naming the argument."""
    _, o2w, c2o = _scene()
    with pytest.raises(ValueError, match="camera_to_object"):
        object_pose_observation(c2o * 2.0, o2w, np.eye(6), C2B)
    with pytest.raises(ValueError, match="covariance"):
        object_pose_observation(c2o, o2w, np.eye(3), C2B)
