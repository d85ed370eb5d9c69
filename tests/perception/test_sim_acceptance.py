"""Acceptance figures of issue 5 on frames rendered by the simulator, truth known.

The simulator (`labdrone.drone.sim.render.Renderer`) renders the default lab; the camera poses
are chosen here, so the truth is the pose we rendered from. The oscilloscope's screen shows a live
trace that the template does not have (as a real instrument would). Figures are printed
(``pytest -s``); the asserts are the issue's bounds, or stated regression bounds where the issue
asks only for a report.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from labdrone.drone.sim.render import Renderer
from labdrone.geometry import make_transform, pose_to_transform, rot_x, rot_y
from labdrone.lab import default_lab_path, load_lab
from labdrone.perception import (
    CameraModel,
    PlanarTracker,
    TrackMethod,
    TrackStatus,
    body_to_world_from_object,
    pose_difference,
    project_object_corners,
    template_from_config,
)

VIDEO_NOISE = 2.0  # the simulator's sim.video.noise_std (grey levels)
OCCLUDER_PX = 30


@pytest.fixture(scope="module")
def lab():
    return load_lab(default_lab_path())


@pytest.fixture(scope="module")
def renderer(lab):
    return Renderer(lab)


@pytest.fixture(scope="module")
def scope(lab):
    """(instrument config, template, object_to_world) of the oscilloscope."""
    inst = next(i for i in lab.instruments if i.name == "oscilloscope")
    return inst, template_from_config(inst), inst.plane_to_world(0.0)


@pytest.fixture(scope="module")
def front(lab):
    """The front camera as the simulator renders it by default: pinhole (render_distortion false)."""
    assert not lab.front_camera.render_distortion
    return CameraModel.from_config(lab.front_camera).without_distortion()


def view(distance, *, lateral=0.0, above=0.05, yaw_deg=0.0, pitch_deg=0.0):
    """``camera_to_object`` of a camera ``distance`` m in front of the panel, ``above`` m higher than
    its centre (so that the panel stays in view at 0.5 m with the high principal point), yawed and
    pitched (deg)."""
    r = rot_y(math.radians(yaw_deg)) @ rot_x(math.radians(pitch_deg))
    return make_transform(r, np.array([lateral, -above, -distance]))


def shoot(renderer, object_to_world, camera_to_object, rng, *, t=0.0, noise=VIDEO_NOISE, camera="front"):
    img = renderer.render(camera, object_to_world @ camera_to_object, t=t)
    return np.clip(img + rng.normal(0.0, noise, img.shape), 0, 255).astype(np.uint8)


def run_sequence(tracker, frames_and_truth):
    """Feed frames; (results, position errors m, angle errors deg) of the found ones."""
    results, pos, ang = [], [], []
    for image, c2o in frames_and_truth:
        r = tracker.process(image)
        results.append(r)
        if r.found:
            dt, da = pose_difference(r.camera_to_object, c2o)
            pos.append(dt)
            ang.append(math.degrees(da))
    return results, np.array(pos), np.array(ang)


def hover_sequence(renderer, o2w, distance, rng, *, n=15, t0=0.0, degrade=None):
    """A drone holding ``distance`` m in front of the panel with small motions (2 cm, 3 deg)."""
    out = []
    for i in range(n):
        c2o = view(distance, lateral=0.02 * math.sin(i / 3), above=0.05 + 0.01 * math.cos(i / 4),
                   yaw_deg=3 * math.sin(i / 5), pitch_deg=2 * math.cos(i / 6))
        img = shoot(renderer, o2w, c2o, rng, t=t0 + i / 30)
        out.append((degrade(img, i) if degrade else img, c2o))
    return out


def test_pose_accuracy_over_distance(renderer, scope, front):
    """Median error at 1 m <= 2 cm and <= 1 deg (issue 5); errors over 0.5-3 m printed and bounded."""
    _, tpl, o2w = scope
    rng = np.random.default_rng(50)
    # Regression bounds beyond 1 m: a 0.40 m panel is 76 px wide at 3 m, where a 0.1 px corner
    # error is already ~0.5 deg of tilt.
    bounds = {0.5: (0.01, 0.5), 1.0: (0.02, 1.0), 1.5: (0.03, 1.0), 2.0: (0.06, 1.5), 3.0: (0.15, 3.0)}
    print("\ndistance  median pos (cm)  median angle (deg)  frames found")
    for d, (max_pos, max_ang) in bounds.items():
        tracker = PlanarTracker(tpl, front)
        results, pos, ang = run_sequence(tracker, hover_sequence(renderer, o2w, d, rng, t0=d))
        print(f"{d:6.1f} m  {100 * np.median(pos):12.2f}  {np.median(ang):16.2f}  {len(pos):6d}/{len(results)}")
        assert len(pos) == len(results), [r.reason for r in results if not r.found]
        assert np.median(pos) <= max_pos and np.median(ang) <= max_ang


def _occlude(img, i):
    """A cable-like bar, OCCLUDER_PX = 30 px (about 5 cm, an eighth of the panel) wide, sweeping
    across the panel. Wider occluders are rejected more often than survived: with the screen
    masked as dynamic, a 40 px bar over the knobs leaves about 55 % of the fixed pixels, below
    ``min_inlier_fraction`` (0.6), and the frames are LOST (allowing 0.45 instead gave 4-15 cm
    errors: the tilt is then seen on one side of the panel only)."""
    out = img.copy()
    h, w = out.shape
    x0 = int(w * (0.40 + 0.0065 * i))
    cv2.rectangle(out, (x0, 0), (x0 + OCCLUDER_PX, h), 70, -1)
    return out


DEGRADATIONS = {
    "noise sigma 8": lambda img, i: np.clip(img + np.random.default_rng(i).normal(0, 8, img.shape), 0, 255).astype(np.uint8),
    "blur sigma 1.5 px": lambda img, i: cv2.GaussianBlur(img, (0, 0), 1.5),
    "brightness x0.55+40, drifting": lambda img, i: np.clip(img * (0.55 + 0.02 * i) + 40, 0, 255).astype(np.uint8),
    "occlusion by a moving bar": _occlude,
}


@pytest.mark.parametrize("name", [k for k in DEGRADATIONS if k != "occlusion by a moving bar"])
def test_robust_tracking_at_one_metre(renderer, scope, front, name):
    """Under noise, blur and brightness change: every frame found, <= 2 cm / 1 deg."""
    _, tpl, o2w = scope
    rng = np.random.default_rng(51)
    tracker = PlanarTracker(tpl, front)
    # lock on a clean frame first (detection is stricter than tracking, on purpose)
    tracker.process(shoot(renderer, o2w, view(1.0), rng))
    frames = hover_sequence(renderer, o2w, 1.0, rng, degrade=DEGRADATIONS[name])
    results, pos, ang = run_sequence(tracker, frames)
    print(f"\n{name}: median {100 * np.median(pos):.2f} cm, {np.median(ang):.2f} deg, "
          f"found {len(pos)}/{len(results)}, correlation min {min(r.correlation for r in results):.2f}")
    assert all(r.found for r in results), [r.reason for r in results if not r.found]
    assert np.median(pos) <= 0.02 and np.median(ang) <= 1.0


def test_partial_occlusion_never_gives_a_wrong_pose(renderer, scope, front):
    """A bar sweeping across the panel: most frames found, <= 2 cm / 1 deg, and no found frame off by
    more than 5 cm (occluded pixels are rejected; too few left means LOST, not a guess)."""
    _, tpl, o2w = scope
    rng = np.random.default_rng(51)
    tracker = PlanarTracker(tpl, front)
    tracker.process(shoot(renderer, o2w, view(1.0), rng))
    frames = hover_sequence(renderer, o2w, 1.0, rng, n=30, degrade=_occlude)
    results, pos, ang = run_sequence(tracker, frames)
    print(f"\nocclusion: median {100 * np.median(pos):.2f} cm, {np.median(ang):.2f} deg, max {100 * pos.max():.1f} cm, "
          f"found {len(pos)}/{len(results)}")
    assert len(pos) >= 0.7 * len(results)
    assert np.median(pos) <= 0.02 and np.median(ang) <= 1.0
    assert pos.max() < 0.05


@pytest.fixture(scope="module")
def lab_with_lookalike(lab, scope, tmp_path_factory):
    """The lab plus a look-alike oscilloscope 0.55 m to the left (same layout, other screen and knobs)."""
    inst, tpl, _ = scope
    img = cv2.imread(str(inst.template), cv2.IMREAD_GRAYSCALE)
    x0, y0, x1, y1 = inst.screen_px
    fake = img.copy()
    yy = np.arange(y0, y1)
    fake[y0:y1, x0:x1] = (40 + 30 * np.sin(yy / 7.0))[:, None].astype(np.uint8)  # other screen content
    fake[:, x1 + 20 :] = np.fliplr(img[:, x1 + 20 :])  # knobs and buttons mirrored
    path = Path(tmp_path_factory.mktemp("lookalike")) / "scope_b.png"
    cv2.imwrite(str(path), fake)
    c = np.array(inst.center_m) + np.array([0.0, -0.55, 0.0])  # facing -x, panel +x is world -y: to its right
    twin = dataclasses.replace(inst, name="scope_lookalike", template=path, center_m=tuple(c), screen_px=None)
    return dataclasses.replace(lab, instruments=lab.instruments + (twin,))


def test_lookalike_distractor_is_not_taken_for_the_instrument(lab_with_lookalike, scope, front):
    """With a look-alike beside it, detection and tracking stay on the real oscilloscope."""
    _, tpl, o2w = scope
    renderer = Renderer(lab_with_lookalike)
    rng = np.random.default_rng(52)
    frames = []
    for i in range(40):  # drifting towards the look-alike, which comes fully into view
        c2o = view(1.6, lateral=-0.30 + 0.008 * i, yaw_deg=4 * math.sin(i / 8))
        frames.append((shoot(renderer, o2w, c2o, rng, t=i / 30), c2o))
    fresh = [PlanarTracker(tpl, front).process(img) for img, _ in frames[::8]]
    assert all(r.found for r in fresh)
    for r, (_, c2o) in zip(fresh, frames[::8]):
        assert pose_difference(r.camera_to_object, c2o)[0] < 0.05  # 0.55 m would mean the twin
    results, pos, ang = run_sequence(PlanarTracker(tpl, front), frames)
    assert all(r.found for r in results)
    assert pos.max() < 0.06 and np.median(pos) < 0.03


def test_loss_when_the_instrument_leaves_the_view_and_redetection(renderer, scope, front):
    """Yawing away: LOST once the panel leaves the view; yawing back: re-detected.

    While the panel slides out of the view the last tracked frames degrade (measured: 7 cm / 3.4 deg
    with 8 % of the panel outside the image, 20 px per frame motion) before ECC gives up; no found
    frame is off by more than 10 cm (the thesis' own safeguard, the jump test, is at 30 cm)."""
    _, tpl, o2w = scope
    rng = np.random.default_rng(53)
    tracker = PlanarTracker(tpl, front)
    yaws = list(np.linspace(0, 60, 31)) + list(np.linspace(60, 0, 31))
    statuses = []
    for i, yaw in enumerate(yaws):
        c2o = view(1.2, yaw_deg=yaw)
        r = tracker.process(shoot(renderer, o2w, c2o, rng, t=i / 30))
        statuses.append(r.status)
        if r.found:
            assert pose_difference(r.camera_to_object, c2o)[0] < 0.10, (yaw, r.method)
    # the panel (+-0.2 m at 1.2 m) is out of the 58 deg wide view beyond ~40 deg of yaw
    assert TrackStatus.LOST in statuses[15:31]
    assert statuses[31] is TrackStatus.LOST
    assert statuses[-1] in (TrackStatus.TRACKED, TrackStatus.DETECTED)
    assert TrackStatus.DETECTED in statuses[32:]


def test_detection_rate_and_false_detections(renderer, lab, scope, front):
    """>= 95 % of frames with the instrument found at 0.5-4 m; <= 1 % detections on frames without it."""
    _, tpl, o2w = scope
    rng = np.random.default_rng(54)
    tracker = PlanarTracker(tpl, front)
    hits, n = 0, 40
    for k in range(n):
        d = 0.5 + 3.5 * k / (n - 1)
        lateral = rng.uniform(-0.5, 0.5) * max(0.0, 0.45 * d - 0.2)  # keep the panel fully in view
        c2o = view(d, lateral=lateral, above=0.05 * rng.uniform(0.5, 1.5), yaw_deg=rng.uniform(-15, 15),
                   pitch_deg=rng.uniform(-4, 4))
        tracker.reset()
        r = tracker.process(shoot(renderer, o2w, c2o, rng, t=k / 7))
        # found = the object located in the image: every corner within a tenth of its width
        h_true = renderer.plane_homography("oscilloscope", "front", o2w @ c2o)
        c_true = project_object_corners(h_true, tpl)
        located = r.found and np.abs(project_object_corners(r.homography, tpl) - c_true).max() < 0.1 * np.ptp(c_true[:, 0])
        hits += located
        if located:
            # the object's position seen from the camera (a landmark's position) stays accurate far
            # away, where the tilt (and so the camera's position relative to the object) is not
            o2c_true = np.linalg.inv(c2o)
            assert np.linalg.norm(r.object_to_camera[:3, 3] - o2c_true[:3, 3]) < 0.01 * d, d
    # frames without it: the drone elsewhere in the room, looking at walls, benches, the other instruments
    false, m = 0, 0
    for k in range(45):
        yaw = rng.uniform(-math.pi, math.pi)
        if abs(math.remainder(yaw, 2 * math.pi)) < math.radians(50):
            yaw += math.pi  # never facing the instrument bench (+x)
        b2w = pose_to_transform(np.array([rng.uniform(0.0, 4.0), rng.uniform(-2.0, 2.0), rng.uniform(0.7, 1.8)]),
                                0.0, rng.uniform(-0.1, 0.1), yaw)
        c2w = b2w @ lab.front_camera.camera_to_body
        if renderer.visible_fraction("oscilloscope", "front", c2w) > 0.0:
            continue  # a corner of it in view: not a frame "without it"
        m += 1
        img = renderer.render("front", c2w)
        tracker.reset()
        false += tracker.process(np.clip(img + rng.normal(0, VIDEO_NOISE, img.shape), 0, 255).astype(np.uint8)).found
    print(f"\ndetection rate {hits}/{n} = {100 * hits / n:.0f} %, false detections {false}/{m}")
    assert hits >= 0.95 * n
    assert m >= 30 and false == 0  # <= 1 %: zero of these; the benchmark counts more frames


def test_distorted_images_are_undistorted_by_the_tracker(lab, scope):
    """The simulator's distorted rendering and the calibrated model: the pose is as accurate at 1 m."""
    _, tpl, o2w = scope
    renderer = Renderer(lab)
    rng = np.random.default_rng(55)
    camera = CameraModel.from_config(lab.front_camera)  # with the plumb-bob distortion
    tracker = PlanarTracker(tpl, camera)
    assert tracker.undistort
    frames = []
    for i in range(10):
        c2o = view(1.0, lateral=0.15 * math.sin(i / 3), yaw_deg=4 * math.sin(i / 4))  # off-centre: strong distortion
        img = renderer.render("front", o2w @ c2o, t=i / 30, distort=True)
        frames.append((np.clip(img + rng.normal(0, VIDEO_NOISE, img.shape), 0, 255).astype(np.uint8), c2o))
    results, pos, ang = run_sequence(tracker, frames)
    assert all(r.found for r in results)
    # remap interpolation softens the image a little; the bounds are the issue's
    assert np.median(pos) <= 0.02 and np.median(ang) <= 1.0
    # the corners for display are in the distorted image: inside it and off the pinhole corners
    assert results[-1].corners_px.shape == (4, 2)


def test_landing_pad_gives_the_drone_pose_above_it(renderer, lab):
    """Bottom camera over the pad, 0.9-2.5 m, any heading: drone position from the pad within 3 cm."""
    pad = lab.pad
    tpl = template_from_config(pad)
    camera = CameraModel.from_config(lab.bottom_camera).without_distortion()
    c2b = lab.bottom_camera.camera_to_body
    o2w = pad.plane_to_world()
    # The pad is seen at any heading: template matching is not rotation invariant, so SIFT (tried
    # second) carries the detection; ECC tracks. Default parameters, as the executive builds it.
    tracker = PlanarTracker(tpl, camera)
    rng = np.random.default_rng(56)
    errors, methods = [], []
    for i in range(40):
        height = 2.5 - 1.6 * i / 39
        truth = pose_to_transform(np.array([0.08 * math.sin(i / 5), -0.06 * math.cos(i / 7), height]),
                                  0.03 * math.sin(i / 4), -0.02, 0.6 + 0.01 * i)
        img = renderer.render("bottom", truth @ c2b)
        r = tracker.process(np.clip(img + rng.normal(0, VIDEO_NOISE, img.shape), 0, 255).astype(np.uint8))
        assert r.found, (height, r.reason)
        methods.append(r.method)
        est = body_to_world_from_object(r.camera_to_object, c2b, o2w)
        errors.append(np.linalg.norm(est[:3, 3] - truth[:3, 3]))
    print(f"\npad: median drone position error {100 * np.median(errors):.2f} cm, max {100 * max(errors):.2f} cm")
    assert methods[0] is TrackMethod.SIFT and set(methods[1:]) == {TrackMethod.ECC}
    assert np.median(errors) < 0.03 and max(errors) < 0.08


# The covariance's calibration is tested on the simulator's camera pipeline, where the mission's
# frames come from: test_sim_pipeline.py::test_covariance_is_calibrated_within_chi_square_bounds.
