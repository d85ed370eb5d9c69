"""The camera pipeline: noise, exposure, motion blur, corruption, drops, delays, newest-frame delivery."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labdrone.drone.sim.camera import CameraPipeline
from labdrone.drone.sim.config import VideoConfig
from labdrone.drone.types import CameraId, Command
from labdrone.geometry import concat, pose_to_transform


def _pose(lab, position=(4.05, 0.9, 1.05), yaw=0.0):
    return concat(lab.front_camera.camera_to_body, pose_to_transform(np.array(position), 0.0, 0.0, yaw))


def _pipeline(lab, renderer, seed=0, **video):
    return CameraPipeline(lab.front_camera, VideoConfig(**video), renderer, np.random.default_rng(seed))


def test_sensor_noise_has_the_configured_std(lab, shared_renderer):
    """Developed minus gain x clean render has std noise_std (plus the 1/12 grey-level rounding variance)."""
    pipe = _pipeline(lab, shared_renderer, noise_std=3.0, exposure_drift=0.0, corrupt_probability=0.0)
    c2w = _pose(lab)
    clean = shared_renderer.render("front", c2w, t=0.5).astype(float)
    diffs = []
    for _ in range(5):
        ticket = pipe.take(0.5, 0.6, c2w, np.zeros(3), lab.front_camera.camera_to_body)
        img = pipe.develop(ticket).image.astype(float)
        inner = (clean > 20) & (clean < 200)  # away from saturation
        diffs.append((img - np.rint(clean * ticket.gain))[inner])
    d = np.concatenate(diffs)
    assert d.mean() == pytest.approx(0.0, abs=0.05)
    assert d.std() == pytest.approx(math.sqrt(3.0 ** 2 + 1 / 12), rel=0.03)


def test_auto_exposure_gain_follows_its_drift(lab, shared_renderer):
    """The frame gain is 1 + exposure_drift sin(2 pi t / period + phase) within the 0.5 % wobble."""
    pipe = _pipeline(lab, shared_renderer, exposure_drift=0.2, exposure_period_s=10.0)
    c2w = _pose(lab)
    gains = np.array([pipe.take(t, t, c2w, np.zeros(3), lab.front_camera.camera_to_body).gain
                      for t in np.arange(0.0, 20.0, 0.05)])
    assert gains.max() == pytest.approx(1.2, abs=0.012) and gains.min() == pytest.approx(0.8, abs=0.012)
    spectrum = np.abs(np.fft.rfft(gains - gains.mean()))
    assert np.argmax(spectrum) == 2  # two periods in 20 s


def test_motion_blur_grows_with_the_angular_rate(lab, shared_renderer):
    """Blur length is f |omega_perp| t_exp; the image loses high frequencies as the yaw rate grows."""
    pipe = _pipeline(lab, shared_renderer, noise_std=0.0, exposure_drift=0.0, exposure_time_s=0.01,
                     corrupt_probability=0.0)
    c2w = _pose(lab)
    body = lab.front_camera.camera_to_body
    sharp = []
    for rate in (0.0, 1.0, 3.0):
        ticket = pipe.take(0.0, 0.0, c2w, np.array([0.0, 0.0, rate]), body)  # yaw: about camera -y
        assert pipe.blur_length(ticket.omega_camera) == pytest.approx(0.5 * (lab.front_camera.fx + lab.front_camera.fy)
                                                                       * rate * 0.01)
        img = pipe.develop(ticket).image
        f = img.astype(np.float64)
        sharp.append((cv2.Sobel(f, cv2.CV_64F, 2, 0).var(), cv2.Sobel(f, cv2.CV_64F, 0, 2).var()))
    sharp = np.array(sharp)  # rows: rate; columns: d2/du2, d2/dv2 energy
    # yawing moves the image along u: 0, 5.7, 17 px of blur remove the u detail, much less the v detail
    assert sharp[0, 0] > 2.0 * sharp[1, 0] and sharp[1, 0] > 2.0 * sharp[2, 0], sharp
    assert sharp[2, 1] / sharp[0, 1] > 3.0 * sharp[2, 0] / sharp[0, 0], sharp
    # rotation about the optical axis is not blurred by this model
    roll_ticket = pipe.take(0.0, 0.0, c2w, np.array([3.0, 0.0, 0.0]), body)
    assert pipe.blur_length(roll_ticket.omega_camera) == pytest.approx(0.0, abs=1e-9)


def test_corrupted_frames_smear_from_a_macroblock_row_down(lab, shared_renderer):
    """A corrupted frame equals the clean one above its first bad macroblock row and differs below."""
    pipe = _pipeline(lab, shared_renderer, seed=3, corrupt_probability=0.5, noise_std=0.0, exposure_drift=0.0)
    c2w = _pose(lab)
    tickets = [pipe.take(0.0, 0.0, c2w, np.zeros(3), lab.front_camera.camera_to_body) for _ in range(200)]
    bad = [tk for tk in tickets if tk.corrupt_row is not None]
    assert len(bad) / len(tickets) == pytest.approx(0.5, abs=4 * math.sqrt(0.25 / 200))
    tk = next(t for t in bad if 32 <= t.corrupt_row <= 300 and abs(t.corrupt_shift) > 8)
    img = pipe.develop(tk).image
    clean = np.clip(np.rint(shared_renderer.render("front", c2w).astype(float) * tk.gain), 0, 255)
    assert np.abs(img[:tk.corrupt_row].astype(float) - clean[:tk.corrupt_row]).max() <= 1.0
    assert np.abs(img[tk.corrupt_row:].astype(float) - clean[tk.corrupt_row:]).mean() > 5.0
    assert tk.corrupt_row % 16 == 0


def test_video_drops_delays_and_newest_frame_delivery(make_drone, flight):
    """Dropped share and delays match sim.video; latest_frame gives the newest arrival and then None."""
    drone = make_drone(seed=41, video={"drop_probability": 0.1})
    f = flight(drone)
    f.run(20.0)
    rec = drone.truth.frames
    dropped = sum(r.t_received is None for r in rec) / len(rec)
    assert dropped == pytest.approx(0.1, abs=4 * math.sqrt(0.09 / len(rec)))
    delays = np.array([r.t_received - r.t_capture for r in rec if r.t_received is not None])
    vid = drone.lab.sim.video
    assert delays.min() >= vid.delay_s - 1e-12
    assert delays.mean() == pytest.approx(vid.delay_s + vid.jitter_s * math.sqrt(2 / math.pi), abs=0.004)
    arrived = [r for r in rec if r.t_received is not None and r.t_received <= drone.t]
    newest = max(arrived, key=lambda r: r.t_received)
    frame = drone.latest_frame()
    assert frame is not None and frame.seq == newest.seq and frame.t_capture == newest.t_capture
    assert frame.camera == CameraId.FRONT and frame.image.dtype == np.uint8
    assert drone.latest_frame() is None  # nothing new since


def test_instrument_in_a_developed_frame_still_fits_the_true_homography(make_drone, flight):
    """With noise and exposure on, the oscilloscope in a delivered frame sits where the true H of the
    frame's true pose puts it (the perception tests' oracle)."""
    drone = make_drone(seed=42, video={"drop_probability": 0.0, "corrupt_probability": 0.0})
    f = flight(drone)
    f.takeoff(4.0)
    f.run(6.0, Command.hover_command())
    frame = drone.latest_frame()
    rec = next(r for r in drone.truth.frames if r.seq == frame.seq and r.camera == frame.camera)
    inst = drone.lab.instrument("oscilloscope")
    h = drone.renderer.plane_homography(inst.name, "front", rec.camera_to_world, t=frame.t_capture)
    tex = drone.renderer.texture(inst.name, t=frame.t_capture)
    corners = cv2.perspectiveTransform(np.array([[[0, 0], [tex.shape[1], 0], [tex.shape[1], tex.shape[0]],
                                                 [0, tex.shape[0]]]], float), h)[0]
    # the oscilloscope is ~5.7 m ahead: about 40 px wide, inside the image
    assert (corners[:, 0] > 0).all() and (corners[:, 0] < 640).all()
    assert 25 < corners[1, 0] - corners[0, 0] < 60
    th, tw = tex.shape
    back = cv2.warpPerspective(frame.image, np.linalg.inv(h), (tw, th)).astype(float)
    ncc = np.corrcoef(back[30:-30, 30:-30].ravel(), tex[30:-30, 30:-30].astype(float).ravel())[0, 1]
    assert ncc > 0.6, ncc


def test_rolling_shutter_shears_the_image_while_yawing(lab, shared_renderer):
    """Yawing left at w: row v is displaced by -f w_y T_r (v - H/2) / H along u; the middle row stays."""
    pipe = _pipeline(lab, shared_renderer, noise_std=0.0, exposure_drift=0.0, exposure_time_s=0.0,
                     corrupt_probability=0.0, rolling_shutter_s=0.03)
    c2w = _pose(lab)
    body = lab.front_camera.camera_to_body
    ticket = pipe.take(0.0, 0.0, c2w, np.array([0.0, 0.0, 1.5]), body)  # 1.5 rad/s yaw, left
    img = pipe.develop(ticket).image.astype(float)
    clean = shared_renderer.render("front", c2w).astype(float) * ticket.gain
    cam = lab.front_camera
    w_y = ticket.omega_camera[1]
    assert w_y == pytest.approx(-1.5)  # body yaw (z up) is about camera -y
    per_row = -cam.fx * w_y * 0.03 / cam.height  # 0.071 px of u per row
    mid = cam.height / 2.0  # the row read at t_capture (not cy)
    for v in (30, int(mid), 330):
        expected = per_row * (v - mid)
        # find the u shift of the row by cross-correlating it with the clean row
        row, ref = img[v, 100:540], clean[v]
        shifts = np.arange(-25, 26)
        errs = [np.abs(row - ref[100 - s:540 - s]).mean() for s in shifts]
        assert shifts[int(np.argmin(errs))] == pytest.approx(expected, abs=1.0), (v, expected)
    assert pipe.rolling_shutter_affine(np.zeros(3)) is None
