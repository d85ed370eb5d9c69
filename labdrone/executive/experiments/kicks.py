"""``kicks``: thesis §3.8.1, Figs. 3.12-3.22: repeated pushes along x, y and yaw during the inspection.

The scenario (``trees/experiments/kicks.toml``) flies without a map source (``[sim.slam]
enabled = false``): as in the thesis' experiment the localisation is the instrument's homography,
and while it is lost only navdata and the prediction model carry the estimate. The pushes
(``kind = "push"``: a hand carrying the drone for a fraction of a second, which the navdata sees)
are big enough to throw the instrument out of the camera's view along y and yaw; along x (the
stand-off axis: the instrument faces -x) the drone is pushed towards or away from it, which keeps
it in view.

Per push, from ground truth and the mission record:

- ``left_view``: the tracker lost the instrument for at least ``lost_frames_min`` frames, and
  ``min_visible``: the smallest share of the panel inside the true camera's image (0: wholly out);
- ``navdata_share``: the share of the lost ticks during which no pose source corrected the filter
  (the estimate was navdata + prediction); ``estimate_error_at_reacquire_m``: the estimate's
  position error when the tracker found the instrument again (what brought it back into view);
- ``reacquired_s``: the push to the tracker's next find; ``recentred_s``: the push to the first
  instant from which the 3-D error to the stand-off view (lateral and stand-off depth together)
  stays under ``recentred_m`` and ``recentred_deg`` for ``hold_s``;
- ``recovered``: re-centred within ``recovery_s``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from labdrone.drone.types import CameraId
from labdrone.executive.mission_record import view_errors
from labdrone.geometry import pose_to_transform

from .scenario import (
    SCENARIO_DIR,
    fly,
    inspection,
    load_scenario,
    num,
    settled_after,
    track_episodes,
)

__all__ = ["SCENARIO", "run_seed", "measure", "visible_share"]

SCENARIO = SCENARIO_DIR / "kicks.toml"


def visible_share(run: Any, t: float) -> float:
    """Share (0..1) of the instrument's panel inside the true front camera's image at ``t``."""
    truth, mission = run.drone.truth, run.mission
    s = truth.at(t)
    c2w = pose_to_transform(s.position, s.roll, s.pitch, s.yaw) @ mission.camera_to_body[CameraId.FRONT]
    inst = mission.lab.instrument(mission.instrument)
    cam = mission.lab.front_camera
    corners = inst.plane_to_world(t) @ np.array([[x * inst.width_m, y * inst.height_m, 0.0, 1.0]
                                                  for x in (-0.5, 0.5) for y in (-0.5, 0.5)]).T
    pc = np.linalg.inv(c2w) @ corners
    if np.any(pc[2] <= 0.05):
        return 0.0
    u = cam.fx * pc[0] / pc[2] + cam.cx
    v = cam.fy * pc[1] / pc[2] + cam.cy
    # axis-aligned extent of the projected panel, clipped to the image: near square-on views
    full = (u.max() - u.min()) * (v.max() - v.min())
    du = max(0.0, min(u.max(), cam.width) - max(u.min(), 0.0))
    dv = max(0.0, min(v.max(), cam.height) - max(v.min(), 0.0))
    return float(du * dv / full) if full > 0 else 0.0


def _estimate_error(run: Any, t: float) -> float:
    rows = run.mission.log.rows
    r = next((r for r in rows if r[0] >= t), rows[-1])
    return float(np.linalg.norm(np.array(r[1:4]) - run.drone.truth.at(r[0]).position))


def measure(run: Any, scenario: Any) -> dict[str, Any]:
    """The per-push figures and the verdict of a flown kicks scenario (module docstring)."""
    get = scenario.get
    lost_min = int(get("lost_frames_min", 10.0))
    recovery_s, hold_s = get("recovery_s", 8.0), get("hold_s", 1.0)
    metres, degrees = get("recentred_m", 0.05), get("recentred_deg", 5.0)
    must_leave = list(scenario.settings.get("must_leave_view", ["y", "yaw"]))
    start, end = inspection(run)
    kicks = [(e.t, e.detail) for e in run.drone.truth.events_of("kick")]
    planned = scenario.lab_doc["sim"].get("kicks", [])
    err = view_errors(run.mission, run.drone.truth, start, end)
    rows = run.mission.log.rows
    per_kick = []
    for k, (t_k, detail) in enumerate(kicks):
        axis = detail.split()[0]
        t_next = kicks[k + 1][0] if k + 1 < len(kicks) else end
        episodes = [e for e in track_episodes(run, t_k - 0.1, t_next) if e[0] <= t_k + 1.5]
        worst = max(episodes, key=lambda e: e[2], default=None)
        lost_frames = 0 if worst is None else worst[2]
        t_back = math.inf if worst is None else worst[1]
        lost_rows = [r for r in rows if worst is not None and worst[0] <= r[0] < min(worst[1], t_next)]
        window = err[(err[:, 0] >= t_k) & (err[:, 0] <= t_next)]
        recentred = settled_after(err[err[:, 0] <= t_next], t_k if worst is None else t_back, metres=metres,
                                  degrees=degrees, hold_s=hold_s)
        shares = [visible_share(run, t) for t in np.arange(t_k, min(t_k + 3.0, t_next), 0.1)]
        row = dict(
            t_s=num(t_k, 2), push=detail, axis=axis,
            in_inspection=bool(start < t_k < end - recovery_s),
            peak_error_m=num(window[:, 3].max() if len(window) else math.nan),
            peak_angle_deg=num(window[:, 2].max() if len(window) else math.nan, 1),
            lost_frames=int(lost_frames), left_view=bool(lost_frames >= lost_min),
            min_visible=num(min(shares) if shares else math.nan, 2),
            navdata_share=num(np.mean([r[15] == "none" for r in lost_rows]) if lost_rows else math.nan, 2),
            estimate_error_at_reacquire_m=num(_estimate_error(run, t_back) if math.isfinite(t_back) else math.nan),
            reacquired_s=num(t_back - t_k, 2), recentred_s=num(recentred - t_k, 2),
            recovered=bool(recentred - t_k <= recovery_s))
        per_kick.append(row)
    why = []
    if not run.result.ok:
        why.append(f"tree failed: {run.summary.reason}")
    if len(kicks) != len(planned):
        why.append(f"{len(kicks)} pushes happened, {len(planned)} planned")
    for r in per_kick:
        if not r["in_inspection"]:
            why.append(f"push at {r['t_s']} s outside the inspection")
        if not r["recovered"]:
            why.append(f"push {r['push']} at {r['t_s']} s not re-centred within {recovery_s:g} s")
        if r["axis"] in must_leave and not r["left_view"]:
            why.append(f"push {r['push']} at {r['t_s']} s did not throw the instrument out of view")
    return dict(success=not why, why="; ".join(why), inspection_s=num(end - start, 1),
                pushes=len(per_kick), recovered=sum(r["recovered"] for r in per_kick),
                left_view=sum(r["left_view"] for r in per_kick),
                worst_recentred_s=num(max((r["recentred_s"] or math.inf) for r in per_kick) if per_kick else math.nan, 2),
                kicks=per_kick)


def run_seed(seed: int, out_dir: str | None = None, overrides: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Fly the kicks scenario with ``seed`` and measure it (a JSON-able row)."""
    scenario = load_scenario(SCENARIO, overrides)
    run = fly(scenario, seed, out_dir)
    return {"seed": seed, **measure(run, scenario)}
