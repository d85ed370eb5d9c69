"""Perception benchmark (issue 5): detection and tracking cost and accuracy on simulator frames.

Frames are rendered by `labdrone.drone.sim.render.Renderer` from the default lab with known camera
poses (the truth), plus the simulator's video noise (2 grey levels). One core:
``cv2.setNumThreads(1)``. Times are medians per frame; both wall time (``perf_counter``) and the
thread's CPU time (``thread_time``, insensitive to other processes sharing the machine) are given.

Figures
-------
- detection: the thesis' exhaustive 25-level template search vs. the coarse-to-fine search, on the
  same frames (0.5-4 m, instrument fully in view): time and hit rate of each, and the speed-up;
- tracker detection (template search + ECC verification + pose), the full recovery cost, the share
  of frames where it locates the instrument (corners within a tenth of its width) and the pose
  error of these single-frame detections relative to the distance;
- tracking (ECC + checks + pose + covariance) per frame over an approach from 3 m to 0.6 m, and the
  pose error by distance;
- false detections of the tracker on frames without the instrument;
- the landing pad in the bottom camera (320x240): tracking time and drone position error;
- through the simulator's camera pipeline (`SimDrone` frames: rolling shutter, blur, exposure
  drift, corrupted slices, drops): pose error hovering and yawing at 1 m (with and without the
  camera rate), the mean NEES with `SIMULATOR_CORNER_SIGMA_PX` and the corner noise that would
  make it 6, and false detections on >= 300 frames without the instrument (0 of 300 bounds the
  rate at 1 % with 95 % confidence, rule of three).

Usage: ``python benchmarks/bench_perception.py [--json] [--quick]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import cv2
import numpy as np

cv2.setNumThreads(1)

from labdrone.drone.sim import SimDrone  # noqa: E402
from labdrone.drone.sim.capture import hold_in_front, stream_frames  # noqa: E402
from labdrone.drone.sim.render import Renderer  # noqa: E402
from labdrone.drone.types import CameraId, Command  # noqa: E402
from labdrone.geometry import make_transform, pose_to_transform, rot_x, rot_y  # noqa: E402
from labdrone.lab import HomeConfig, default_lab_path, load_lab  # noqa: E402
from labdrone.perception import (  # noqa: E402
    CameraModel,
    PlanarTracker,
    TrackerParams,
    TrackStatus,
    body_to_world_from_object,
    pose_difference,
    project_object_corners,
    template_from_config,
)

NOISE = 2.0


def view(distance, *, lateral=0.0, above=0.05, yaw_deg=0.0, pitch_deg=0.0):
    """``camera_to_object``: ``distance`` m in front of the panel, ``above`` m higher than its centre."""
    r = rot_y(math.radians(yaw_deg)) @ rot_x(math.radians(pitch_deg))
    return make_transform(r, np.array([lateral, -above, -distance]))


def noisy(img, rng):
    return np.clip(img + rng.normal(0.0, NOISE, img.shape), 0, 255).astype(np.uint8)


def timed(fn, *args, **kwargs):
    """(result, wall s, thread CPU s)."""
    w0, c0 = time.perf_counter(), time.thread_time()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - w0, time.thread_time() - c0


def detection_frames(renderer, o2w, n, rng):
    frames = []
    for k in range(n):
        d = 0.5 + 3.5 * k / max(n - 1, 1)
        lateral = rng.uniform(-0.5, 0.5) * max(0.0, 0.45 * d - 0.2)
        c2o = view(d, lateral=lateral, above=0.05 * rng.uniform(0.5, 1.5), yaw_deg=rng.uniform(-15, 15),
                   pitch_deg=rng.uniform(-4, 4))
        img = noisy(renderer.render("front", o2w @ c2o, t=k / 7), rng)
        frames.append((d, img, renderer.plane_homography("oscilloscope", "front", o2w @ c2o), c2o))
    return frames


def box_hit(det, h_true, tpl):
    c_true = project_object_corners(h_true, tpl)
    c_est = project_object_corners(det.homography, tpl)
    return det.detected and float(np.abs(c_est - c_true).max()) < 0.25 * float(np.ptp(c_true[:, 0]))


def sim_flight(lab, seed, distance, yaw_amplitude_deg, n_frames):
    """`CapturedFrame`s (frame, truth camera_to_object, camera rate) of a SimDrone holding ``distance``
    m in front of the oscilloscope, yawing +-``yaw_amplitude_deg`` with a 3 s period (25 deg/s at 12 deg)."""
    return hold_in_front(lab, "oscilloscope", seed=seed, distance=distance, n_frames=n_frames,
                         yaw_amplitude_deg=yaw_amplitude_deg).frames


def sim_run(lab, frames, *, use_rate, corner_sigma_px=None):
    """(position errors m, angle errors deg, NEES) of the found frames, and the number found."""
    camera = CameraModel.from_config(lab.front_camera, images_are_pinhole=None)
    extra = {} if corner_sigma_px is None else {"corner_sigma_px": corner_sigma_px}
    tracker = PlanarTracker(template_from_config(lab.instrument("oscilloscope")), camera,
                            params=TrackerParams.for_camera(lab.front_camera, video=lab.sim.video, **extra))
    pos, ang, nees = [], [], []
    for captured in frames:
        c2o = captured.camera_to_object
        r = tracker.process(captured.frame.image, camera_rate_rad_s=captured.camera_rate if use_rate else None)
        if not r.found:
            continue
        dt, da = pose_difference(r.camera_to_object, c2o)
        est = r.camera_to_object
        e = np.concatenate([c2o[:3, 3] - est[:3, 3], cv2.Rodrigues(c2o[:3, :3] @ est[:3, :3].T)[0].ravel()])
        pos.append(dt), ang.append(math.degrees(da)), nees.append(float(e @ np.linalg.solve(r.covariance, e)))
    return np.array(pos), np.array(ang), np.array(nees), len(pos)


def _spin(t):
    """Take off and hover 3 s, then turn at ~25 deg/s, climbing slowly until 8 s."""
    return Command(yaw=0.25, gaz=0.15 if t < 8.0 else 0.0) if t > 3.0 else Command.hover_command()


def sim_false_detections(lab, n_frames, seeds_and_homes):
    """(false detections, frames, median CPU ms) on SimDrone frames without the oscilloscope: the
    drone spinning at ~25 deg/s at several places of the room, climbing slowly."""
    camera = CameraModel.from_config(lab.front_camera, images_are_pinhole=None)
    tracker = PlanarTracker(template_from_config(lab.instrument("oscilloscope")), camera,
                            params=TrackerParams.for_camera(lab.front_camera, video=lab.sim.video))
    false = m = 0
    cpu: list[float] = []
    per_home = int(math.ceil(n_frames / len(seeds_and_homes)))
    for seed, home in seeds_and_homes:
        drone = SimDrone(dataclasses.replace(lab, home=HomeConfig(home[:2], home[2])), seed=seed)
        drone.takeoff()
        k = 0
        for t, f, record in stream_frames(drone, _spin, camera=CameraId.FRONT):
            if t < 4.0:
                continue
            if drone.renderer.visible_fraction("oscilloscope", "front", record.camera_to_world) > 0:
                continue
            tracker.reset()
            r, _, c = timed(tracker.process, f.image)
            false += r.found
            cpu.append(c)
            k += 1
            m += 1
            if k == per_home:
                break
    return false, m, 1e3 * float(np.median(cpu))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object figure -> value")
    parser.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    args = parser.parse_args(argv)
    n_det, n_track, n_false, n_pad = (12, 40, 12, 15) if args.quick else (60, 150, 100, 60)

    lab = load_lab(default_lab_path())
    renderer = Renderer(lab)
    inst = next(i for i in lab.instruments if i.name == "oscilloscope")
    tpl = template_from_config(inst)
    o2w = inst.plane_to_world(0.0)
    camera = CameraModel.from_config(lab.front_camera).without_distortion()  # the sim renders pinhole
    rng = np.random.default_rng(2026)
    figures: dict[str, float] = {}

    # ---------------------------------------------------------------- detection
    tracker = PlanarTracker(tpl, camera)
    det = tracker.detector
    frames = detection_frames(renderer, o2w, n_det, rng)
    ex_w, ex_c, fa_w, fa_c, tr_w, tr_c = [], [], [], [], [], []
    ex_hits = fa_hits = tr_hits = 0
    det_pose_err: list[float] = []
    det_obj_err: list[float] = []
    for d, img, h_true, c2o in frames:
        r_ex, w, c = timed(det.detect_exhaustive, img)
        ex_w.append(w), ex_c.append(c)
        ex_hits += box_hit(r_ex, h_true, tpl)
        r_fa, w, c = timed(det.detect, img)
        fa_w.append(w), fa_c.append(c)
        fa_hits += box_hit(r_fa, h_true, tpl)
        tracker.reset()
        r_tr, w, c = timed(tracker.process, img)
        tr_w.append(w), tr_c.append(c)
        if r_tr.found:
            c_true = project_object_corners(h_true, tpl)
            located = np.abs(project_object_corners(r_tr.homography, tpl) - c_true).max() < 0.1 * np.ptp(c_true[:, 0])
            tr_hits += bool(located)
            det_pose_err.append(pose_difference(r_tr.camera_to_object, c2o)[0] / d)
            # where the object is, seen from the camera (what places it in the world as a landmark)
            o2c_true = np.linalg.inv(c2o)
            det_obj_err.append(float(np.linalg.norm(r_tr.object_to_camera[:3, 3] - o2c_true[:3, 3])))
    figures.update({
        "detection_exhaustive_ms": 1e3 * float(np.median(ex_w)),
        "detection_exhaustive_cpu_ms": 1e3 * float(np.median(ex_c)),
        "detection_fast_ms": 1e3 * float(np.median(fa_w)),
        "detection_fast_cpu_ms": 1e3 * float(np.median(fa_c)),
        "detection_speedup": float(np.median(ex_c)) / float(np.median(fa_c)),
        "detection_exhaustive_hit_rate": ex_hits / len(frames),
        "detection_fast_hit_rate": fa_hits / len(frames),
        "tracker_detection_ms": 1e3 * float(np.median(tr_w)),
        "tracker_detection_cpu_ms": 1e3 * float(np.median(tr_c)),
        "tracker_detection_rate": tr_hits / len(frames),
        "tracker_detection_pose_error_rel_median": float(np.median(det_pose_err)) if det_pose_err else float("nan"),
        "tracker_detection_pose_error_rel_max": float(np.max(det_pose_err)) if det_pose_err else float("nan"),
        "tracker_detection_object_position_error_cm_median": 100 * float(np.median(det_obj_err)) if det_obj_err else float("nan"),
        "tracker_detection_object_position_error_cm_max": 100 * float(np.max(det_obj_err)) if det_obj_err else float("nan"),
        "detection_frames": float(len(frames)),
    })

    # ---------------------------------------------------------------- tracking
    tracker = PlanarTracker(tpl, camera)
    track_w, track_c, errors = [], [], []
    statuses = []
    for i in range(n_track):
        d = 3.0 - 2.4 * i / max(n_track - 1, 1)
        c2o = view(d, lateral=0.04 * math.sin(i / 9) * d, above=0.05 + 0.01 * math.cos(i / 7),
                   yaw_deg=6 * math.sin(i / 13), pitch_deg=2 * math.sin(i / 11))
        img = noisy(renderer.render("front", o2w @ c2o, t=i / 30), rng)
        r, w, c = timed(tracker.process, img)
        statuses.append(r.status)
        if r.status is TrackStatus.TRACKED:
            track_w.append(w)
            track_c.append(c)
        if r.found:
            dt, da = pose_difference(r.camera_to_object, c2o)
            errors.append((d, dt, math.degrees(da)))
    e = np.array(errors)
    figures.update({
        "tracking_ms": 1e3 * float(np.median(track_w)),
        "tracking_cpu_ms": 1e3 * float(np.median(track_c)),
        "tracking_p90_ms": 1e3 * float(np.percentile(track_w, 90)),
        "tracking_frames_tracked": float(len(track_w)),
        "tracking_frames": float(n_track),
    })
    for lo, hi, name in ((0.6, 0.8, "0.7m"), (0.9, 1.1, "1m"), (1.4, 1.6, "1.5m"), (1.9, 2.1, "2m"), (2.8, 3.01, "3m")):
        sel = (e[:, 0] >= lo) & (e[:, 0] <= hi)
        if sel.any():
            figures[f"pose_error_{name}_cm"] = 100 * float(np.median(e[sel, 1]))
            figures[f"pose_error_{name}_deg"] = float(np.median(e[sel, 2]))

    # ---------------------------------------------------------------- false detections
    tracker = PlanarTracker(tpl, camera)
    false = m = 0
    lost_c: list[float] = []
    while m < n_false:
        yaw = rng.uniform(-math.pi, math.pi)
        if abs(math.remainder(yaw, 2 * math.pi)) < math.radians(50):
            yaw += math.pi
        b2w = pose_to_transform(np.array([rng.uniform(0.0, 4.0), rng.uniform(-2.0, 2.0), rng.uniform(0.7, 1.8)]),
                                0.0, rng.uniform(-0.1, 0.1), yaw)
        c2w = b2w @ lab.front_camera.camera_to_body
        if renderer.visible_fraction("oscilloscope", "front", c2w) > 0.0:
            continue
        m += 1
        tracker.reset()
        r, w, c = timed(tracker.process, noisy(renderer.render("front", c2w), rng))
        false += r.found
        lost_c.append(c)
    figures["false_detections"] = float(false)
    figures["lost_frame_cpu_ms"] = 1e3 * float(np.median(lost_c))
    figures["false_detection_frames"] = float(m)

    # ---------------------------------------------------------------- landing pad
    pad_tpl = template_from_config(lab.pad)
    bottom = CameraModel.from_config(lab.bottom_camera).without_distortion()
    c2b = lab.bottom_camera.camera_to_body
    pad_o2w = lab.pad.plane_to_world()
    tracker = PlanarTracker(pad_tpl, bottom)  # default parameters, as the executive builds it
    pad_w, pad_err, pad_found = [], [], 0
    for i in range(n_pad):
        height = 2.4 - 1.5 * i / max(n_pad - 1, 1)
        truth = pose_to_transform(np.array([0.08 * math.sin(i / 5), -0.06 * math.cos(i / 7), height]),
                                  0.03 * math.sin(i / 4), -0.02, 0.6 + 0.01 * i)
        r, w, _ = timed(tracker.process, noisy(renderer.render("bottom", truth @ c2b), rng))
        if r.found:
            pad_found += 1
            est = body_to_world_from_object(r.camera_to_object, c2b, pad_o2w)
            pad_err.append(float(np.linalg.norm(est[:3, 3] - truth[:3, 3])))
        if r.status is TrackStatus.TRACKED:
            pad_w.append(w)
    figures.update({
        "pad_tracking_ms": 1e3 * float(np.median(pad_w)) if pad_w else float("nan"),
        "pad_position_error_cm": 100 * float(np.median(pad_err)) if pad_err else float("nan"),
        "pad_found_rate": pad_found / n_pad,
    })

    # ---------------------------------------------------------------- the simulator's camera pipeline
    n_sim = 40 if args.quick else 120
    sim = {}
    for name, seed, dist, amp in (("hover_1m", 31, 1.0, 0.0), ("yaw_1m", 32, 1.0, 12.0), ("yaw_2m", 33, 2.0, 12.0)):
        frames = sim_flight(lab, seed, dist, amp, n_sim)
        for use_rate in (True, False):
            sim[name, use_rate] = sim_run(lab, frames, use_rate=use_rate)
        figures[f"sim_{name}_found_rate"] = sim[name, True][3] / len(frames)
        for use_rate, tag in ((True, "rate"), (False, "no_rate")):
            pos, ang, _, _ = sim[name, use_rate]
            figures[f"sim_{name}_{tag}_cm"] = 100 * float(np.median(pos))
            figures[f"sim_{name}_{tag}_deg"] = float(np.median(ang))
            figures[f"sim_{name}_{tag}_max_cm"] = 100 * float(np.max(pos))
    nees = np.concatenate([sim[k, True][2] for k in ("hover_1m", "yaw_1m", "yaw_2m")])
    figures["sim_mean_nees"] = float(np.mean(nees))
    figures["sim_mean_nees_no_rate"] = float(np.mean(np.concatenate([sim[k, False][2] for k in ("hover_1m", "yaw_1m", "yaw_2m")])))
    # NEES scales as 1 / sigma^2 while the corner noise dominates (with the rate given it does)
    figures["sim_calibrated_corner_sigma_px"] = TrackerParams.for_camera(lab.front_camera, video=lab.sim.video
                                                                         ).corner_sigma_px * math.sqrt(figures["sim_mean_nees"] / 6.0)
    n_fd = 60 if args.quick else 300
    false, m, cpu = sim_false_detections(lab, n_fd, [(41, (1.0, -0.8, 180.0)), (42, (0.5, 1.5, 90.0)),
                                                     (43, (2.5, -1.2, -90.0))])
    figures.update({"sim_false_detections": float(false), "sim_false_detection_frames": float(m),
                    "sim_lost_frame_cpu_ms": cpu})

    if args.json:
        print(json.dumps(figures))
        return 0
    f = figures
    print(f"Perception benchmark, 640x360 front camera, one core (cv2.setNumThreads(1)), medians per frame")
    print(f"Detection on {int(f['detection_frames'])} frames, 0.5-4 m:")
    print(f"  exhaustive 25-level search : {f['detection_exhaustive_ms']:6.1f} ms wall, "
          f"{f['detection_exhaustive_cpu_ms']:6.1f} ms CPU, hits {100 * f['detection_exhaustive_hit_rate']:.0f} %")
    print(f"  coarse-to-fine search      : {f['detection_fast_ms']:6.1f} ms wall, "
          f"{f['detection_fast_cpu_ms']:6.1f} ms CPU, hits {100 * f['detection_fast_hit_rate']:.0f} %")
    print(f"  speed-up (CPU time ratio)  : {f['detection_speedup']:.1f}x")
    print(f"  tracker detection (search + ECC + checks + pose): {f['tracker_detection_ms']:.1f} ms wall, "
          f"{f['tracker_detection_cpu_ms']:.1f} ms CPU, located {100 * f['tracker_detection_rate']:.0f} %")
    print(f"  pose error of those detections / distance: median {100 * f['tracker_detection_pose_error_rel_median']:.1f} %, "
          f"max {100 * f['tracker_detection_pose_error_rel_max']:.0f} % (first frame, no tracking history;")
    print(f"  far away the tilt is uncertain, the object's position in the camera is not: error median "
          f"{f['tracker_detection_object_position_error_cm_median']:.2f} cm, max {f['tracker_detection_object_position_error_cm_max']:.2f} cm)")
    print(f"Tracking, approach 3 m -> 0.6 m, {int(f['tracking_frames_tracked'])}/{int(f['tracking_frames'])} "
          f"frames tracked:")
    print(f"  per frame: {f['tracking_ms']:.2f} ms wall (p90 {f['tracking_p90_ms']:.2f}), {f['tracking_cpu_ms']:.2f} ms CPU")
    for name in ("0.7m", "1m", "1.5m", "2m", "3m"):
        if f"pose_error_{name}_cm" in f:
            print(f"  pose error at {name:>4}: {f[f'pose_error_{name}_cm']:5.2f} cm, {f[f'pose_error_{name}_deg']:5.2f} deg")
    print(f"False detections: {int(f['false_detections'])}/{int(f['false_detection_frames'])} frames without the instrument "
          f"(a frame without it costs {f['lost_frame_cpu_ms']:.1f} ms CPU: template search, then SIFT)")
    print(f"Landing pad (bottom camera 320x240, 0.9-2.4 m): tracking {f['pad_tracking_ms']:.2f} ms, "
          f"drone position error {f['pad_position_error_cm']:.2f} cm, found {100 * f['pad_found_rate']:.0f} %")
    print("Through the simulator's camera pipeline (SimDrone frames), median / max position error, median angle:")
    for name, label in (("hover_1m", "hover at 1 m"), ("yaw_1m", "yaw +-12 deg (25 deg/s) at 1 m"),
                        ("yaw_2m", "yaw +-12 deg (25 deg/s) at 2 m")):
        print(f"  {label:32s}: rate given {f[f'sim_{name}_rate_cm']:.2f} / {f[f'sim_{name}_rate_max_cm']:.2f} cm, "
              f"{f[f'sim_{name}_rate_deg']:.2f} deg; no rate {f[f'sim_{name}_no_rate_cm']:.2f} / "
              f"{f[f'sim_{name}_no_rate_max_cm']:.2f} cm, {f[f'sim_{name}_no_rate_deg']:.2f} deg; "
              f"found {100 * f[f'sim_{name}_found_rate']:.0f} %")
    print(f"  mean NEES {f['sim_mean_nees']:.2f} with the rate (6 when calibrated), {f['sim_mean_nees_no_rate']:.2f} without; "
          f"corner noise for NEES 6: {f['sim_calibrated_corner_sigma_px']:.3f} px")
    print(f"  false detections {int(f['sim_false_detections'])}/{int(f['sim_false_detection_frames'])} frames without the "
          f"instrument (spinning at 25 deg/s), {f['sim_lost_frame_cpu_ms']:.1f} ms CPU per frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
