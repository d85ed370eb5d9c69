"""Acceptance through the simulator's camera pipeline: `SimDrone` frames as the mission gets them.

Unlike test_sim_acceptance.py (idealised `Renderer.render` frames plus Gaussian noise), these frames
come from a flying `labdrone.drone.sim.SimDrone`: rolling shutter, motion blur, auto-exposure
drift, sensor noise, corrupted H.264 slices and dropped frames, fetched with ``latest_frame()``.
The truth is the simulator's own record of each frame (``drone.truth.frames``: the camera pose at
exposure). A test pilot flies the drone from the true state (it stands in for the autopilot; the
perception under test never sees the truth). The camera's angular rate, when a test passes it to
the tracker, is the true one (finite differences of the true attitude), as a gyro would give it.
Flights and truth come from `labdrone.drone.sim.capture` (shared with bench_perception.py).

Figures are printed (``pytest -s``); measured values are in the comments beside the bounds.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from scipy.stats import chi2

from labdrone.drone.sim import SimDrone
from labdrone.drone.sim.capture import hold_in_front, stream_frames
from labdrone.drone.types import Command
from labdrone.lab import HomeConfig, default_lab_path, load_lab
from labdrone.perception import (
    CameraModel,
    PlanarTracker,
    TrackerParams,
    TrackStatus,
    pose_difference,
    template_from_config,
)


def fly_in_front(seed, distance, *, yaw_amplitude_deg=0.0, n_frames=90):
    """The drone holding ``distance`` m in front of the oscilloscope, 5 cm above its centre, yawing
    sinusoidally by ``yaw_amplitude_deg`` with a 3 s period (12 deg: up to 25 deg/s); the front
    frames it fetched after 6 s (take-off and climb), with their truth."""
    return hold_in_front(load_lab(default_lab_path()), "oscilloscope", seed=seed, distance=distance,
                         n_frames=n_frames, yaw_amplitude_deg=yaw_amplitude_deg)


def make_tracker(lab):
    """The oscilloscope tracker as the mission should build it for the simulator."""
    inst = lab.instrument("oscilloscope")
    camera = CameraModel.from_config(lab.front_camera, images_are_pinhole=None)
    return PlanarTracker(template_from_config(inst), camera,
                         params=TrackerParams.for_camera(lab.front_camera, video=lab.sim.video))


def run(flight, *, use_rate):
    """(results, position errors m, angle errors deg, NEES) over the flight's frames."""
    tracker = make_tracker(flight.lab)
    results, pos, ang, nees = [], [], [], []
    for captured in flight.frames:
        c2o = captured.camera_to_object
        r = tracker.process(captured.frame.image, camera_rate_rad_s=captured.camera_rate if use_rate else None)
        results.append(r)
        if not r.found:
            pos.append(math.nan), ang.append(math.nan), nees.append(math.nan)
            continue
        dt, da = pose_difference(r.camera_to_object, c2o)
        pos.append(dt)
        ang.append(math.degrees(da))
        est = r.camera_to_object
        e = np.concatenate([c2o[:3, 3] - est[:3, 3], cv2.Rodrigues(c2o[:3, :3] @ est[:3, :3].T)[0].ravel()])
        nees.append(float(e @ np.linalg.solve(r.covariance, e)))
    return results, np.array(pos), np.array(ang), np.array(nees)


@pytest.fixture(scope="module")
def flights():
    """Runs of the tracker on three flights, with and without the camera rate: {(name, use_rate): run}."""
    out = {}
    for name, flight in (("hover_1m", fly_in_front(21, 1.0)),
                         ("yaw_1m", fly_in_front(22, 1.0, yaw_amplitude_deg=12.0)),
                         ("yaw_2m", fly_in_front(23, 2.0, yaw_amplitude_deg=12.0, n_frames=60))):
        for use_rate in (True, False):
            out[name, use_rate] = run(flight, use_rate=use_rate)
    return out


def _report(name, results, pos, ang):
    found = np.isfinite(pos)
    print(f"\n{name}: found {found.sum()}/{len(results)}, median {100 * np.nanmedian(pos):.2f} cm / "
          f"{np.nanmedian(ang):.2f} deg, max {100 * np.nanmax(pos):.2f} cm / {np.nanmax(ang):.2f} deg; lost: "
          f"{[r.reason[:60] for r in results if not r.found]}")


def test_hover_at_one_metre_through_the_camera_pipeline(flights):
    """Hovering 1 m from the panel: >= 95 % of fetched frames found, median <= 2 cm / 1 deg, none off by 3 cm."""
    results, pos, ang, _ = flights["hover_1m", True]
    _report("hover 1 m", results, pos, ang)
    # measured 90/90 here; other seeds lose the odd frame whose corrupted slice covers the panel
    assert np.isfinite(pos).mean() >= 0.95
    assert np.nanmedian(pos) <= 0.02 and np.nanmedian(ang) <= 1.0  # measured 0.27 cm, 0.18 deg
    assert np.nanmax(pos) < 0.03  # a corrupted frame must be LOST, not a wrong pose (measured max 0.61 cm)


def test_yaw_at_one_metre_and_rolling_shutter_compensation(flights):
    """Yawing +-12 deg (25 deg/s) at 1 m: <= 2 cm / 1 deg with the camera rate given; the rolling-shutter
    compensation at least halves the median position error relative to no rate."""
    res_w, pos_w, ang_w, _ = flights["yaw_1m", True]
    res_n, pos_n, ang_n, _ = flights["yaw_1m", False]
    _report("yaw 1 m, rate given", res_w, pos_w, ang_w)
    _report("yaw 1 m, no rate", res_n, pos_n, ang_n)
    assert np.isfinite(pos_w).mean() >= 0.95 and np.isfinite(pos_n).mean() >= 0.95
    assert np.nanmedian(pos_w) <= 0.02 and np.nanmedian(ang_w) <= 1.0  # measured 0.22 cm, 0.15 deg
    assert np.nanmedian(pos_n) <= 0.02 and np.nanmedian(ang_n) <= 1.0  # measured 0.81 cm, 0.61 deg
    assert np.nanmedian(pos_w) < 0.5 * np.nanmedian(pos_n)  # measured ratio 0.27
    assert all(r.status is not TrackStatus.LOST or not r.jumped for r in res_w)  # no false jump while turning


def test_covariance_is_calibrated_within_chi_square_bounds(flights):
    """With the calibrated corner noise and the rate given, the mean NEES of every 4th found frame of
    three flights lies in the two-sided 99.9 % chi-square interval of 6 n dof; without the rate the
    covariance stays conservative (mean NEES below the upper bound: never overconfident)."""
    with_rate, without = [], []
    for name in ("hover_1m", "yaw_1m", "yaw_2m"):
        # every 4th frame: consecutive frames share the renderer's bias (lag-1 autocorrelation of
        # the NEES 0.16-0.37), 4 frames apart they hardly do (measured -0.19..0.08)
        with_rate.append(flights[name, True][3][::4])
        without.append(flights[name, False][3][::4])
    nees = np.concatenate(with_rate)
    nees = nees[np.isfinite(nees)]
    n = len(nees)
    lo, hi = chi2.ppf(0.0005, 6 * n) / n, chi2.ppf(0.9995, 6 * n) / n
    nees_no_rate = np.concatenate(without)
    nees_no_rate = nees_no_rate[np.isfinite(nees_no_rate)]
    print(f"\nmean NEES {np.mean(nees):.2f} over {n} frames (bounds {lo:.2f}..{hi:.2f}); "
          f"without the rate {np.mean(nees_no_rate):.2f}; per flight "
          f"{[round(float(np.nanmean(a)), 2) for a in with_rate]}")
    assert n >= 50
    assert lo <= np.mean(nees) <= hi  # measured 5.49 in 4.65..7.57 (n = 61); 5.9 over 13 flights, other seeds
    assert np.mean(nees_no_rate) <= hi  # measured 0.67: loose without the rate, never overconfident


def test_no_false_detection_through_the_camera_pipeline():
    """Spinning in the room away from the oscilloscope: 0 detections on >= 60 frames without it (a 95 %
    upper bound of 5 % by the rule of three; the benchmark's >= 300 frames bound it at 1 %)."""
    lab = load_lab(default_lab_path())
    drone = SimDrone(dataclasses.replace(lab, home=HomeConfig((1.0, -0.8), 180.0)), seed=24)
    tracker = make_tracker(lab)
    renderer = drone.renderer
    drone.takeoff()
    m, false = 0, 0

    def spin(t):
        return Command(yaw=0.25, gaz=0.2) if t > 3.0 else Command.hover_command()  # ~25 deg/s

    for t, frame, record in stream_frames(drone, spin):
        if t < 4.0:
            continue
        if renderer.visible_fraction("oscilloscope", "front", record.camera_to_world) > 0.0:
            tracker.reset()  # it came into view: frames with it are not this test's
            continue
        m += 1
        r = tracker.process(frame.image)
        false += r.found
        tracker.reset()
        if m == 60:
            break
    print(f"\nfalse detections {false}/{m} (simulated camera pipeline, spinning at 25 deg/s)")
    assert false == 0


def test_hold_in_front_truth_places_the_camera_and_gives_the_gyro_rate():
    """`hold_in_front` of a panel facing +y (not the oscilloscope's -x): the truth puts the body
    centre on the panel's normal at the stand-off, 5 cm above the centre, the camera axis within
    the 12 deg swing of the panel normal; the true camera rate is the commanded 25 deg/s swing,
    about the camera's y axis (down), negative while turning left."""
    lab = load_lab(default_lab_path())
    flight = hold_in_front(lab, "signal_generator", seed=5, distance=1.2, n_frames=60, yaw_amplitude_deg=12.0)
    assert len(flight.frames) == 60
    body_to_camera = np.linalg.inv(lab.front_camera.camera_to_body)
    body_in_object = np.array([(c.camera_to_object @ body_to_camera)[:3, 3] for c in flight.frames])
    # object frame: x right, y down, z into the panel; the PD pilot holds within 3 cm (measured 2.3 cm
    # worst over 4 seeds and panels, the 0.2 m camera lever arm swinging with the yaw)
    np.testing.assert_allclose(body_in_object, np.broadcast_to([0.0, -0.05, -1.2], body_in_object.shape), atol=0.03)
    axis_angle = np.degrees(np.arccos(np.clip([c.camera_to_object[2, 2] for c in flight.frames], -1.0, 1.0)))
    assert axis_angle.max() <= 14.0  # 12 deg swing + 2 deg of tilt and lag (measured 11.9)
    rate = np.degrees(np.array([c.camera_rate for c in flight.frames]))
    peak = 12.0 * 2 * math.pi / 3.0  # deg/s: amplitude * 2 pi / period
    assert abs(np.abs(rate[:, 1]).max() - peak) <= 0.1 * peak  # measured 25.5 of 25.1 (the lag overshoots)
    assert np.abs(rate[:, [0, 2]]).max() < 2.0  # a pure yaw: no roll/pitch rate to speak of (measured 0.5)
    t = np.array([c.frame.t_capture for c in flight.frames])
    first_left_turn = (t > 6.2) & (t < 6.6)  # the swing starts at 6 s turning left (positive yaw)
    assert first_left_turn.any() and rate[first_left_turn, 1].mean() < -5.0  # yaw left = about camera -y


def test_capture_helpers_reject_bad_arguments():
    """`hold_in_front` and `stream_frames` refuse a non-positive stand-off, frame count or tick."""
    lab = load_lab(default_lab_path())
    with pytest.raises(ValueError, match="distance must be > 0"):
        hold_in_front(lab, "oscilloscope", seed=1, distance=0.0, n_frames=10)
    with pytest.raises(ValueError, match="n_frames must be >= 1"):
        hold_in_front(lab, "oscilloscope", seed=1, distance=1.0, n_frames=0)
    with pytest.raises(ValueError, match="tick_s must be a positive"):
        next(stream_frames(SimDrone(lab, seed=1), lambda t: Command.hover_command(), tick_s=0.0))
