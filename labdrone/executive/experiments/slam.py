"""``slam-vs-homography``: thesis §3.4.5 and §3.8.3, Figs. 3.31-3.33: near the instrument the SLAM
source alone drifts and loses tracking; the homography hand-over holds the pose.

The thesis flew the mission on its homography hand-over and fed the recorded data offline to
the approach of [15] (PTAM only), comparing the two pose estimates. Here both run in one flight:
the mission flies with its source switch (`labdrone.executive.source_switch`: the world source far,
the homography near), and a shadow estimator (`ShadowEstimator`, ``slam_only``) gets every SLAM pose
the drone delivers, the navdata and the commands, and no homography. The scenario
(``trees/experiments/slam-vs-homography.toml``) switches on the SLAM model's degradation near a
planar instrument (`labdrone.drone.sim.slam_sensor`; the calibration is in the file).

"Near the object" is the inspection (the stand-off view). Per estimator, the error that matters
for holding the view: the estimated camera pose relative to the instrument's landmark (the pose
the servo acts on) against the true camera relative to the true instrument, position (m) and
angle (deg); and the world-frame position error. Also the SLAM sensor's tracking share and jumps
near the object, and the SLAM-only error in bands of distance on the approach (``approach``:
drift and jumps growing as the instrument fills the view). Success: the SLAM-only median
relative error near the object is at least ``ratio_min`` times the homography's.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from labdrone.drone.types import CameraId
from labdrone.geometry import invert_transform, pose_to_transform, rotation_angle

from .scenario import SCENARIO_DIR, fly, inspection, load_scenario, num
from .shadow import ShadowEstimator

__all__ = ["SCENARIO", "run_seed", "measure", "fly_with_shadow", "relative_errors"]

SCENARIO = SCENARIO_DIR / "slam-vs-homography.toml"
_BANDS = ((2.5, 3.5), (2.0, 2.5), (1.6, 2.0))  # camera-instrument distance bands on the approach (m)


def fly_with_shadow(scenario: Any, seed: int, out_dir: str | None) -> tuple[Any, ShadowEstimator]:
    """The flight (homography hand-over) and its SLAM-only shadow."""
    shadow = ShadowEstimator(slam_only=True)
    run = fly(scenario, seed, out_dir, before_tick=shadow.hook)
    if out_dir is not None:
        shadow.save(os.path.join(out_dir, "shadow.npz"), "SLAM only (shadow)")
    return run, shadow


def relative_errors(run: Any, est: np.ndarray) -> np.ndarray:
    """(K, 5): t, relative position error (m), relative angle error (deg), world position error (m),
    true camera-instrument distance (m), for estimate rows ``est`` (t, x, y, z, roll, pitch, yaw)."""
    mission, truth = run.mission, run.drone.truth
    c2b = mission.camera_to_body[CameraId.FRONT]
    landmark = mission.landmarks.get(mission.instrument)
    inst = mission.lab.instrument(mission.instrument)
    out = []
    for t, x, y, z, roll, pitch, yaw in est:
        s = truth.at(float(t))
        true_c2w = pose_to_transform(s.position, s.roll, s.pitch, s.yaw) @ c2b
        est_c2w = pose_to_transform(np.array([x, y, z]), roll, pitch, yaw) @ c2b
        true_rel = invert_transform(inst.plane_to_world(float(t))) @ true_c2w
        est_rel = invert_transform(landmark) @ est_c2w if landmark is not None else est_c2w * math.nan
        out.append((t, float(np.linalg.norm(est_rel[:3, 3] - true_rel[:3, 3])),
                    math.degrees(rotation_angle(est_rel[:3, :3].T @ true_rel[:3, :3])),
                    float(np.linalg.norm(est_c2w[:3, 3] - true_c2w[:3, 3])), float(np.linalg.norm(true_rel[:3, 3]))))
    return np.array(out).reshape(-1, 5)


def measure(run: Any, shadow: ShadowEstimator, scenario: Any) -> dict[str, Any]:
    """The slam-vs-homography table row (module docstring)."""
    start, end = inspection(run)
    if not math.isfinite(start):
        return dict(success=False, why=f"no inspection: {run.summary.reason}")
    rows = np.array([(r[0], r[1], r[2], r[3], r[7], r[8], r[9]) for r in run.mission.log.rows])
    sh = shadow.table()[:, :7]
    def near(a: np.ndarray) -> np.ndarray:  # the rows of the inspection
        return a[(a[:, 0] >= start) & (a[:, 0] <= end)]

    ours, slam = relative_errors(run, near(rows)), relative_errors(run, near(sh))
    slam_tracking = float(np.mean(shadow.table()[(sh[:, 0] >= start) & (sh[:, 0] <= end), 7]))
    t_placed = next((t for t, k, _ in run.mission.log.events if k in ("instrument_localised", "landmark")), None)
    approach_rows = sh[(sh[:, 0] < start) & (sh[:, 0] >= (t_placed if t_placed is not None else 0.0))]
    appr = relative_errors(run, approach_rows) if len(approach_rows) else np.zeros((0, 5))
    bands = {}
    for lo, hi in _BANDS:
        sel = appr[(appr[:, 4] >= lo) & (appr[:, 4] < hi)] if len(appr) else appr
        bands[f"{lo:g}-{hi:g} m"] = num(np.median(sel[:, 1]) if len(sel) else math.nan)
    ratio_min = scenario.get("ratio_min", 3.0)
    ours_med, slam_med = float(np.median(ours[:, 1])), float(np.median(slam[:, 1]))
    ratio = slam_med / ours_med if ours_med > 0 else math.inf
    why = []
    if not ratio >= ratio_min:
        why.append(f"SLAM-only error near the object {slam_med:.3f} m is only {ratio:.1f}x the homography's "
                   f"{ours_med:.3f} m (< {ratio_min:g}x)")
    return dict(
        success=not why, why="; ".join(why), near_from_s=num(start, 1), near_to_s=num(end, 1),
        homography_median_error_m=num(ours_med), homography_max_error_m=num(ours[:, 1].max()),
        homography_median_angle_deg=num(np.median(ours[:, 2]), 2),
        slam_only_median_error_m=num(slam_med), slam_only_max_error_m=num(slam[:, 1].max()),
        slam_only_median_angle_deg=num(np.median(slam[:, 2]), 2),
        homography_world_error_m=num(np.median(ours[:, 3])), slam_only_world_error_m=num(np.median(slam[:, 3])),
        ratio=num(ratio, 2), slam_tracking_near=num(slam_tracking, 3),
        slam_jumps=int(getattr(run.drone.slam, "jumps", 0)) if hasattr(run.drone, "slam") else 0,
        slam_only_approach_error_m=bands, flight_ok=bool(run.result.ok))


def run_seed(seed: int, out_dir: str | None = None, overrides: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Fly the slam-vs-homography scenario with ``seed`` and measure both estimates (a JSON-able row)."""
    scenario = load_scenario(SCENARIO, overrides)
    run, shadow = fly_with_shadow(scenario, seed, out_dir)
    return {"seed": seed, **measure(run, shadow, scenario)}
