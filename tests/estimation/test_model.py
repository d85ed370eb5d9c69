"""Prediction model (thesis eq. 3.2-3.6): Jacobian, process noise, sign conventions."""

import math

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise

from labdrone.drone.types import Command
from labdrone.estimation.model import (PITCH, ROLL, VX, VY, VZ, YAW, YAW_RATE, Z, ProcessNoise,
                                       ProcessNoiseBasis, command_vector, predict_state,
                                       process_noise, transition_jacobian)
from labdrone.estimation.params import PredictionParams

PARAMS = PredictionParams()


def _numerical_jacobian(x, u, dt, eps=1e-6):
    F = np.zeros((10, 10))
    for j in range(10):
        d = np.zeros(10)
        d[j] = eps
        diff = predict_state(x + d, u, dt, PARAMS) - predict_state(x - d, u, dt, PARAMS)
        diff[YAW] = math.remainder(diff[YAW], 2 * math.pi)
        F[:, j] = diff / (2 * eps)
    return F


@pytest.mark.parametrize("u", [(0.3, -0.2, 0.5, 0.4), (-0.7, 0.9, -0.6, -1.0), (0.0, 0.0, 0.0, 0.0), None])
def test_analytic_jacobian_matches_central_differences(u):
    """transition_jacobian equals a central-difference Jacobian of predict_state (random states)."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = rng.normal(0.0, 1.0, 10)
        x[[ROLL, PITCH]] = rng.uniform(-0.3, 0.3, 2)
        x[YAW] = rng.uniform(-3.0, 3.0)
        F = transition_jacobian(x, u, 0.01, PARAMS)
        # central differences of a smooth function: O(eps^2) ~ 1e-12 truncation, 1e-10 rounding
        np.testing.assert_allclose(F, _numerical_jacobian(x, u, 0.01), atol=1e-8)


def test_process_noise_blocks_are_filterpy_continuous_white_noise():
    """Each position/velocity block of Q is filterpy's Q_continuous_white_noise(2, dt, q)."""
    noise = ProcessNoise(accel_xy=0.7, accel_z=1.3, tilt=0.2, yaw_accel=2.1)
    dt = 0.007
    Q = process_noise(dt, noise)
    for pos, vel, q in ((0, VX, 0.7), (1, VY, 0.7), (Z, VZ, 1.3), (YAW, YAW_RATE, 2.1)):
        block = Q[np.ix_([pos, vel], [pos, vel])]
        np.testing.assert_allclose(block, Q_continuous_white_noise(2, dt, q), rtol=1e-12)
    assert Q[ROLL, ROLL] == pytest.approx(0.2 * dt)
    np.testing.assert_allclose(Q, Q.T)


def test_process_noise_basis_equals_direct_computation():
    """ProcessNoiseBasis(dt) reproduces process_noise(dt) for arbitrary dt (a cubic in dt)."""
    noise = ProcessNoise()
    basis = ProcessNoiseBasis(noise)
    for dt in (0.001, 0.005, 0.0123, 0.05):
        np.testing.assert_allclose(basis(dt), process_noise(dt, noise), rtol=1e-9, atol=1e-18)


def _fly(command, seconds=2.0, dt=0.005, x0=None):
    x = np.zeros(10) if x0 is None else x0
    u = command_vector(command)
    for _ in range(int(seconds / dt)):
        x = predict_state(x, u, dt, PARAMS)
    return x


def test_command_signs_follow_the_frame_conventions():
    """Pitch + accelerates +x, roll + accelerates -y, yaw + turns left, gaz + climbs (frames.py)."""
    assert _fly(Command(pitch=0.5))[VX] > 0.5
    assert _fly(Command(roll=0.5))[VY] < -0.5
    assert _fly(Command(yaw=0.5))[YAW_RATE] > 0.5
    assert _fly(Command(gaz=0.5))[VZ] > 0.1


def test_steady_states_match_the_model_constants():
    """Steady tilt = c4 * clip(u, 0.5) (rad), yaw rate = c6 u, climb = c8 u, descent = 2 c8 u."""
    x = _fly(Command(pitch=0.8, yaw=0.3, gaz=0.5), seconds=20.0)
    assert x[PITCH] == pytest.approx(math.radians(24.0) * 0.5, rel=1e-6)  # clipped to 0.5
    assert x[YAW_RATE] == pytest.approx(math.radians(90.0) * 0.3, rel=1e-6)
    assert x[VZ] == pytest.approx(0.6 * 0.5, rel=1e-3)  # c7 = 0.8/s: e^-16 left after 20 s
    assert _fly(Command(gaz=-0.5), seconds=20.0)[VZ] == pytest.approx(-2 * 0.6 * 0.5, rel=1e-3)


def test_no_command_is_constant_velocity():
    """Without a command the model keeps velocities and attitude (tum: gains zero)."""
    x0 = np.array([0, 0, 1, 0.5, -0.2, 0.1, 0.1, -0.05, 3.1, 0.2])
    x = predict_state(x0, None, 0.1, PARAMS)
    np.testing.assert_allclose(x[[VX, VY, VZ, ROLL, PITCH, YAW_RATE]], x0[[VX, VY, VZ, ROLL, PITCH, YAW_RATE]])
    assert x[0] == pytest.approx(0.05)
    assert x[YAW] == pytest.approx(math.remainder(3.12, 2 * math.pi))  # wrapped past +pi


def test_hover_command_is_the_zero_command():
    """A hover command levels the drone (attitude target 0) like the zero command."""
    assert command_vector(Command.hover_command()) == (0.0, 0.0, 0.0, 0.0)
