"""Marker-board localiser benchmark (issue 14): cost per frame and accuracy on simulator frames.

Frames are rendered by `labdrone.drone.sim.render.Renderer` from the marker lab
(``trees/lab_markers.toml``) through the front camera's image pipeline (2 grey levels of noise,
exposure drift, rolling shutter), 640x360, one core (``cv2.setNumThreads(1)``). Times are medians
(and 95th percentiles) per frame, both wall time (``perf_counter``) and the thread's CPU time
(``thread_time``, insensitive to the other processes sharing the machine).

Figures
-------
- cost with 3 boards in view (the issue's goal: <= 5 ms): detection (``ArucoDetector`` and the
  edge-line corners), pose (joint PnP, outlier rejection, covariance), whole ``localise``; the
  same with more boards in view and with none (a bare wall: detection only);
- accuracy over seeded views where the mission flies (0-8.3 m down the room): body position and
  yaw error, medians and 95th percentiles, the share of views with a pose, and the mean NEES of the
  6-dof pose with `SIMULATOR_MARKER_SIGMA_PX` (6 expected; chi-square 95 % bounds given);
- ``--calibrate``: the mean NEES for a range of corner noises on other seeds, and the corner noise
  that would make it 6.

Usage: ``python benchmarks/bench_markers.py [--json] [--quick] [--calibrate]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import cv2
import numpy as np

cv2.setNumThreads(1)

from scipy.spatial.transform import Rotation  # noqa: E402
from scipy.stats import chi2  # noqa: E402

from labdrone.drone.sim.camera import CameraPipeline  # noqa: E402
from labdrone.drone.sim.render import Renderer  # noqa: E402
from labdrone.geometry import concat, matrix_to_euler, pose_to_transform  # noqa: E402
from labdrone.lab import default_lab_path, load_lab  # noqa: E402
from labdrone.perception.camera import CameraModel  # noqa: E402
from labdrone.perception.markers import SIMULATOR_MARKER_SIGMA_PX, MarkerLocaliser, MarkerParams  # noqa: E402

MARKER_LAB = default_lab_path().with_name("lab_markers.toml")

# (body position m, yaw rad) of the cost views and how many boards each sees
THREE_BOARDS = ((6.5, -0.5, 1.6), -0.1)   # front_right, front_top, near_middle
MANY_BOARDS = ((0.0, 0.0, 1.2), 0.0)      # the pad: the front wall's and the side walls' boards
NO_BOARD = ((2.0, 0.0, 1.2), math.pi)     # the back wall


def _localiser(lab, sigma: float | None = None) -> MarkerLocaliser:
    cam = lab.front_camera
    extra = {} if sigma is None else {"corner_sigma_px": sigma}
    return MarkerLocaliser(lab.markers, CameraModel.from_config(cam, images_are_pinhole=True), cam.camera_to_body,
                           params=MarkerParams.for_camera(cam, video=lab.sim.video, **extra))


def _frames(lab, renderer, view, n: int, seed: int = 0):
    """``n`` frames of ``view`` (each with its own noise and a millimetre of jitter) and the pose."""
    cam = lab.front_camera
    rng = np.random.default_rng(seed)
    pipe = CameraPipeline(cam, lab.sim.video, renderer, rng)
    out = []
    for _ in range(n):
        pos = np.array(view[0]) + rng.normal(0.0, 0.002, 3)
        b2w = pose_to_transform(pos, 0.0, 0.0, view[1])
        c2w = concat(cam.camera_to_body, b2w)
        out.append((pipe.develop(pipe.take(1.0, 1.1, c2w, np.zeros(3), cam.camera_to_body)).image, b2w))
    return out


def _time(fn, items):
    wall, cpu = [], []
    result = None
    for item in items:
        w0, c0 = time.perf_counter(), time.thread_time()
        result = fn(item)
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu)), 1e3 * float(np.percentile(cpu, 95)), result


def cost(lab, renderer, loc, n: int) -> dict:
    figures: dict = {}
    for label, view in (("3_boards", THREE_BOARDS), ("many_boards", MANY_BOARDS), ("no_board", NO_BOARD)):
        frames = _frames(lab, renderer, view, n)
        detections = [loc.detect(img) for img, _ in frames]
        n_boards = len({b for b in detections[0].boards})
        w_det, c_det, c_det95, _ = _time(loc.detect, [img for img, _ in frames])
        pairs = list(zip(detections, [b for _, b in frames]))
        w_pose, c_pose, c_pose95, _ = _time(
            lambda p: loc.localise_detection(p[0], t_capture=1.0, prior_body_to_world=p[1],
                                             camera_rate_rad_s=np.zeros(3)), pairs)
        w_all, c_all, c_all95, fix = _time(
            lambda f: loc.localise(f[0], t_capture=1.0, prior_body_to_world=f[1], camera_rate_rad_s=np.zeros(3)),
            frames)
        figures.update({
            f"{label}_boards_in_view": n_boards, f"{label}_markers": int(len(detections[0].ids)),
            f"{label}_detect_ms_wall": w_det, f"{label}_detect_ms_cpu": c_det, f"{label}_detect_ms_cpu_p95": c_det95,
            f"{label}_pose_ms_wall": w_pose, f"{label}_pose_ms_cpu": c_pose, f"{label}_pose_ms_cpu_p95": c_pose95,
            f"{label}_localise_ms_wall": w_all, f"{label}_localise_ms_cpu": c_all,
            f"{label}_localise_ms_cpu_p95": c_all95,
        })
    return figures


def _views(seed: int, n: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        pos = np.array([rng.uniform(0.0, 8.3), rng.uniform(-1.5, 2.0), rng.uniform(0.8, 1.9)])
        yaw = rng.uniform(-0.6, 0.6)
        roll, pitch = rng.normal(0.0, 0.03, 2)
        rate = np.array([rng.normal(0.0, 0.05), rng.normal(0.0, 0.05), rng.normal(0.0, 0.3)])
        yield pose_to_transform(pos, roll, pitch, yaw), rate


def accuracy(lab, renderer, locs: dict, seed: int, n: int) -> dict:
    """Per localiser label: errors and NEES over ``n`` views of ``seed``."""
    cam = lab.front_camera
    pipe = CameraPipeline(cam, lab.sim.video, renderer, np.random.default_rng(seed))
    stats = {k: {"pos": [], "yaw": [], "nees": [], "found": 0} for k in locs}
    for b2w, rate in _views(seed, n):
        c2w = concat(cam.camera_to_body, b2w)
        img = pipe.develop(pipe.take(1.0, 1.1, c2w, rate, cam.camera_to_body)).image
        for key, loc in locs.items():
            fix = loc.localise(img, t_capture=1.0, prior_body_to_world=b2w,
                               camera_rate_rad_s=cam.camera_to_body[:3, :3].T @ rate)
            if not fix.found:
                continue
            s = stats[key]
            s["found"] += 1
            s["pos"].append(float(np.linalg.norm(fix.body_to_world[:3, 3] - b2w[:3, 3])))
            s["yaw"].append(abs(math.degrees(matrix_to_euler(fix.body_to_world[:3, :3])[2]
                                             - matrix_to_euler(b2w[:3, :3])[2])))
            e = np.concatenate([fix.camera_to_world[:3, 3] - c2w[:3, 3],
                                Rotation.from_matrix(fix.camera_to_world[:3, :3] @ c2w[:3, :3].T).as_rotvec()])
            s["nees"].append(float(e @ np.linalg.solve(fix.covariance, e)))
    return stats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object figure -> value")
    parser.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    parser.add_argument("--calibrate", action="store_true", help="also scan the corner noise for NEES = 6")
    args = parser.parse_args(argv)
    n_cost, n_views = (10, 30) if args.quick else (60, 150)
    lab = load_lab(MARKER_LAB)
    renderer = Renderer(lab)
    loc = _localiser(lab)
    figures = {"frame": f"{lab.front_camera.width}x{lab.front_camera.height}", "threads": cv2.getNumThreads()}
    figures.update(cost(lab, renderer, loc, n_cost))
    s = accuracy(lab, renderer, {"sim": loc}, seed=200, n=n_views)["sim"]
    k = len(s["nees"])
    lo, hi = chi2.ppf([0.025, 0.975], 6 * max(k, 1)) / max(k, 1)
    figures.update({
        "views": n_views, "views_with_pose": s["found"],
        "position_error_cm_median": 100 * float(np.median(s["pos"])),
        "position_error_cm_p95": 100 * float(np.percentile(s["pos"], 95)),
        "yaw_error_deg_median": float(np.median(s["yaw"])), "yaw_error_deg_p95": float(np.percentile(s["yaw"], 95)),
        "corner_sigma_px": SIMULATOR_MARKER_SIGMA_PX, "mean_nees": float(np.mean(s["nees"])),
        "nees_bounds_95": [float(lo), float(hi)],
    })
    if args.calibrate:
        sigmas = (0.06, 0.07, 0.08, 0.09, 0.1, 0.12)
        scan = accuracy(lab, renderer, {f"{sg:g}": _localiser(lab, sg) for sg in sigmas}, seed=201, n=n_views)
        means = [float(np.mean(scan[f"{sg:g}"]["nees"])) for sg in sigmas]
        figures["calibration_mean_nees"] = dict(zip((f"{sg:g}" for sg in sigmas), means))
        # NEES falls with sigma; interpolate log(NEES) against log(sigma) for 6
        figures["calibrated_sigma_px"] = float(np.exp(np.interp(math.log(6.0), np.log(means[::-1]),
                                                                np.log(sigmas[::-1]))))
    if args.json:
        print(json.dumps(figures))
        return 0
    for label in ("3_boards", "many_boards", "no_board"):
        print(f"{label:12s}: {figures[label + '_boards_in_view']} boards, {figures[label + '_markers']} markers; "
              f"detect {figures[label + '_detect_ms_cpu']:.2f} ms cpu (p95 {figures[label + '_detect_ms_cpu_p95']:.2f}), "
              f"pose {figures[label + '_pose_ms_cpu']:.2f} ms, localise {figures[label + '_localise_ms_cpu']:.2f} ms cpu "
              f"(p95 {figures[label + '_localise_ms_cpu_p95']:.2f}; wall {figures[label + '_localise_ms_wall']:.2f})")
    print(f"accuracy over {n_views} views: pose in {s['found']}; position {figures['position_error_cm_median']:.2f} cm "
          f"median, {figures['position_error_cm_p95']:.2f} cm p95; yaw {figures['yaw_error_deg_median']:.3f} deg "
          f"median, {figures['yaw_error_deg_p95']:.3f} p95; mean NEES {figures['mean_nees']:.2f} "
          f"(sigma {SIMULATOR_MARKER_SIGMA_PX} px; 95 % bounds {lo:.2f}-{hi:.2f})")
    if args.calibrate:
        print("calibration (seed 201): mean NEES by corner sigma",
              {k: round(v, 2) for k, v in figures["calibration_mean_nees"].items()},
              f"-> sigma for NEES 6: {figures['calibrated_sigma_px']:.3f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
