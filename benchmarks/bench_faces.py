"""Face benchmark (issue 12): cost of each stage of the face pipeline, and head pose accuracy.

One core: ``cv2.setNumThreads(1)`` and ``OPENBLAS_NUM_THREADS=1``. Times are medians per call of the thread's CPU time
(``time.thread_time``; the development machine is shared, wall time measures the neighbours);
the wall-clock median of the whole pipeline is given too.

Figures
-------
- per 640x480 frame while tracking (scikit-image's astronaut pasted on a grey frame, moving 2-6
  px per frame, 2 grey levels of noise): full-frame HOG detection vs detection near the last face
  (the speed-up), dlib's 68 landmarks, the pose (`HeadPoseEstimator.estimate` while tracking, called
  right after dlib's predictor as in the pipeline: its caches are cold, which costs it 3-5 times
  its warm time), the cues (frontalisation, measures, events, head speed), and the whole
  `FacePipeline.process` with
  the detector near the face every frame (thesis §4.4.3) and every third frame (the default);
- PnP alone on 51 points: Levenberg-Marquardt from the previous pose (2 iterations, the tracking
  step; the thesis' C++ took 0.234 ms), EPnP, EPnP + LM, and SQPnP for reference;
- Table 4.1 on synthetic projections of the mean model (yaw +-40, pitch +-25, roll +-15 deg,
  0.5-1.0 m, 1 px landmark noise, 640x480, f = 600 px): mean |error| of EPnP alone, EPnP + LM and
  LM tracking;
- model choice: pose errors when the face is the 68-point mean shape (the shape dlib's landmarks
  are defined on) and the model is CANDIDE-3, generic or adapted (eq. 4.3) on 10 neutral frames,
  vs the mean model itself; and each model's reprojection RMS on the astronaut's real landmarks.

Usage: ``python benchmarks/bench_faces.py [--json] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

# One core for BLAS too, set before numpy loads OpenBLAS: on this shared 2-core machine its threads
# turn a 138 x 138 solve (the shape adaptation's LM step) from 0.1 ms into 120 ms.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from skimage.data import astronaut  # noqa: E402

from labdrone.geometry import transform_points  # noqa: E402
from labdrone.perception.camera import CameraModel  # noqa: E402
from labdrone.perception.faces import (  # noqa: E402
    FaceDetector,
    FaceModel,
    FacePipeline,
    FacePipelineParams,
    FaceSearch,
    FaceTracker,
    FaceTrackerParams,
    HeadPoseEstimator,
    HeadMotion,
    HysteresisEvent,
    LandmarkPredictor,
    PoseParams,
    adapt_shape,
    expression_measures,
    frontalise,
    head_to_camera_from_angles,
    load_mean68,
    pose_angles,
)
from labdrone.perception.faces.head_pose import refine_lm, solve_epnp  # noqa: E402

FACE_IN_ASTRONAUT = (222.5, 126.5)


def cpu(fn, *args, **kwargs):
    """(result, thread CPU s, wall s) of one call."""
    c0, w0 = time.thread_time(), time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.thread_time() - c0, time.perf_counter() - w0


def ms(values) -> float:
    return 1e3 * float(np.median(values)) if len(values) else float("nan")


def frames(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """640x480 BGR frames of the astronaut's face moving on a grey background, 2 grey levels of noise."""
    face = cv2.cvtColor(astronaut(), cv2.COLOR_RGB2BGR)
    out = []
    for k in range(n):
        cx = 320.0 + 60.0 * math.sin(k / 15.0)
        cy = 230.0 + 25.0 * math.sin(k / 11.0)
        m = np.float32([[1, 0, cx - FACE_IN_ASTRONAUT[0]], [0, 1, cy - FACE_IN_ASTRONAUT[1]]])
        img = cv2.warpAffine(face, m, (640, 480), borderValue=(60, 60, 60))
        out.append(np.clip(img + rng.normal(0.0, 2.0, img.shape), 0, 255).astype(np.uint8))
    return out


def mean68_head() -> np.ndarray:
    m = np.array(load_mean68())
    return m - 0.5 * (m[36] + m[45])


def trajectories(rng: np.random.Generator, n_seq: int, n_frames: int) -> list[list[np.ndarray]]:
    """As the test: from one random pose to another within the ranges, over n_frames at 30 Hz."""
    lim = np.radians([40.0, 25.0, 15.0])
    seqs = []
    for _ in range(n_seq):
        ends = []
        for _ in range(2):
            z = rng.uniform(0.5, 1.0)
            ends.append(np.concatenate([rng.uniform(-lim, lim), [rng.uniform(-0.12, 0.12) * z, rng.uniform(-0.08, 0.08) * z, z]]))
        a, b = ends
        seqs.append([head_to_camera_from_angles(*(a + (b - a) * k / (n_frames - 1))[:3], (a + (b - a) * k / (n_frames - 1))[3:])
                     for k in range(n_frames)])
    return seqs


def pose_table(camera, model, shape, seqs, rng_seed: int, params: PoseParams, *, reset_each_frame: bool):
    """Mean |yaw, pitch, roll| (deg), |tx, ty, tz| (mm) and median CPU ms per estimate."""
    est = HeadPoseEstimator(model, camera, params=params)
    rng = np.random.default_rng(rng_seed)
    errs, times = [], []
    for seq in seqs:
        est.reset()
        for truth in seq:
            if reset_each_frame:
                est.reset()
            lm = camera.project(transform_points(truth, shape)) + rng.normal(0.0, 1.0, (68, 2))
            pose, c, _ = cpu(est.estimate, lm)
            times.append(c)
            if pose is None:
                continue
            e = np.abs(np.array(pose_angles(pose.head_to_camera)) - pose_angles(truth))
            errs.append(np.concatenate([np.degrees(e), 1e3 * np.abs(pose.translation - truth[:3, 3])]))
    return np.mean(errs, axis=0), ms(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object figure -> value")
    parser.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    args = parser.parse_args(argv)
    n_frames, n_seq = (40, 10) if args.quick else (150, 40)
    rng = np.random.default_rng(2026)
    camera = CameraModel(640, 480, 600.0, 600.0, 319.5, 239.5, name="webcam")
    detector, predictor = FaceDetector(), LandmarkPredictor()
    video = frames(n_frames, rng)
    f: dict[str, float] = {}

    # ---------------------------------------------------------------- stages while tracking
    tracker = FaceTracker(detector, predictor, params=FaceTrackerParams(detect_every=1))
    est = HeadPoseEstimator(FaceModel.mean68(), camera)
    motion = HeadMotion()
    au4 = HysteresisEvent(on=0.025, off=0.0125, min_duration_s=0.15, window_s=0.2)
    full_c, roi_c, lm_c, pose_c, cue_c, found = [], [], [], [], [], 0
    neutral = None
    for k, img in enumerate(video):
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        expected = tracker.expected_box()
        obs = tracker.process(gray)
        if not obs.found:
            continue
        found += 1
        if k % 3 == 0:
            _, c, _ = cpu(detector.detect, gray)
            full_c.append(c)
        if expected is not None:
            _, c, _ = cpu(detector.detect_near, gray, expected)
            roi_c.append(c)
        _, c, _ = cpu(predictor.predict, gray, obs.box)
        lm_c.append(c)
        pose, c, _ = cpu(est.estimate, obs.landmarks)
        if pose is None:
            continue
        pose_c.append(c)

        def cues(t=k / 30.0, lm=obs.landmarks, pose=pose):
            m = expression_measures(frontalise(camera.undistort_points(lm), pose, camera))
            motion.update(t, pose)
            return m, au4.update(t, 0.0 if neutral is None else neutral.brow_height - m.brow_height)

        (m, _), c, _ = cpu(cues)
        neutral = neutral or m
        cue_c.append(c)
    f.update({
        "frames": float(len(video)), "frames_found": float(found),
        "detect_full_ms": ms(full_c), "detect_roi_ms": ms(roi_c),
        "detect_speedup": float(np.median(full_c) / np.median(roi_c)),
        "landmarks_ms": ms(lm_c), "pose_tracking_ms": ms(pose_c), "cues_ms": ms(cue_c),
    })
    for every in (1, 3):
        pipe = FacePipeline(camera, params=FacePipelineParams(tracker=FaceTrackerParams(detect_every=every)),
                            detector=detector, predictor=predictor)
        c_all, w_all, searches, was_ready = [], [], [], False
        for k, img in enumerate(video):
            out, c, w = cpu(pipe.process, img, k / 30.0)
            if out.baseline_ready and not was_ready:  # the frame that adapts the model (once)
                f[f"pipeline_every{every}_baseline_frame_ms"] = 1e3 * c
            elif out.face_found and out.search is not FaceSearch.FULL:
                c_all.append(c)
                w_all.append(w)
                searches.append(out.search)
            was_ready = out.baseline_ready
        f[f"pipeline_every{every}_ms"] = ms(c_all)
        f[f"pipeline_every{every}_p90_ms"] = 1e3 * float(np.percentile(c_all, 90))
        f[f"pipeline_every{every}_wall_ms"] = ms(w_all)
        f[f"pipeline_every{every}_roi_share"] = searches.count(FaceSearch.ROI) / max(1, len(searches))

    # ---------------------------------------------------------------- PnP alone
    model = FaceModel.mean68()
    k_mat = camera.K
    shape = mean68_head()
    lm_c, ep_c, eplm_c, sq_c = [], [], [], []
    prng = np.random.default_rng(3)
    for seq in trajectories(prng, n_seq, 30):
        prev = None
        for truth in seq:
            lm = camera.project(transform_points(truth, shape)) + prng.normal(0.0, 1.0, (68, 2))
            pts = np.ascontiguousarray(lm[model.landmark_indices])
            sol, c, _ = cpu(solve_epnp, model.points, pts, k_mat)
            ep_c.append(c)
            _, c, _ = cpu(lambda: refine_lm(model.points, pts, k_mat, *solve_epnp(model.points, pts, k_mat), iterations=10))
            eplm_c.append(c)
            _, c, _ = cpu(cv2.solvePnP, model.points, pts, k_mat, None, flags=cv2.SOLVEPNP_SQPNP)
            sq_c.append(c)
            if prev is not None:
                sol, c, _ = cpu(refine_lm, model.points, pts, k_mat, *prev, iterations=2)
                lm_c.append(c)
            prev = sol
    f.update({"pnp_lm_tracking_ms": ms(lm_c), "pnp_epnp_ms": ms(ep_c), "pnp_epnp_lm_ms": ms(eplm_c),
              "pnp_sqpnp_ms": ms(sq_c)})

    # ---------------------------------------------------------------- Table 4.1 (synthetic)
    seqs = trajectories(np.random.default_rng(2024), n_seq, 30)
    for name, params, reset in (("epnp", PoseParams(track=False, refine_epnp=False), True),
                                ("epnp_lm", PoseParams(track=False), True), ("lm_tracking", PoseParams(), False)):
        e, t_ms = pose_table(camera, model, shape, seqs, 7, params, reset_each_frame=reset)
        for key, v in zip(("yaw_deg", "pitch_deg", "roll_deg", "tx_mm", "ty_mm", "tz_mm"), e):
            f[f"table_{name}_{key}"] = float(v)
        f[f"table_{name}_ms"] = t_ms

    # ---------------------------------------------------------------- model choice
    neutral_lm = []
    nrng = np.random.default_rng(9)
    for _ in range(10):
        h2c = head_to_camera_from_angles(0.0, 0.0, nrng.normal(0, 0.03), [nrng.normal(0, 0.03), nrng.normal(0, 0.02), 0.7])
        neutral_lm.append(camera.project(transform_points(h2c, shape)) + nrng.normal(0.0, 1.0, (68, 2)))
    candide = FaceModel.candide3()
    fit = adapt_shape(candide, neutral_lm, camera)
    fit68 = adapt_shape(model, neutral_lm, camera)
    short = seqs[: max(5, n_seq // 2)]
    for name, mdl in (("mean68", model), ("candide_generic", candide), ("candide_adapted", fit.model),
                      ("mean68_adapted", fit68.model)):
        e, _ = pose_table(camera, mdl, shape, short, 7, PoseParams(), reset_each_frame=False)
        f[f"model_{name}_yaw_deg"], f[f"model_{name}_pitch_deg"], f[f"model_{name}_roll_deg"] = (float(v) for v in e[:3])
    face = cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY)
    box = detector.detect(face)[0]
    real = predictor.predict(face, box)
    cam512 = CameraModel(512, 512, 600.0, 600.0, 255.5, 255.5, name="astronaut")
    for name, mdl in (("mean68", model), ("candide", candide)):
        pose = HeadPoseEstimator(mdl, cam512, params=PoseParams(track=False)).estimate(real)
        f[f"astronaut_{name}_rms_px"] = pose.reprojection_rms_px
        f[f"astronaut_{name}_pitch_deg"] = math.degrees(pose.pitch)
        f[f"astronaut_{name}_adapted_rms_px"] = adapt_shape(mdl, [real], cam512).rms_adapted_px
    f["astronaut_interocular_px"] = float(np.linalg.norm(real[45] - real[36]))

    if args.json:
        print(json.dumps(f))
        return 0
    print("Face benchmark, 640x480 webcam (f = 600 px), one core (cv2.setNumThreads(1)), median CPU ms per call")
    print(f"Stages while tracking ({int(f['frames_found'])}/{int(f['frames'])} frames with the face found):")
    print(f"  HOG detection, whole frame   : {f['detect_full_ms']:6.2f} ms")
    print(f"  HOG detection near the face  : {f['detect_roi_ms']:6.2f} ms  ({f['detect_speedup']:.0f}x cheaper)")
    print(f"  68 landmarks (dlib)          : {f['landmarks_ms']:6.2f} ms")
    print(f"  head pose (LM tracking + checks), right after dlib (cold caches): {f['pose_tracking_ms']:.2f} ms")
    print(f"  cues (frontalise, measures, events, speed): {f['cues_ms']:.2f} ms")
    for every, label in ((1, "detector near the face every frame (thesis)"), (3, "detector every 3rd frame (default)")):
        print(f"  whole pipeline, {label}: {f[f'pipeline_every{every}_ms']:.2f} ms "
              f"(p90 {f[f'pipeline_every{every}_p90_ms']:.2f}, wall {f[f'pipeline_every{every}_wall_ms']:.2f}; "
              f"{100 * f[f'pipeline_every{every}_roi_share']:.0f} % of frames ran the detector)")
    print(f"  the frame that ends the baseline (shape adaptation, eq. 4.3, once): {f.get('pipeline_every3_baseline_frame_ms', float('nan')):.0f} ms")
    print("PnP alone, 51 points (warm caches):")
    print(f"  LM from the previous pose (2 iterations): {f['pnp_lm_tracking_ms']:.3f} ms   (thesis C++: 0.234 ms)")
    print(f"  EPnP {f['pnp_epnp_ms']:.3f} ms, EPnP + LM {f['pnp_epnp_lm_ms']:.3f} ms, SQPnP {f['pnp_sqpnp_ms']:.3f} ms")
    print("Table 4.1 on synthetic projections (1 px noise), mean |error|:")
    print(f"  {'method':12s} {'tx mm':>6s} {'ty mm':>6s} {'tz mm':>6s} {'roll':>6s} {'yaw':>6s} {'pitch':>6s} {'ms':>6s}")
    for name, label in (("epnp", "EPnP"), ("epnp_lm", "EPnP + LM"), ("lm_tracking", "LM tracking")):
        print(f"  {label:12s} " + " ".join(f"{f[f'table_{name}_{k}']:6.2f}" for k in ("tx_mm", "ty_mm", "tz_mm", "roll_deg", "yaw_deg", "pitch_deg"))
              + f" {f[f'table_{name}_ms']:6.3f}")
    print("Model choice, the face being the 68-point mean shape (yaw / pitch / roll mean |error| deg):")
    for name, label in (("mean68", "mean68 (itself)"), ("mean68_adapted", "mean68 adapted"),
                        ("candide_generic", "CANDIDE-3 generic"), ("candide_adapted", "CANDIDE-3 adapted (eq. 4.3)")):
        print(f"  {label:28s}: {f[f'model_{name}_yaw_deg']:5.2f} / {f[f'model_{name}_pitch_deg']:5.2f} / {f[f'model_{name}_roll_deg']:5.2f}")
    print(f"Astronaut's real landmarks (outer eye corners {f['astronaut_interocular_px']:.0f} px apart), reprojection RMS:")
    for name, label in (("mean68", "mean68"), ("candide", "CANDIDE-3")):
        print(f"  {label:10s}: generic {f[f'astronaut_{name}_rms_px']:.2f} px (pitch {f[f'astronaut_{name}_pitch_deg']:+.1f} deg), "
              f"adapted to this frame {f[f'astronaut_{name}_adapted_rms_px']:.2f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
