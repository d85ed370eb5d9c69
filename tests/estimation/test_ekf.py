"""DroneEkf: same numbers as filterpy, Joseph form, gating, symmetric PD covariance."""

import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from labdrone.estimation.ekf import DroneEkf, gate_threshold
from labdrone.estimation.model import YAW, transition_jacobian


def _random_spd(rng, n=10):
    a = rng.normal(size=(n, n))
    return a @ a.T / n + 0.05 * np.eye(n)


def test_correct_selected_matches_filterpy_update():
    """correct_selected gives filterpy's EKF update (Joseph form) for a selection H."""
    rng = np.random.default_rng(1)
    index = np.array([3, 4, 6, 7, 2])
    H = np.zeros((5, 10))
    H[np.arange(5), index] = 1.0
    for _ in range(5):
        P = _random_spd(rng)
        x = rng.normal(size=10)
        z = x[index] + rng.normal(0.0, 0.3, 5)
        R = np.diag(rng.uniform(0.05, 0.5, 5))
        ours = DroneEkf()
        ours.x, ours.P = x.copy(), P.copy()
        assert ours.correct_selected(z, index, R, gate=False).accepted
        ref = ExtendedKalmanFilter(dim_x=10, dim_z=5)
        ref.x, ref.P, ref.R = x.copy(), P.copy(), R
        ref.update(z, lambda s: H, lambda s: H @ s)
        np.testing.assert_allclose(ours.x, ref.x, atol=1e-12)  # same arithmetic up to rounding
        np.testing.assert_allclose(ours.P, ref.P, atol=1e-12)


def test_general_correct_matches_selected_path():
    """The general correct() and correct_selected() agree for the same measurement."""
    rng = np.random.default_rng(2)
    index = np.array([0, 1, 2, 6, 7, 8])
    H = np.zeros((6, 10))
    H[np.arange(6), index] = 1.0
    a, b = DroneEkf(), DroneEkf()
    a.P = b.P = _random_spd(rng)
    a.x = b.x = rng.normal(size=10)
    z = a.x[index] + 0.1
    R = np.eye(6) * 0.04
    a.correct(z, H @ a.x, H, R, angle_rows=(5,), gate=False)
    b.correct_selected(z, index, R, angle_rows=(5,), gate=False)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)
    np.testing.assert_allclose(a.P, b.P, atol=1e-12)


def test_propagate_covariance_is_F_P_Ft_plus_Q():
    """propagate() applies P = F P F' + Q with the analytic Jacobian at the prior state."""
    rng = np.random.default_rng(3)
    ekf = DroneEkf()
    ekf.P = _random_spd(rng)
    ekf.x = rng.normal(0.0, 0.2, 10)
    x0, P0 = ekf.x.copy(), ekf.P.copy()
    u = (0.2, -0.4, 0.3, 0.1)
    ekf.propagate(u, 0.01)
    F = transition_jacobian(x0, u, 0.01, ekf.params)
    np.testing.assert_allclose(ekf.P, F @ P0 @ F.T + ekf.Q, atol=1e-14)
    # filterpy's own predict with the same F, Q gives the same covariance
    ref = ExtendedKalmanFilter(dim_x=10, dim_z=1)
    ref.x, ref.P, ref.F, ref.Q = x0[:, None], P0, F, ekf.Q
    ref.predict()
    np.testing.assert_allclose(ekf.P, ref.P, atol=1e-14)


def test_gate_rejects_an_outlier_and_leaves_the_state_alone():
    """An innovation beyond the chi-square gate is rejected; the state and P are unchanged."""
    ekf = DroneEkf(gate_probability=0.999)
    ekf.P = np.eye(10) * 0.01
    index = np.array([0, 1, 2])
    x0, P0 = ekf.x.copy(), ekf.P.copy()
    res = ekf.correct_selected(np.array([1.0, 0.0, 0.0]), index, np.eye(3) * 0.01)
    # d2 = 1 / (0.01 + 0.01) = 50 > chi2.ppf(0.999, 3) = 16.3
    assert not res.accepted and res.mahalanobis2 == pytest.approx(50.0)
    assert gate_threshold(3, 0.999) == pytest.approx(16.266, abs=1e-3)
    np.testing.assert_array_equal(ekf.x, x0)
    np.testing.assert_array_equal(ekf.P, P0)
    assert ekf.correct_selected(np.array([0.1, 0.0, 0.0]), index, np.eye(3) * 0.01).accepted


def test_yaw_residual_is_wrapped_across_pi():
    """A yaw measurement of -3.1 rad against a state of +3.1 rad is a small innovation."""
    ekf = DroneEkf()
    ekf.x[YAW] = 3.1
    ekf.P = np.eye(10) * 0.01
    res = ekf.correct_selected(np.array([-3.1]), np.array([YAW]), np.eye(1) * 0.01, angle_rows=(0,))
    assert res.accepted and res.mahalanobis2 == pytest.approx((2 * math.pi - 6.2) ** 2 / 0.02)
    # equal variances: the posterior is the circular midpoint, pi, and stays wrapped
    assert abs(math.remainder(ekf.x[YAW] - math.pi, 2 * math.pi)) < 1e-9
    assert -math.pi <= ekf.x[YAW] <= math.pi


def test_covariance_stays_symmetric_positive_definite():
    """Over 5000 random predict/update steps P stays exactly symmetric and positive definite."""
    rng = np.random.default_rng(5)
    ekf = DroneEkf()
    idx_nav = np.array([3, 4, 6, 7, 8, 2])
    idx_pose = np.array([0, 1, 2, 6, 7, 8])
    accepted = 0
    for k in range(5000):
        ekf.propagate(tuple(rng.uniform(-1, 1, 4)), 0.005)
        if k % 7 == 0:  # a very precise pose: the case where the naive P = (I-KH)P loses PD
            res = ekf.correct_selected(ekf.x[idx_pose] + rng.normal(0, [1e-2] * 3 + [1e-3] * 3),
                                       idx_pose, np.diag([1e-4] * 3 + [1e-6] * 3),
                                       angle_rows=(3, 4, 5), gate=False)
        else:
            res = ekf.correct_selected(ekf.x[idx_nav] + rng.normal(0, 0.01, 6), idx_nav,
                                       np.diag([1e-4] * 6), angle_rows=(4,), gate=False)
        accepted += res.accepted
        np.testing.assert_array_equal(ekf.P, ekf.P.T)  # symmetrised after every correction
        if k % 500 == 0:
            assert np.linalg.eigvalsh(ekf.P).min() > 0.0
    assert accepted == 5000
    assert np.linalg.eigvalsh(ekf.P).min() > 0.0


def test_scalar_path_matches_filterpy_and_stays_symmetric():
    """A one-row correct_selected (the ultrasound height) takes the scalar path: filterpy's
    update to rounding, an exactly symmetric P, and the gate on y^2 / (P_ii + r)."""
    rng = np.random.default_rng(4)
    for i in (2, 5, YAW):
        P = _random_spd(rng)
        x = rng.normal(size=10)
        H = np.zeros((1, 10))
        H[0, i] = 1.0
        z = np.array([x[i] + 0.2])
        ours = DroneEkf()
        ours.x, ours.P = x.copy(), P.copy()
        res = ours.correct_selected(z, np.array([i]), np.array([[0.05]]), gate=False)
        assert res.accepted and res.mahalanobis2 == pytest.approx(0.04 / (P[i, i] + 0.05), rel=1e-12)
        ref = ExtendedKalmanFilter(dim_x=10, dim_z=1)
        ref.x, ref.P, ref.R = x.copy(), P.copy(), np.array([[0.05]])
        ref.update(z, lambda s: H, lambda s: H @ s)
        expected = ref.x.copy()
        expected[YAW] = math.remainder(expected[YAW], 2 * math.pi)
        np.testing.assert_allclose(ours.x, expected, atol=1e-12)
        np.testing.assert_allclose(ours.P, ref.P, atol=1e-12)
        np.testing.assert_array_equal(ours.P, ours.P.T)
    ekf = DroneEkf(gate_probability=0.999)
    ekf.P = np.eye(10) * 0.01
    assert not ekf.correct_scalar(1.0, 2, 0.01).accepted  # 1 / 0.02 = 50 > 10.83
    np.testing.assert_array_equal(ekf.P, np.eye(10) * 0.01)


def test_non_positive_definite_innovation_covariance_is_rejected():
    """An S that is not positive definite (a negative R) rejects the measurement, state untouched."""
    ekf = DroneEkf()
    ekf.P = np.eye(10) * 0.01
    x0 = ekf.x.copy()
    res = ekf.correct_selected(np.array([0.1, 0.0]), np.array([0, 1]), np.diag([-1.0, 0.01]), gate=False)
    assert not res.accepted and math.isinf(res.mahalanobis2)
    np.testing.assert_array_equal(ekf.x, x0)
