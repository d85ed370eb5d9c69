"""Stage 1 of the mission (thesis §3.8.2): an up/down manoeuvre fixes the map scale, then the
world source localises the drone; and the map alignment's transform chain."""

import math

import numpy as np
import pytest

from labdrone.drone.types import VisualPose
from labdrone.estimation.estimator import Estimator
from labdrone.geometry import (FRONT_CAMERA_TO_BODY_ROTATION, camera_to_body,
                                        matrix_to_euler, pose_to_transform, rot_x, rot_z)
from labdrone.estimation.map_alignment import MapAlignment
from labdrone.estimation.model import ProcessNoise
from labdrone.estimation.synthetic import FlightScript, SensorNoise, generate_flight, replay

Q_TRUTH = ProcessNoise(accel_xy=0.1, accel_z=0.1, tilt=0.01, yaw_accel=0.1)
C2B = camera_to_body(FRONT_CAMERA_TO_BODY_ROTATION, np.array([0.2, 0.0, 0.0]))


def test_up_down_manoeuvre_recovers_the_map_scale_then_localises():
    """Up/down between 0.8 and 1.8 m: lam within 2% of the true 2.5, 'good', then the world
    source corrects the filter with a position RMSE under 8 cm over the last 8 s."""
    setpoints = ((0.0, (0.0, 0.0, 1.0, 0.0)),) + tuple(
        (2.0 + 4 * k, (0.0, 0.0, 1.8 if k % 2 == 0 else 0.8, 0.0)) for k in range(7))
    script = FlightScript(duration=30.0, setpoints=setpoints, map_scale=2.5)
    noise = SensorNoise(visual_xy=0.03, visual_z=0.03, visual_angle=math.radians(1.0))
    fl = generate_flight(script, seed=0, process_noise_truth=Q_TRUTH, sensor_noise=noise)
    est = Estimator(noise=noise.measurement_noise(), process_noise=Q_TRUTH, frames_to_align=10)
    est.reset(position=np.array(script.start[:3]), yaw=script.start[3])
    res = replay(fl, est)
    assert est.map_scale.scale == pytest.approx(2.5, rel=0.02)
    assert est.map_scale.good and est.map_scale.accuracy < 0.03
    assert est.active_source == "world" and est.accepted["world"] > 300
    first_world = min(c.t for c in est.corrections if c.accepted)
    assert first_world < 15.0  # scale good after a few 2-3 s intervals
    truth = np.array([fl.truth_at(t + 0.1) for t in res.t])
    last = res.t > script.duration - 8.0
    err = res.predicted[last, :3] - truth[last, :3]
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.08


def _map_pose(t, b2w, lam, w2m_rot, offset, tracking=True):
    c2w = b2w @ C2B
    return VisualPose(t_capture=t, position_map=lam * (w2m_rot @ c2w[:3, 3]) + offset,
                      camera_to_map=w2m_rot @ c2w[:3, :3], tracking=tracking, quality=1.0, source="t")


def test_alignment_maps_visual_poses_back_to_the_world():
    """With exact poses, the aligned map gives back every body pose (1e-9), for a tilted, rotated,
    offset and scaled map; a scale change with keep_present leaves the newest pose in place."""
    rng = np.random.default_rng(0)
    w2m = rot_z(1.2) @ rot_x(0.3)
    offset, lam = np.array([3.0, -1.0, 0.5]), 1.7
    align = MapAlignment(C2B, frames_to_align=3)
    poses = [pose_to_transform(rng.normal(0, 1, 3), *rng.uniform(-0.2, 0.2, 2), rng.uniform(-3, 3))
             for _ in range(10)]
    for k, b2w in enumerate(poses[:3]):
        align.track(_map_pose(k, b2w, lam, w2m, offset), b2w, lam)
    assert align.usable
    for k, b2w in enumerate(poses[3:]):
        p, roll, pitch, yaw = align.body_pose_world(_map_pose(k, b2w, lam, w2m, offset))
        np.testing.assert_allclose(p, b2w[:3, 3], atol=1e-9)
        np.testing.assert_allclose((roll, pitch, yaw), matrix_to_euler(b2w[:3, :3]), atol=1e-9)
    newest = _map_pose(20, poses[-1], lam, w2m, offset)
    before = align.body_pose_world(newest)[0]
    align.set_scale(2.0 * lam, newest.position_map, keep_present=True)
    np.testing.assert_allclose(align.body_pose_world(newest)[0], before, atol=1e-9)
    # camera displacements from the newest pose are now halved (rotations are unaffected)
    other = _map_pose(21, poses[3], lam, w2m, offset)
    lever = C2B[:3, 3]
    cam_true = [b[:3, :3] @ lever + b[:3, 3] for b in (poses[3], poses[-1])]
    cam_est_other = align.body_pose_world(other)[0] + poses[3][:3, :3] @ lever
    cam_est_newest = before + poses[-1][:3, :3] @ lever
    np.testing.assert_allclose(cam_est_other - cam_est_newest, 0.5 * (cam_true[0] - cam_true[1]), atol=1e-9)


def test_tracking_loss_requires_consecutive_frames_again():
    """After a lost frame the source is usable only after frames_to_align tracked frames."""
    align = MapAlignment(C2B, frames_to_align=3)
    b2w = pose_to_transform(np.zeros(3), 0.0, 0.0, 0.0)
    for k in range(3):
        align.track(_map_pose(k, b2w, 1.0, np.eye(3), np.zeros(3)), b2w, 1.0)
    assert align.usable
    align.track(_map_pose(3, b2w, 1.0, np.eye(3), np.zeros(3), tracking=False), b2w, 1.0)
    assert not align.usable
    for k in range(2):
        align.track(_map_pose(4 + k, b2w, 1.0, np.eye(3), np.zeros(3)), b2w, 1.0)
    assert not align.usable
    align.track(_map_pose(6, b2w, 1.0, np.eye(3), np.zeros(3)), b2w, 1.0)
    assert align.usable
