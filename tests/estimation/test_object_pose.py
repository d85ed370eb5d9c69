"""Landmark-relative poses as world pose observations: value and covariance propagation."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from labdrone.geometry import (FRONT_CAMERA_TO_BODY_ROTATION, camera_to_body,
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


def _landmark_cov(rng):
    a = rng.normal(size=(6, 6))
    return a @ a.T * 2e-5 + np.diag([4e-4] * 3 + [1e-4] * 3)  # ~2-3 cm, ~0.6-1 deg


def test_landmark_covariance_matches_monte_carlo():
    """The landmark's pose covariance, propagated to first order, equals the sample covariance of
    the body poses implied by perturbed landmark poses (8%: 4000 samples, ~2.2% standard error)."""
    rng = np.random.default_rng(8)
    _, o2w, c2o = _scene()
    lcov = _landmark_cov(rng)
    rel = np.zeros((6, 6))
    z0, R0 = object_pose_observation(c2o, o2w, rel, C2B)
    z1, R = object_pose_observation(c2o, o2w, rel, C2B, lcov)
    np.testing.assert_array_equal(z0, z1)
    np.testing.assert_allclose(R0, 0.0, atol=1e-18)
    L = np.linalg.cholesky(lcov)
    samples = []
    for _ in range(4000):
        d = L @ rng.standard_normal(6)
        o2w_d = make_transform(_exp(d[3:]) @ o2w[:3, :3], o2w[:3, 3] + d[:3])
        z, _ = object_pose_observation(c2o, o2w_d, rel, C2B)
        e = z - z0
        e[5] = math.remainder(e[5], 2 * math.pi)
        samples.append(e)
    emp = np.cov(np.array(samples).T)
    np.testing.assert_allclose(np.diag(emp), np.diag(R), rtol=0.08)
    corr_emp = emp / np.sqrt(np.outer(np.diag(emp), np.diag(emp)))
    corr = R / np.sqrt(np.outer(np.diag(R), np.diag(R)))
    np.testing.assert_allclose(corr_emp, corr, atol=0.05)


def test_nees_with_a_noisy_landmark():
    """Over 1000 scenes whose stored landmark pose is off by a draw of its covariance, the NEES of
    the implied body pose against the truth is inside the two-sided 99% chi-square bounds (6 dof)
    with the landmark covariance in R, and far above them (> 3x) without it."""
    rng = np.random.default_rng(9)
    b2w, o2w_true, _ = _scene()
    rel_cov = np.diag([1e-4] * 3 + [3e-5] * 3)  # 1 cm, 0.3 deg: the landmark dominates
    lcov = _landmark_cov(rng)
    L_rel, L_l = np.linalg.cholesky(rel_cov), np.linalg.cholesky(lcov)
    truth = np.concatenate([b2w[:3, 3], matrix_to_euler(b2w[:3, :3])])
    nees = {"with": [], "without": []}
    for _ in range(1000):
        d_l = L_l @ rng.standard_normal(6)
        o2w = make_transform(_exp(d_l[3:]) @ o2w_true[:3, :3], o2w_true[:3, 3] + d_l[:3])
        # the camera's pose relative to the *real* landmark, measured with noise
        c2o_true = invert_transform(o2w_true) @ b2w @ C2B
        d = L_rel @ rng.standard_normal(6)
        c2o = make_transform(_exp(d[3:]) @ c2o_true[:3, :3], c2o_true[:3, 3] + d[:3])
        for key, lc in (("with", lcov), ("without", None)):
            z, R = object_pose_observation(c2o, o2w, rel_cov, C2B, lc)
            e = z - truth
            e[5] = math.remainder(e[5], 2 * math.pi)
            nees[key].append(e @ np.linalg.solve(R, e))
    n = 1000
    lo, hi = chi2.ppf(0.005, 6 * n) / n, chi2.ppf(0.995, 6 * n) / n
    assert lo < np.mean(nees["with"]) < hi, (lo, np.mean(nees["with"]), hi)
    assert np.mean(nees["without"]) > 3 * hi


def test_bad_landmark_covariance_is_rejected():
    """A landmark covariance of the wrong shape, asymmetric or indefinite raises naming it."""
    _, o2w, c2o = _scene()
    for bad in (np.eye(3), np.eye(6) + np.triu(np.ones((6, 6)), 1), -np.eye(6)):
        with pytest.raises(ValueError, match="landmark_covariance"):
            object_pose_observation(c2o, o2w, np.eye(6) * 1e-4, C2B, bad)


def test_estimator_weighs_object_poses_by_the_landmark_uncertainty():
    """Estimator.add_object_pose: a landmark stored 15 cm off gates the pose (1 cm relative noise,
    filter at its 1 cm initial position covariance) unless the landmark's 10 cm standard
    deviation is given; then the pose is accepted with the Kalman weight of the inflated R
    (the filter moves by K y: ~1.5 mm, not the 15 cm)."""
    from labdrone.drone.types import ControlState, NavdataSample, StateBit
    from labdrone.estimation.estimator import _POSE_INDEX, Estimator

    b2w = pose_to_transform(np.array([0.0, 0.0, 1.0]), 0.0, 0.0, 0.0)
    o2w_true = make_transform(rot_z(math.pi / 2) @ np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]]),
                              np.array([2.0, 0.0, 1.0]))
    c2o = invert_transform(o2w_true) @ b2w @ C2B
    stored = o2w_true.copy()
    stored[1, 3] += 0.15
    rel_cov = np.diag([1e-4] * 3 + [3e-5] * 3)
    lcov = np.diag([0.1**2] * 3 + [math.radians(1.0) ** 2] * 3)
    nav = NavdataSample(t_capture=0.0, t_received=0.04, seq=0, state=StateBit.FLYING | StateBit.VISION,
                        control_state=ControlState.HOVERING, battery=0.9, roll=0.0, pitch=0.0,
                        yaw=0.0, altitude=1.0, vx=0.0, vy=0.0)
    outcome = {}
    for key, lc in (("without", None), ("with", lcov)):
        est = Estimator()
        est.reset(position=np.array([0.0, 0.0, 1.0]))
        est.add_navdata(nav)
        prior = est.state()
        est.add_object_pose(0.0, c2o, stored, rel_cov, landmark_covariance=lc)
        outcome[key] = (est.accepted.get("object", 0), est.gated.get("object", 0), prior, est.state())
    assert outcome["without"][:2] == (0, 1)
    assert outcome["with"][:2] == (1, 0)
    prior, post = outcome["with"][2:]
    z, R = object_pose_observation(c2o, stored, rel_cov, C2B, lcov)
    H = np.zeros((6, 10))
    H[np.arange(6), _POSE_INDEX] = 1.0
    y = z - H @ prior.x
    K = prior.P @ H.T @ np.linalg.inv(H @ prior.P @ H.T + R)
    np.testing.assert_allclose(post.x, prior.x + K @ y, atol=1e-9)  # same instant: no prediction
    assert 0.001 < post.x[1] - prior.x[1] < 0.003
