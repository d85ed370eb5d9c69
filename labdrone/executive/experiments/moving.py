"""``moving-instrument``: thesis §3.8.1, Fig. 3.27: the instrument carried around the room, followed.

The scenario (``trees/experiments/moving-instrument.toml``) gives the oscilloscope a path
(``[[instruments.path]]`` keyframes): taken off the bench during the inspection, carried across
the room and turned on the way, then held still. No map source, as in the thesis' experiment: the
homography is the only pose source, and the drone keeps the stand-off view of the moving panel.

Figures, by ground truth (`view_errors`: the true camera against the stand-off view of the true,
moving instrument): while it moves, the share of the time within ``follow_m`` (3-D) and
``follow_deg``, the median and largest 3-D error, the tracker's losses; after it stops, the time
until re-centred (``recentred_m`` in 3-D, ``recentred_deg``, held ``hold_s``); and the camera's
path against the instrument's (``path_m``: how far it was carried, ``camera_offset_m``: the
camera's final displacement minus the instrument's, in the floor plane).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from labdrone.autopilot import fronto_parallel_camera_to_object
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

__all__ = ["SCENARIO", "run_seed", "measure"]

SCENARIO = SCENARIO_DIR / "moving-instrument.toml"


def _path(scenario: Any) -> list[dict[str, Any]]:
    inst = next(i for i in scenario.lab_doc["instruments"] if i["name"] == scenario.settings.get(
        "instrument", "oscilloscope"))
    return list(inst.get("path", []))


def measure(run: Any, scenario: Any) -> dict[str, Any]:
    """The moving-instrument table row (module docstring)."""
    get = scenario.get
    path = _path(scenario)
    if len(path) < 2:
        return dict(success=False, why="the scenario's instrument has no path")
    centres = np.array([k["center_m"] for k in path], dtype=float)
    moving = [k for k in range(1, len(path)) if np.linalg.norm(centres[k] - centres[k - 1]) > 1e-6
              or path[k]["facing_deg"] != path[k - 1]["facing_deg"]]
    t_move, t_stop = float(path[moving[0] - 1]["t_s"]), float(path[moving[-1]]["t_s"])
    carried = float(sum(np.linalg.norm(centres[k] - centres[k - 1]) for k in range(1, len(path))))
    start, end = inspection(run)
    truth = run.drone.truth
    err = view_errors(run.mission, truth, t_move, t_stop)
    ok = (err[:, 3] <= get("follow_m", 0.10)) & (err[:, 2] <= get("follow_deg", 5.0))
    after = view_errors(run.mission, truth, t_stop, end)
    recentred = settled_after(after, t_stop, metres=get("recentred_m", 0.05), degrees=get("recentred_deg", 5.0),
                              hold_s=get("hold_s", 1.0))
    c2b = run.mission.camera_to_body[CameraId.FRONT]

    def camera_xy(t: float) -> np.ndarray:
        s = truth.at(t)
        return (pose_to_transform(s.position, s.roll, s.pitch, s.yaw) @ c2b)[:2, 3]

    inst = run.mission.lab.instrument(run.mission.instrument)
    view = fronto_parallel_camera_to_object(float(run.mission.lab.mission.instrument_standoff_m))

    def wanted_xy(t: float) -> np.ndarray:  # where the stand-off view of the instrument is
        return (inst.plane_to_world(t) @ view)[:2, 3]

    moved_wanted = wanted_xy(end - 0.5) - wanted_xy(t_move - 1.0)
    moved_cam = camera_xy(end - 0.5) - camera_xy(t_move - 1.0)
    losses = track_episodes(run, t_move, t_stop)
    row = dict(
        moves_s=num(t_stop - t_move, 1), path_m=num(carried, 2),
        inspection_from_s=num(start, 1), inspection_to_s=num(end, 1),
        followed_fraction=num(ok.mean() if len(ok) else math.nan, 3),
        median_error_3d_m=num(np.median(err[:, 3]) if len(err) else math.nan),
        max_error_3d_m=num(err[:, 3].max() if len(err) else math.nan),
        max_angle_deg=num(err[:, 2].max() if len(err) else math.nan, 1),
        tracking_losses=len(losses), frames_lost=int(sum(e[2] for e in losses)),
        recentred_after_stop_s=num(recentred - t_stop, 2),
        camera_moved_m=num(float(np.linalg.norm(moved_cam)), 2),
        camera_offset_m=num(float(np.linalg.norm(moved_cam - moved_wanted)), 3))
    why = []
    if not run.result.ok:
        why.append(f"tree failed: {run.summary.reason}")
    if not (start < t_move and end > t_stop + get("recentre_s", 5.0)):
        why.append(f"the inspection ({start:.1f}-{end:.1f} s) does not cover the path ({t_move:g}-{t_stop:g} s) "
                   "and the re-centring after it")
    if not (row["followed_fraction"] or 0.0) >= get("followed_fraction_min", 0.9):
        why.append(f"followed within {get('follow_m', 0.10):g} m only {row['followed_fraction']} of the time")
    if not recentred - t_stop <= get("recentre_s", 5.0):
        why.append(f"not re-centred within {get('recentre_s', 5.0):g} s of the stop")
    if not row["camera_offset_m"] <= get("offset_max_m", 0.10):
        why.append(f"the camera's displacement is {row['camera_offset_m']} m off the instrument's")
    return dict(success=not why, why="; ".join(why), **row)


def run_seed(seed: int, out_dir: str | None = None, overrides: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Fly the moving-instrument scenario with ``seed`` and measure it (a JSON-able row)."""
    scenario = load_scenario(SCENARIO, overrides)
    run = fly(scenario, seed, out_dir)
    return {"seed": seed, **measure(run, scenario)}
