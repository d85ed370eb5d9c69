"""Frame conventions of DESIGN.md, checked against closed forms and round trips."""

import math

import numpy as np
import pytest

from labdrone import geometry as fr

RNG = np.random.default_rng(7)


def _random_angles(n):
    return np.column_stack([
        RNG.uniform(-math.pi, math.pi, n),
        RNG.uniform(-1.5, 1.5, n),  # away from the gimbal lock
        RNG.uniform(-math.pi, math.pi, n),
    ])


def test_euler_round_trip_recovers_the_rotation():
    """matrix_to_euler inverts euler_to_matrix (compared as rotations, not angles)."""
    for roll, pitch, yaw in _random_angles(200):
        r = fr.euler_to_matrix(roll, pitch, yaw)
        r2 = fr.euler_to_matrix(*fr.matrix_to_euler(r))
        assert fr.rotation_angle(r.T @ r2) < 1e-9  # pure round-off


def test_euler_matrix_is_zyx_product():
    """body_to_world = Rz(yaw) Ry(pitch) Rx(roll)."""
    roll, pitch, yaw = 0.3, -0.4, 2.0
    expected = fr.rot_z(yaw) @ fr.rot_y(pitch) @ fr.rot_x(roll)
    np.testing.assert_allclose(fr.euler_to_matrix(roll, pitch, yaw), expected, atol=1e-15)


def test_sign_conventions_of_tilt():
    """Positive pitch tilts thrust forward (+x); positive roll tilts it to the right (-y);
    positive yaw turns the nose left (+y)."""
    thrust_pitch = fr.euler_to_matrix(0.0, 0.2, 0.0)[:, 2]
    thrust_roll = fr.euler_to_matrix(0.2, 0.0, 0.0)[:, 2]
    nose_yaw = fr.euler_to_matrix(0.0, 0.0, 0.3)[:, 0]
    assert thrust_pitch[0] > 0.19 and abs(thrust_pitch[1]) < 1e-12
    assert thrust_roll[1] < -0.19 and abs(thrust_roll[0]) < 1e-12
    assert nose_yaw[1] > 0.29


def test_quaternion_round_trip_and_hemisphere():
    """Quaternions are (w, x, y, z) with w >= 0 and map back to the same rotation."""
    for roll, pitch, yaw in _random_angles(200):
        r = fr.euler_to_matrix(roll, pitch, yaw)
        q = fr.matrix_to_quaternion(r)
        assert q[0] >= 0.0
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        np.testing.assert_allclose(fr.quaternion_to_matrix(q), r, atol=1e-12)
    q_yaw = fr.matrix_to_quaternion(fr.rot_z(0.5))
    np.testing.assert_allclose(q_yaw, [math.cos(0.25), 0, 0, math.sin(0.25)], atol=1e-12)


def test_transform_inverse_and_concat():
    """invert_transform(a_to_b) composed with a_to_b is the identity; concat chains a→b→c."""
    a_to_b = fr.pose_to_transform(np.array([1.0, -2.0, 0.5]), 0.1, 0.2, 0.3)
    b_to_c = fr.pose_to_transform(np.array([0.0, 4.0, -1.0]), -0.3, 0.0, 1.2)
    np.testing.assert_allclose(fr.concat(a_to_b, fr.invert_transform(a_to_b)), np.eye(4), atol=1e-12)
    p_a = RNG.normal(size=(5, 3))
    p_c = fr.transform_points(fr.concat(a_to_b, b_to_c), p_a)
    np.testing.assert_allclose(p_c, fr.transform_points(b_to_c, fr.transform_points(a_to_b, p_a)),
                               atol=1e-12)


@pytest.mark.parametrize("angle, expected", [
    (0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi / 2, -math.pi / 2),
    (-7.0, -7.0 + 2 * math.pi), (4 * math.pi + 0.1, 0.1),
])
def test_wrap_angle(angle, expected):
    """wrap_angle maps into [-pi, pi) for scalars."""
    assert fr.wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_array_and_angle_diff():
    """wrap_angle works elementwise; angle_diff takes the short way across ±pi."""
    w = fr.wrap_angle(np.array([0.0, 7.0, -7.0]))
    assert isinstance(w, np.ndarray) and np.all((w >= -math.pi) & (w < math.pi))
    assert fr.angle_diff(math.radians(179), math.radians(-179)) == pytest.approx(math.radians(-2))


def test_camera_axes():
    """Front camera looks along body +x with image-down = body -z; bottom looks along body -z
    with the image top towards the nose."""
    front, bottom = fr.FRONT_CAMERA_TO_BODY_ROTATION, fr.BOTTOM_CAMERA_TO_BODY_ROTATION
    for r in (front, bottom):
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(front @ [0, 0, 1], [1, 0, 0])
    np.testing.assert_allclose(front @ [0, 1, 0], [0, 0, -1])
    np.testing.assert_allclose(bottom @ [0, 0, 1], [0, 0, -1])
    np.testing.assert_allclose(bottom @ [0, -1, 0], [1, 0, 0])


def test_frd_export_matches_conjugation():
    """The FRD Euler angles (roll kept, pitch and yaw negated) describe D R D, D = diag(1,-1,-1),
    and the quaternion helper gives the same rotation."""
    d = np.diag([1.0, -1.0, -1.0])
    for roll, pitch, yaw in _random_angles(100):
        r_flu = fr.euler_to_matrix(roll, pitch, yaw)
        r_frd = d @ r_flu @ d
        np.testing.assert_allclose(fr.euler_to_matrix(*fr.flu_to_frd_euler(roll, pitch, yaw)), r_frd,
                                   atol=1e-12)
        q = fr.flu_to_frd_quaternion(fr.matrix_to_quaternion(r_flu))
        np.testing.assert_allclose(fr.quaternion_to_matrix(q), r_frd, atol=1e-12)
    np.testing.assert_allclose(fr.flu_to_frd_vector([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
