"""The z-up -> MAVLink FRD / WGS84 export, against independent oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.geometry import (
    euler_to_matrix,
    flu_to_frd_euler,
    flu_to_frd_quaternion,
    flu_to_frd_vector,
    matrix_to_quaternion,
    quaternion_to_matrix,
)
from labdrone.estimation.state import StateEstimate
from labdrone.telemetry.export import (
    body_rates_frd,
    compass_heading,
    frd_pose,
    ned_velocity,
    odometry_covariances,
    upper_triangle,
    velocity_body_frd,
    world_to_geodetic,
)
from labdrone.telemetry.snapshot import LabOrigin

D = np.diag([1.0, -1.0, -1.0])


def _random_spd(rng, n=10):
    a = rng.normal(size=(n, n)) * 0.1
    return a @ a.T + 1e-3 * np.eye(n)


def _estimate(t, x, P=None):
    return StateEstimate(t, np.asarray(x, dtype=float), np.eye(10) * 1e-3 if P is None else P, "world")


def test_frd_attitude_is_the_conjugated_rotation():
    """euler_to_matrix(FRD angles) and the FRD quaternion both equal D R_flu D (compare matrices)."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        roll, pitch, yaw = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-math.pi, math.pi)
        x = np.zeros(10)
        x[6:9] = roll, pitch, yaw
        pose = frd_pose(_estimate(0.0, x))
        expected = D @ euler_to_matrix(roll, pitch, yaw) @ D
        np.testing.assert_allclose(euler_to_matrix(pose.roll, pose.pitch, pose.yaw), expected, atol=1e-12)
        np.testing.assert_allclose(quaternion_to_matrix(pose.quaternion), expected, atol=1e-12)


def test_frd_position_and_velocity_flip_y_and_z():
    """p_frd = (x, -y, -z), v_frd = (vx, -vy, -vz); body velocity = D R^T v_world."""
    x = np.array([1.0, 2.0, 3.0, 0.4, 0.5, 0.6, 0.1, -0.2, 1.0, 0.0])
    e = _estimate(0.0, x)
    pose = frd_pose(e)
    np.testing.assert_allclose(pose.position, [1.0, -2.0, -3.0])
    np.testing.assert_allclose(pose.velocity, [0.4, -0.5, -0.6])
    # Oracle: rotate the FRD world velocity with the FRD attitude's transpose.
    r_frd = euler_to_matrix(pose.roll, pose.pitch, pose.yaw)
    np.testing.assert_allclose(velocity_body_frd(e), r_frd.T @ pose.velocity, atol=1e-12)


def test_body_rates_from_a_known_rotation():
    """Constant roll rate at level attitude -> rollspeed = roll rate; yaw rate state -> yawspeed = -yaw_rate."""
    x0 = np.zeros(10)
    x1 = np.zeros(10)
    x1[6] = 0.02  # +0.02 rad of roll in 0.1 s
    x1[9] = 0.5  # yaw rate, counter-clockwise seen from above
    w = body_rates_frd(_estimate(0.0, x0), _estimate(0.1, x1))
    # At roll 0.02, yaw rate couples into body y/z by sin/cos(0.02) (closed form W matrix).
    assert w[0] == pytest.approx(0.2, abs=1e-12)
    assert w[1] == pytest.approx(-(math.sin(0.02) * 0.5), abs=1e-12)
    assert w[2] == pytest.approx(-(math.cos(0.02) * 0.5), abs=1e-12)
    # First sample: roll/pitch rates unknown. Level, body z depends on the yaw rate alone;
    # banked, it also depends on the unknown pitch rate.
    level = np.zeros(10)
    level[9] = 0.5
    unknown = body_rates_frd(None, _estimate(0.1, level))
    assert math.isnan(unknown[0]) and math.isnan(unknown[1]) and unknown[2] == pytest.approx(-0.5)
    assert np.isnan(body_rates_frd(None, _estimate(0.1, x1))).all()


def test_upper_triangle_layout():
    """21 values, diagonal at 0, 6, 11, 15, 18, 20, row-major."""
    c = np.arange(36, dtype=float).reshape(6, 6)
    tri = upper_triangle(c)
    assert len(tri) == 21
    assert [tri[i] for i in (0, 6, 11, 15, 18, 20)] == [c[i, i] for i in range(6)]
    assert tri[1:6] == [1.0, 2.0, 3.0, 4.0, 5.0]


def test_pose_covariance_matches_monte_carlo_of_the_export():
    """Sampled states pushed through the FRD export have the covariance J P J^T (5000 samples)."""
    rng = np.random.default_rng(2)
    P = _random_spd(rng) * 0.1
    x = np.array([1.0, 2.0, 1.0, 0.1, 0.2, 0.0, 0.05, -0.05, 0.4, 0.1])
    prev = _estimate(0.0, x, P)
    cur = _estimate(0.2, x, P)
    pose_tri, vel_tri = odometry_covariances(prev, cur)
    samples = rng.multivariate_normal(x, P, size=5000)
    exported = []
    for s in samples:
        p = frd_pose(_estimate(0.2, s))
        exported.append([*p.position, p.roll, p.pitch, p.yaw])
    emp = np.cov(np.array(exported).T)
    # Sampling error of a covariance with 5000 samples: ~ sqrt(2/5000) ~ 2% of the scale.
    scale = np.sqrt(np.outer(np.diag(emp), np.diag(emp)))
    np.testing.assert_allclose(np.array(pose_tri), np.array(upper_triangle(emp)), atol=float(0.06 * scale.max()))
    assert not math.isnan(vel_tri[0])
    # Linear-velocity block: A P_vv A^T with A = D R^T (attitude held at the mean: first order).
    a = D @ euler_to_matrix(0.05, -0.05, 0.4).T
    vel_block = a @ P[3:6, 3:6] @ a.T
    assert [vel_tri[0], vel_tri[6], vel_tri[11]] == pytest.approx(list(np.diag(vel_block)), rel=1e-12)


def test_velocity_covariance_unknown_on_the_first_sample():
    """Without a previous estimate the angular rates are unknown: first value NaN (ODOMETRY rule)."""
    _, vel = odometry_covariances(None, _estimate(0.0, np.zeros(10)))
    assert math.isnan(vel[0])


def test_geodetic_projection_against_the_wgs84_radii():
    """1 km north at 45°: the latitude changes by 1000 / M(45°) rad (M = 6367381.8 m)."""
    origin = LabOrigin(lat_deg=45.0, lon_deg=5.0, alt_m=200.0, heading=0.0)
    lat, lon, alt = world_to_geodetic(np.array([1000.0, 0.0, 3.0]), origin)
    m45 = 6378137.0 * (1 - 6.69437999014e-3) / (1 - 6.69437999014e-3 * 0.5) ** 1.5
    assert lat - 45.0 == pytest.approx(math.degrees(1000.0 / m45), rel=1e-9)
    assert lon == 5.0 and alt == 203.0
    # World y is left of x: with x north, +y is west (longitude decreases).
    _, lon_w, _ = world_to_geodetic(np.array([0.0, 10.0, 0.0]), origin)
    assert lon_w < 5.0


def test_lab_heading_rotates_positions_velocities_and_compass():
    """World x pointing east (heading 90°): +x goes east, +y north; yaw +90° (left turn) faces north."""
    origin = LabOrigin(lat_deg=0.0, lon_deg=0.0, alt_m=0.0, heading=math.pi / 2)
    lat, lon, _ = world_to_geodetic(np.array([10.0, 0.0, 0.0]), origin)
    assert lat == pytest.approx(0.0, abs=1e-12) and lon > 0.0
    lat, lon, _ = world_to_geodetic(np.array([0.0, 10.0, 0.0]), origin)
    assert lat > 0.0 and lon == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(ned_velocity(np.array([1.0, 0.0, 0.5]), origin), [0.0, 1.0, -0.5], atol=1e-12)
    assert compass_heading(0.0, origin) == pytest.approx(math.pi / 2)
    assert compass_heading(math.pi / 2, origin) == pytest.approx(0.0, abs=1e-12)
    assert compass_heading(-math.pi / 2, origin) == pytest.approx(math.pi)


def _matrix_oracle(prev, cur):
    """The export as matrix products of the frames helpers (the closed forms' specification)."""
    x, P = cur.x, cur.P
    r = euler_to_matrix(*x[6:9])
    q = flu_to_frd_quaternion(matrix_to_quaternion(r))
    euler = flu_to_frd_euler(*x[6:9])
    v_body = flu_to_frd_vector(r.T @ x[3:6])
    w = np.array([[1.0, 0.0, -math.sin(x[7])], [0.0, math.cos(x[6]), math.sin(x[6]) * math.cos(x[7])],
                  [0.0, -math.sin(x[6]), math.cos(x[6]) * math.cos(x[7])]])
    j = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
    idx = [0, 1, 2, 6, 7, 8]
    pose_cov = upper_triangle(j @ P[np.ix_(idx, idx)] @ j)
    if prev is None:
        return q, euler, v_body, None, pose_cov, None
    dt = cur.t - prev.t
    euler_rates = np.array([(x[6] - prev.x[6]) / dt, (x[7] - prev.x[7]) / dt, x[9]])
    var = np.array([(P[6, 6] + prev.P[6, 6]) / dt**2, (P[7, 7] + prev.P[7, 7]) / dt**2, P[9, 9]])
    a = D @ r.T
    vel = np.zeros((6, 6))
    vel[:3, :3] = a @ P[3:6, 3:6] @ a.T
    vel[3:, 3:] = D @ w @ np.diag(var) @ w.T @ D
    return q, euler, v_body, D @ w @ euler_rates, pose_cov, upper_triangle(vel)


def test_closed_forms_equal_the_frames_matrix_products():
    """frd_pose / body_rates_frd / odometry_covariances equal the frames-helper matrix products (1e-12)."""
    rng = np.random.default_rng(7)
    for k in range(300):
        x0 = np.concatenate([rng.normal(0, 2, 6), rng.uniform(-1.2, 1.2, 2), rng.uniform(-4, 4, 1), rng.normal(0, 1, 1)])
        x1 = x0 + rng.normal(0, 0.05, 10)
        prev = _estimate(0.0, x0, _random_spd(rng))
        cur = _estimate(0.1, x1, _random_spd(rng))
        for p in (prev, None):
            q, euler, v_body, rates, pose_cov, vel_cov = _matrix_oracle(p, cur)
            pose = frd_pose(cur)
            # Both quaternion signs are the same rotation; each side picks w >= 0.
            np.testing.assert_allclose(pose.quaternion, q, atol=1e-12)
            np.testing.assert_allclose((pose.roll, pose.pitch, pose.yaw), euler, atol=1e-12)
            np.testing.assert_allclose(pose.position, D @ x1[:3], atol=1e-12)
            np.testing.assert_allclose(pose.velocity, D @ x1[3:6], atol=1e-12)
            np.testing.assert_allclose(velocity_body_frd(cur), v_body, atol=1e-12)
            pose_tri, vel_tri = odometry_covariances(p, cur)
            np.testing.assert_allclose(pose_tri, pose_cov, atol=1e-12)
            if p is None:
                assert math.isnan(vel_tri[0]) and vel_tri[1:] == [0.0] * 20
                assert math.isnan(body_rates_frd(p, cur)[0])
            else:
                # Rates of 0.05 rad / 0.1 s and variances / dt^2 = 100 P: scale the tolerance.
                np.testing.assert_allclose(body_rates_frd(p, cur), rates, atol=1e-11)
                np.testing.assert_allclose(vel_tri, vel_cov, atol=1e-10)


def test_is_finite_sees_a_single_non_finite_entry_anywhere():
    """One NaN or inf in x or in any P entry (also off-diagonal) makes the estimate non-finite."""
    from labdrone.telemetry.export import is_finite

    base = _estimate(0.0, np.zeros(10))
    assert is_finite(base)
    for where in [("x", 9), ("P", (3, 7)), ("P", (9, 0))]:
        for bad in (math.nan, math.inf, -math.inf):
            x, P = base.x.copy(), base.P.copy()
            (x if where[0] == "x" else P)[where[1]] = bad
            assert not is_finite(StateEstimate(0.0, x, P, "world")), (where, bad)
