"""The SLAM sensor model: map scale/offset/yaw, noise, drift, loss conditions, re-initialisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.drone.sim.config import SlamSensorConfig
from labdrone.drone.sim.slam_sensor import SOURCE_NAME, SimSlamSensor
from labdrone.drone.types import CameraId, Command
from labdrone.geometry import make_transform, rot_z, rotation_angle

from .conftest import goto_on_truth

RNG_TEXTURE = np.random.default_rng(99)
TEXTURED = RNG_TEXTURE.integers(0, 256, size=(72, 128)).astype(np.uint8)
PLAIN = np.full((72, 128), 140, np.uint8)


def _pose(rng):
    r = rot_z(rng.uniform(-math.pi, math.pi)) @ np.array([[0, 0, 1.0], [-1, 0, 0], [0, -1, 0]])
    return make_transform(r, rng.uniform([-1, -2, 0.5], [5, 2, 2.5]))


def _track(sensor, t0, poses, thumb=TEXTURED, dt=1 / 30):
    out = []
    for i, c2w in enumerate(poses):
        out.append(sensor.observe(t0 + i * dt, c2w, yaw_rate=0.0, thumbnail=thumb))
    return out


def test_noise_free_map_is_the_configured_similarity():
    """Without noise or drift, p_map = s Rz(yaw) p + o and camera_to_map = Rz(yaw) R exactly."""
    cfg = SlamSensorConfig(position_noise_m=0.0, angle_noise_deg=0.0, drift_per_m=0.0, relocalise_s=0.0)
    sensor = SimSlamSensor(cfg, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    poses = [_pose(rng) for _ in range(20)]
    out = _track(sensor, 0.0, poses)
    rz = rot_z(math.radians(cfg.yaw_deg))
    for pose, c2w in zip(out, poses):
        assert pose.tracking and pose.source == SOURCE_NAME and pose.map_id == 0
        np.testing.assert_allclose(pose.position_map, cfg.scale * rz @ c2w[:3, 3] + np.array(cfg.offset), atol=1e-12)
        np.testing.assert_allclose(pose.camera_to_map, rz @ c2w[:3, :3], atol=1e-12)


def test_noisy_poses_give_back_the_scale_and_noise_levels():
    """A least-squares similarity fit of noisy poses recovers the scale (1 %) and the noise std (10 %)."""
    cfg = SlamSensorConfig(drift_per_m=0.0, relocalise_s=0.0)
    sensor = SimSlamSensor(cfg, np.random.default_rng(3))
    rng = np.random.default_rng(4)
    poses = [_pose(rng) for _ in range(1500)]
    out = _track(sensor, 0.0, poses)
    p_w = np.array([c[:3, 3] for c in poses])
    p_m = np.array([o.position_map for o in out])
    # Umeyama: scale = trace(S D) / var(world)
    mw, mm = p_w.mean(0), p_m.mean(0)
    u, d, vt = np.linalg.svd((p_m - mm).T @ (p_w - mw) / len(p_w))
    scale = d.sum() / ((p_w - mw) ** 2).sum(1).mean()
    assert scale == pytest.approx(cfg.scale, rel=0.01)
    rz = rot_z(math.radians(cfg.yaw_deg))
    residual = (p_m - np.array(cfg.offset)) / cfg.scale - p_w @ rz.T
    assert residual.std(axis=0) == pytest.approx([cfg.position_noise_m] * 3, rel=0.1)
    angles = [math.degrees(rotation_angle((rz @ c[:3, :3]).T @ o.camera_to_map)) for c, o in zip(poses, out)]
    # |N3(0, sigma)| has mean sigma * 2 sqrt(2/pi)
    assert np.mean(angles) == pytest.approx(cfg.angle_noise_deg * 2 * math.sqrt(2 / math.pi), rel=0.1)


def test_featureless_view_and_fast_yaw_lose_tracking_until_relocalised():
    """A plain view or a yaw rate above the limit loses tracking; it comes back after relocalise_s, same map."""
    cfg = SlamSensorConfig(relocalise_s=0.5)
    sensor = SimSlamSensor(cfg, np.random.default_rng(5))
    c2w = _pose(np.random.default_rng(6))
    assert not sensor.observe(0.0, c2w, yaw_rate=0.0, thumbnail=TEXTURED).tracking  # initialising
    assert sensor.observe(0.6, c2w, yaw_rate=0.0, thumbnail=TEXTURED).tracking
    lost = sensor.observe(0.7, c2w, yaw_rate=0.0, thumbnail=PLAIN)
    assert not lost.tracking and lost.quality == 0.0
    assert not sensor.observe(0.9, c2w, yaw_rate=0.0, thumbnail=TEXTURED).tracking
    back = sensor.observe(1.45, c2w, yaw_rate=0.0, thumbnail=TEXTURED)
    assert back.tracking and back.map_id == 0
    fast = math.radians(cfg.lost_yaw_rate_deg_s + 5)
    assert not sensor.observe(1.5, c2w, yaw_rate=fast, thumbnail=TEXTURED).tracking
    assert SimSlamSensor.featureless_share(PLAIN, cfg.min_contrast) == 1.0
    assert SimSlamSensor.featureless_share(TEXTURED, cfg.min_contrast) == 0.0


def test_long_loss_reinitialises_a_new_map_at_the_current_camera():
    """After a loss longer than reinit_after_s the map restarts: new map_id, a scale in range, origin here."""
    cfg = SlamSensorConfig(relocalise_s=0.2, reinit_after_s=2.0, position_noise_m=0.0, drift_per_m=0.0)
    sensor = SimSlamSensor(cfg, np.random.default_rng(7))
    c2w = _pose(np.random.default_rng(8))
    _track(sensor, 0.0, [c2w] * 10)
    sensor.observe(0.5, c2w, yaw_rate=0.0, thumbnail=PLAIN)
    sensor.observe(3.0, c2w, yaw_rate=0.0, thumbnail=TEXTURED)
    pose = sensor.observe(3.3, c2w, yaw_rate=0.0, thumbnail=TEXTURED)
    assert pose.tracking and pose.map_id == 1 and len(sensor.maps) == 2
    lo, hi = cfg.reinit_scale_range
    assert lo <= sensor.map.scale <= hi and sensor.map.scale != cfg.scale
    np.testing.assert_allclose(pose.position_map, 0.0, atol=1e-12)  # the new map starts at the camera


def test_drift_grows_with_the_square_root_of_distance():
    """Drift is a random walk in distance: after D metres its std per axis is drift_per_m sqrt(D) (map units / scale)."""
    cfg = SlamSensorConfig(position_noise_m=0.0, angle_noise_deg=0.0, drift_per_m=0.05, relocalise_s=0.0)
    rz = rot_z(math.radians(cfg.yaw_deg))
    finals = []
    for seed in range(200):
        sensor = SimSlamSensor(cfg, np.random.default_rng(seed))
        poses = [make_transform(np.eye(3), [0.2 * i, 0.0, 1.0]) for i in range(21)]  # 4 m
        last = _track(sensor, 0.0, poses)[-1]
        finals.append((last.position_map - np.array(cfg.offset)) / cfg.scale - rz @ poses[-1][:3, 3])
    std = np.array(finals).std(axis=0)
    # 200 samples: the std estimate is good to ~5 % (1 sigma); the step size does not matter
    assert std == pytest.approx([cfg.drift_per_m * math.sqrt(4.0)] * 3, rel=0.15)


def test_in_flight_poses_carry_the_frame_time_and_arrive_after_the_video_delay(make_drone, flight):
    """Poses are stamped with the frame's capture time, arrive after video delay + processing, and fit
    the true camera centres through the configured map similarity."""
    drone = make_drone(seed=31, slam={"drift_per_m": 0.0})
    f = flight(drone)
    f.takeoff(4.0)
    arrivals = {}
    t = f.t
    while t < 9.0:
        t += 1 / 30
        drone.send(Command(yaw=0.05, gaz=0.1))
        drone.step_to(t)
        for p in drone.poll_visual_poses():
            arrivals[p.t_capture] = (t, p)
    frames = {r.t_capture: r for r in drone.truth.frames if r.t_received is not None}
    tracked = [(tp, p) for tp, p in arrivals.values() if p.tracking]
    assert len(tracked) > 100
    cfg = drone.lab.sim.slam
    rz = rot_z(math.radians(cfg.yaw_deg))
    for t_poll, p in tracked:
        rec = frames[p.t_capture]  # stamped with an actual frame's capture time
        assert t_poll - p.t_capture >= drone.lab.sim.video.delay_s
        expected = cfg.scale * rz @ rec.camera_to_world[:3, 3] + np.array(cfg.offset)
        assert np.linalg.norm(p.position_map - expected) < 5 * cfg.position_noise_m * cfg.scale


def test_bottom_camera_or_fast_yaw_stop_the_slam_poses(make_drone, flight):
    """With the bottom camera streaming no poses come; a 100 deg/s yaw turn reports tracking lost."""
    drone = make_drone(seed=32)
    f = flight(drone)
    f.takeoff(5.0)
    assert any(p.tracking for p in f.poses)
    drone.select_camera(CameraId.BOTTOM)
    f.run(6.0, Command.hover_command())
    n = len(f.poses)
    f.run(8.0, Command.hover_command())
    assert len(f.poses) == n  # nothing from the bottom camera
    drone.select_camera(CameraId.FRONT)
    f.run(10.0, Command.hover_command())
    assert f.poses[-1].tracking
    f.run(11.0, Command(yaw=1.0))  # 1.75 rad/s = 100 deg/s
    during = [p for p in f.poses if 10.5 < p.t_capture < 10.9]
    assert during and not any(p.tracking for p in during)


def test_facing_a_plain_bench_side_up_close_loses_tracking(make_drone, flight):
    """Low in front of the instrument bench's plain side (0.35 m away), the view is featureless: lost."""
    drone = make_drone(seed=33)
    f = flight(drone)
    f.takeoff(4.0)
    f.run(16.0, goto_on_truth(drone, (4.95, 0.4, 0.45)))
    late = [p for p in f.poses if p.t_capture > 14.0]
    assert late and not any(p.tracking for p in late)
    assert any(p.tracking for p in f.poses if p.t_capture < 8.0)  # it did track on the way
    assert not drone.truth.events_of("collision")


# ------------------------------------------------------------------ degradation near a planar instrument
PLANAR = dict(planar_onset_share=0.02, planar_lost_share=0.05, planar_noise_gain=4.0, planar_drift_gain=0.0,
              planar_jump_m=0.0, planar_jump_rate_hz=0.0, relocalise_s=0.0, drift_per_m=0.0)


def _residual_std(cfg, share, n=1200, seed=21):
    sensor = SimSlamSensor(cfg, np.random.default_rng(seed))
    c2w = _pose(np.random.default_rng(seed + 1))
    out = [sensor.observe(i / 30, c2w, yaw_rate=0.0, thumbnail=TEXTURED, planar_share=share) for i in range(n)]
    rz = rot_z(math.radians(cfg.yaw_deg))
    p = np.array([o.position_map for o in out if o.tracking])
    return ((p - np.array(cfg.offset)) / cfg.scale - rz @ c2w[:3, 3]).std(axis=0), out


def test_default_config_ignores_the_planar_share():
    """The shipped defaults (onset = lost = 1.0) leave the model as it was: the same poses with any
    planar share below 1."""
    cfg = SlamSensorConfig()
    a = _track(SimSlamSensor(cfg, np.random.default_rng(8)), 0.0, [_pose(np.random.default_rng(9))] * 40)
    sensor = SimSlamSensor(cfg, np.random.default_rng(8))
    c2w = _pose(np.random.default_rng(9))
    b = [sensor.observe(i / 30, c2w, yaw_rate=0.0, thumbnail=TEXTURED, planar_share=0.9) for i in range(40)]
    for pa, pb in zip(a, b):
        assert pa.tracking == pb.tracking
        np.testing.assert_array_equal(pa.position_map, pb.position_map)


def test_noise_grows_with_the_planar_share_and_tracking_is_lost_above_the_limit():
    """Below the onset the noise is the configured one; half-way (d = 0.5) it is 1 + 4 * 0.5 = 3x
    (10 %: the std of 1200 samples); above planar_lost_share every frame is lost."""
    cfg = SlamSensorConfig(**PLANAR)
    clear, _ = _residual_std(cfg, 0.01)
    half, _ = _residual_std(cfg, 0.035)
    assert clear == pytest.approx([cfg.position_noise_m] * 3, rel=0.1)
    assert half == pytest.approx([3.0 * cfg.position_noise_m] * 3, rel=0.1)
    sensor = SimSlamSensor(cfg, np.random.default_rng(3))
    c2w = _pose(np.random.default_rng(4))
    assert sensor.observe(0.0, c2w, yaw_rate=0.0, thumbnail=TEXTURED, planar_share=0.0).tracking
    lost = [sensor.observe(0.1 + i / 30, c2w, yaw_rate=0.0, thumbnail=TEXTURED, planar_share=0.06) for i in range(30)]
    assert not any(p.tracking for p in lost)
    assert sensor.observe(1.2, c2w, yaw_rate=0.0, thumbnail=TEXTURED, planar_share=0.0).tracking  # back


def test_jumps_come_at_their_rate_and_leave_with_the_degradation():
    """Full degradation, 2 jumps/s of 5 cm: about 2 per second over 20 s (Poisson, 120 s: within
    25 %); the pose is off by them while degraded and back on the map (noise-free here) once the
    view is clear."""
    cfg = SlamSensorConfig(**{**PLANAR, "planar_lost_share": 0.06, "planar_noise_gain": 0.0,
                              "planar_jump_m": 0.05, "planar_jump_rate_hz": 2.0},
                           position_noise_m=0.0, angle_noise_deg=0.0)
    sensor = SimSlamSensor(cfg, np.random.default_rng(12))
    c2w = _pose(np.random.default_rng(13))
    expected = cfg.scale * rot_z(math.radians(cfg.yaw_deg)) @ c2w[:3, 3] + np.array(cfg.offset)
    out = [sensor.observe(i / 30, c2w, yaw_rate=0.0, thumbnail=TEXTURED, planar_share=0.059) for i in range(3600)]
    assert sensor.jumps == pytest.approx(2.0 * 0.98 * 120, rel=0.25)  # d = (0.059 - 0.02) / 0.04
    assert np.linalg.norm(out[-1].position_map - expected) > 0.0
    clear = sensor.observe(3600 / 30, c2w, yaw_rate=0.0, thumbnail=TEXTURED, planar_share=0.0)
    np.testing.assert_allclose(clear.position_map, expected, atol=1e-12)


def test_planar_thresholds_are_validated():
    with pytest.raises(ValueError, match="planar_onset_share"):
        SlamSensorConfig(planar_onset_share=0.1, planar_lost_share=0.05)
