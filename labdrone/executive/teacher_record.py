"""The teacher call in the flight record: what the face servo saw and, simulated, the truth.

`truth_view` measures the true front camera against the true face of the simulator's teacher
(`labdrone.lab.TeacherConfig.face_to_world`, the head the simulator draws): the camera-face
distance, the face's offset from the optical axis, the angle of the optical axis from square on
(from the head's z axis, into the face), and the face's yaw seen from the camera. `call_figures`
judges each call's hold by the teacher call's criterion: within ``STANDOFF_TOL_M`` of the
stand-off, face centred within ``CENTRED_M``, square within ``SQUARE_DEG``; and the closest the
camera came to the face during the call (it must never drift into the teacher).

`write_teacher_record` adds to a record directory ``teacher.npz`` / ``teacher.csv`` (the per-tick
rows of `labdrone.executive.teacher.TeacherLog`, and the truth columns ``true_*`` sampled at the
same times when the flight was simulated) and ``teacher.json`` (the calls, the interventions, the
figures). This module, like `labdrone.executive.mission_record`, is where ground truth is read.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from labdrone.drone.types import CameraId
from labdrone.geometry import invert_transform, pose_to_transform

__all__ = ["STANDOFF_TOL_M", "CENTRED_M", "SQUARE_DEG", "truth_view", "view_ok", "call_figures",
           "write_teacher_record", "format_call_figures"]

STANDOFF_TOL_M = 0.10
CENTRED_M = 0.05
SQUARE_DEG = 10.0


def truth_view(lab: Any, camera_to_body: np.ndarray, truth: Any, times: np.ndarray) -> dict[str, np.ndarray]:
    """The true view of the teacher's face at ``times`` (N,) s: ``distance`` (m, camera centre to
    the head origin), ``offset`` (m, head origin from the optical axis; ``face_x``, ``face_y`` its
    camera-frame components, x right, y down), ``square_deg`` (angle of the optical axis from the
    head's z axis), ``face_yaw_deg`` (the head's z axis turned about
    the camera's y axis: > 0 the face turned towards the image right), each (N,)."""
    tt, st = truth.t, truth.states
    size = None
    out = {k: np.full(len(times), math.nan) for k in ("distance", "offset", "face_x", "face_y", "square_deg",
                                                      "face_yaw_deg")}
    if len(tt) == 0:
        return out
    if lab.teacher.face_px is not None:
        import cv2

        img = cv2.imread(str(lab.teacher.image), cv2.IMREAD_GRAYSCALE)
        size = (img.shape[1], img.shape[0])
    for j, t in enumerate(times):
        i = int(min(max(np.searchsorted(tt, t), 0), len(tt) - 1))
        s = st[i]
        c2w = pose_to_transform(s[0:3], s[6], s[7], s[8]) @ camera_to_body
        h2c = invert_transform(c2w) @ lab.teacher.face_to_world(float(t), image_size_px=size)
        p, z = h2c[:3, 3], h2c[:3, 2]
        out["distance"][j] = float(np.linalg.norm(p))
        out["offset"][j] = float(math.hypot(p[0], p[1]))
        out["face_x"][j], out["face_y"][j] = float(p[0]), float(p[1])
        out["square_deg"][j] = math.degrees(math.acos(max(-1.0, min(1.0, float(z[2])))))
        out["face_yaw_deg"][j] = math.degrees(math.atan2(float(z[0]), float(z[2])))
    return out


def view_ok(view: dict[str, np.ndarray], standoff: float) -> np.ndarray:
    """(N,) bool: the teacher call's criterion on a `truth_view`."""
    return ((np.abs(view["distance"] - standoff) <= STANDOFF_TOL_M) & (view["offset"] <= CENTRED_M)
            & (view["square_deg"] <= SQUARE_DEG))


def call_figures(context: Any, truth: Any, *, step_s: float = 0.03) -> list[dict[str, Any]]:
    """One dict per call of the run: source, times, reason, held (s), and with ``truth`` the
    share of the held time that met the criterion (``ok_fraction``), the medians of the errors
    and the closest approach (``min_distance_m``) over the whole call."""
    teacher = context.teacher
    standoff = float(context.lab.mission.teacher_standoff_m)
    c2b = context.camera_to_body[CameraId.FRONT]
    out = []
    t_last = context.log.rows[-1][0] if context.log.rows else context.now()
    for call in teacher.log.calls:
        t_end = call.t_end if math.isfinite(call.t_end) else t_last
        d: dict[str, Any] = {"source": call.source, "pre_empted": call.stage_before, "t_start": call.t_start,
                             "t_hold": call.t_hold, "t_end": t_end, "reason": call.reason or "running",
                             "held": call.held, "hold_s": (t_end - call.t_hold) if math.isfinite(call.t_hold) else 0.0,
                             "standoff_m": standoff}
        if truth is not None and len(truth) > 0:
            whole = truth_view(context.lab, c2b, truth, np.arange(call.t_start, t_end, step_s))
            d["min_distance_m"] = float(np.nanmin(whole["distance"])) if len(whole["distance"]) else math.nan
            if math.isfinite(call.t_hold) and t_end > call.t_hold:
                view = truth_view(context.lab, c2b, truth, np.arange(call.t_hold, t_end, step_s))
                ok = view_ok(view, standoff)
                d.update(ok_fraction=float(ok.mean()),
                         median_distance_error_m=float(np.median(np.abs(view["distance"] - standoff))),
                         median_offset_m=float(np.median(view["offset"])),
                         median_square_deg=float(np.median(view["square_deg"])),
                         p95_offset_m=float(np.percentile(view["offset"], 95)))
        out.append(d)
    return out


def format_call_figures(figures: list[dict[str, Any]]) -> str:
    """One line per call, for the terminal."""
    lines = []
    for f in figures:
        line = (f"  teacher call ({f['source']}, {f['pre_empted']} pre-empted): {f['reason']}; held "
                f"{f['hold_s']:.1f} s at {f['standoff_m']:.2f} m")
        if "ok_fraction" in f:
            line += (f"; in view {100 * f['ok_fraction']:.0f} % (median error {100 * f['median_distance_error_m']:.1f} cm "
                     f"stand-off, {100 * f['median_offset_m']:.1f} cm centring, {f['median_square_deg']:.1f} deg square)")
        if "min_distance_m" in f:
            line += f"; closest {f['min_distance_m']:.2f} m"
        lines.append(line)
    return "\n".join(lines)


def write_teacher_record(directory: str | Path, context: Any, truth: Any = None) -> Path | None:
    """Write ``teacher.npz``, ``teacher.csv`` and ``teacher.json`` into ``directory`` (module
    docstring); nothing when the run had no teacher service. Returns the JSON's path."""
    teacher = getattr(context, "teacher", None)
    if teacher is None:
        return None
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    cols = teacher.log.COLUMNS
    rows = teacher.log.rows
    arrays = {c: np.array([r[i] for r in rows], dtype=str if c == "phase" else float) for i, c in enumerate(cols)}
    header = list(cols)
    table = [list(r) for r in rows]
    if truth is not None and len(truth) > 0 and rows:
        view = truth_view(context.lab, context.camera_to_body[CameraId.FRONT], truth, arrays["t"])
        for k, v in view.items():
            arrays[f"true_{k}"] = v
            header.append(f"true_{k}")
        for j, r in enumerate(table):
            r.extend(float(view[k][j]) for k in view)
    np.savez_compressed(d / "teacher.npz", **arrays)
    with open(d / "teacher.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(table)
    interventions = [{"t": t, **v} for t, k, v in context.log.events if k == "intervention"]
    meta = {"calls": call_figures(context, truth), "interventions": interventions,
            "face_losses": teacher.face_losses,
            "lab_server": None if teacher.server is None else {"target": teacher.server.target.describe(),
                                                               "sent": teacher.server.sent,
                                                               "errors": teacher.server.errors}}
    path = d / "teacher.json"
    path.write_text(json.dumps(meta, indent=1, default=float) + "\n", encoding="utf-8")
    return path
