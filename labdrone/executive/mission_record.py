"""The mission's outcome and its flight record directory.

`summarise` turns a finished run into a `MissionSummary`: stage durations, the inspection and how
long the instrument was held centred, tracking losses, and — when the drone is simulated — the
ground-truth figures (landing error on the pad, true centring); against the AR.Drone emulator its
simulator's truth, read over the emulator-only side channel (`labdrone.drone.ardrone2.truth_channel`).
This module is the one place that reads ground truth (``drone.truth``); behaviours and the
pipeline never do.

`write_record` fills a record directory: ``mission.npz``/``mission.csv`` (per-tick estimator
state, source, stage, tracker, command, target), ``truth.npz`` (simulator), ``mission.json``
(stage log, events, source hand-overs, landmarks, summary), ``snapshots/*.png`` (camera frames
with the tracked outline); the tree's ``flight_record.jsonl`` and the ``telemetry.tlog`` are
written by the run itself.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from labdrone.autopilot import fronto_parallel_camera_to_object
from labdrone.drone.types import CameraId, ControlState
from labdrone.geometry import invert_transform, pose_to_transform, rotation_angle

from .mission import MissionContext, MissionLog

__all__ = ["CENTRED_M", "CENTRED_DEG", "LANDING_M", "CENTRED_FRACTION", "MissionSummary", "summarise", "settle",
           "view_errors", "verdict", "write_record", "format_summary"]

# "held centred" (the mission's acceptance criterion) = the true camera within 5 cm *in 3-D* of the
# stand-off view (square on to the panel, the stand-off distance in front of its centre: the
# lateral offset off the optical axis and the depth error together) and its orientation within
# 5 deg of that view's. Stricter than the thesis' wording, which a lateral-only reading would satisfy
# with the drone 20 cm too far back.
CENTRED_M = 0.05
CENTRED_DEG = 5.0
# the thesis' success criteria for one flight (`verdict`): landed within 10 cm of the pad centre,
# held centred for at least 90 % of the inspection
LANDING_M = 0.10
CENTRED_FRACTION = 0.90


@dataclass(frozen=True)
class MissionSummary:
    """What the mission did (times in s of clock time since the run started, distances in m).

    ``centred_fraction`` and the ``*_error_*`` figures of the inspection, ``landed`` and
    ``landing_error_m`` are ground-truth figures (see `view_errors`): NaN/None when the drone is not
    simulated. Centre error = lateral (in the panel plane), stand-off error = depth (along the
    panel normal), 3-D error = both (the one "held centred" reads).
    """

    outcome: str
    reason: str
    failsafe: str
    duration_s: float
    stages: list[tuple[str, float]] = field(default_factory=list)
    inspection_s: float = 0.0
    centred_fraction: float = math.nan
    centred_s: float = math.nan
    median_centre_error_m: float = math.nan
    median_centre_error_deg: float = math.nan
    median_standoff_error_m: float = math.nan
    max_standoff_error_m: float = math.nan
    median_error_3d_m: float = math.nan
    max_error_3d_m: float = math.nan
    tracking_losses: int = 0
    source_switches: int = 0
    landed: bool | None = None
    landing_error_m: float = math.nan
    battery_end: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def settle(drone: Any, t: float, *, limit_s: float = 20.0) -> float:
    """Step a simulated drone on after the run (it lands by itself once commanded to) until it is
    down, at most ``limit_s`` s; returns the time reached. For the record only: no commands."""
    truth = getattr(drone, "truth", None)
    if truth is None or not hasattr(drone, "step_to") or len(truth) == 0:
        return t
    t = max(t, float(getattr(drone, "t", t)))  # the runner's shutdown may have stepped it on already
    end = t + limit_s
    while t < end and truth.control_states[-1] not in (ControlState.LANDED, ControlState.DEFAULT):
        t += 0.1
        drone.step_to(t)
    return t


def _inspection_intervals(log: MissionLog) -> list[tuple[float, float, str, float]]:
    """(start, end, instrument, stand-off) of the first inspection and of its resumptions after a
    pre-emption (a teacher call halts it: ``inspect_end`` INVALID, then ``inspect_resume``)."""
    out = []
    for k, start in enumerate(e for e in log.events if e[1] == "inspect_start"):
        if k > 0 and not any(e[1] == "inspect_resume" and e[0] == start[0] for e in log.events):
            break  # another inspection, not this one resumed
        end = next((e for e in log.events if e[1] == "inspect_end" and e[0] >= start[0]), None)
        t_end = end[0] if end is not None else (log.rows[-1][0] if log.rows else start[0])
        out.append((start[0], t_end, start[2]["instrument"], float(start[2]["standoff"])))
        if end is None or end[2].get("status") != "INVALID":
            break
    return out


def view_errors(context: MissionContext, truth: Any, t_from: float, t_to: float, *, instrument: str | None = None,
                standoff: float | None = None, every_s: float = 0.03) -> np.ndarray:
    """(K, 4) array of (t s, lateral error m, angle error deg, 3-D error m): the true front camera
    against the stand-off view of the true (possibly moving) instrument, every ``every_s`` of
    truth in [t_from, t_to].

    The stand-off view is the camera square on to the panel, ``standoff`` m in front of its
    centre (`fronto_parallel_camera_to_object`); lateral = the offset in the panel plane (off the
    optical axis), 3-D = the whole position error (lateral and stand-off depth), angle = the
    rotation between the true and the desired camera orientation. ``instrument`` defaults to the
    one the mission is at (``context.instrument``), ``standoff`` to the lab's
    ``mission.instrument_standoff_m``.
    """
    inst = context.lab.instrument(instrument if instrument is not None else context.instrument)
    desired = fronto_parallel_camera_to_object(
        float(standoff) if standoff is not None else float(context.lab.mission.instrument_standoff_m))
    c2b = context.camera_to_body[CameraId.FRONT]
    times = np.asarray(truth.t, dtype=float)
    states = truth.states
    sel = np.nonzero((times >= t_from) & (times <= t_to))[0]
    if len(sel) > 1:  # thin the samples to ``every_s`` (the simulator's truth is every 5 ms)
        period = float(np.median(np.diff(times[sel])))
        stride = max(1, int(round(every_s / period))) if period > 0 else 1
        sel = sel[::stride]
    out = np.empty((len(sel), 4))
    for k, i in enumerate(sel):
        s = states[i]
        c2w = pose_to_transform(s[0:3], s[6], s[7], s[8]) @ c2b
        c2o = invert_transform(inst.plane_to_world(float(times[i]))) @ c2w
        err = c2o[:3, 3] - desired[:3, 3]
        out[k] = (times[i], math.hypot(err[0], err[1]),
                  math.degrees(rotation_angle(desired[:3, :3].T @ c2o[:3, :3])), float(np.linalg.norm(err)))
    return out


def summarise(context: MissionContext, *, outcome: str, reason: str, t_end: float, truth: Any = None) -> MissionSummary:
    """The summary of a finished run (see the module docstring). ``truth``: a ground truth on the
    run's clock other than the drone's own (the AR.Drone emulator's, `ardrone2.truth_channel`)."""
    log = context.log
    t_start = context.stage_log[0][0]
    stages = []
    for (t, name), nxt in zip(context.stage_log, context.stage_log[1:] + [(t_end, "")]):
        if name != "IDLE":
            stages.append((name, float(nxt[0] - t)))
    latest = context.navdata.latest
    if outcome != "completed":
        why = [w for w in (f"failsafe {context.failsafe}" if context.failsafe else "", context.last_failure) if w]
        reason = "; ".join([reason] + why)
    fields: dict[str, Any] = dict(
        outcome=outcome, reason=reason, failsafe=context.failsafe, duration_s=float(t_end - t_start), stages=stages,
        tracking_losses=context.track_losses, source_switches=len(context.switch.events),
        battery_end=math.nan if latest is None else float(latest.battery))
    intervals = _inspection_intervals(log)
    if intervals:
        fields["inspection_s"] = float(sum(i[1] - i[0] for i in intervals))
    truth = truth if truth is not None else getattr(context.drone, "truth", None)
    if truth is not None and len(truth) > 0:
        parts = [view_errors(context, truth, t0, t1, instrument=name, standoff=standoff)
                 for t0, t1, name, standoff in intervals]
        err = np.concatenate(parts) if parts else np.empty((0, 4))
        if len(err):
            dt = max(float(np.median(np.diff(p[:, 0]))) if len(p) > 1 else 0.0 for p in parts)
            lateral, ang, e3d = err[:, 1], err[:, 2], err[:, 3]
            depth = np.sqrt(np.maximum(e3d ** 2 - lateral ** 2, 0.0))
            ok = (e3d <= CENTRED_M) & (ang <= CENTRED_DEG)
            fields.update(centred_fraction=float(ok.mean()), centred_s=float(ok.sum() * dt),
                          median_centre_error_m=float(np.median(lateral)),
                          median_centre_error_deg=float(np.median(ang)),
                          median_standoff_error_m=float(np.median(depth)),
                          max_standoff_error_m=float(np.max(depth)),
                          median_error_3d_m=float(np.median(e3d)), max_error_3d_m=float(np.max(e3d)))
        final = truth.states[-1]
        pad = np.asarray(context.lab.pad.center_m, dtype=float)
        fields["landed"] = truth.control_states[-1] == ControlState.LANDED
        fields["landing_error_m"] = float(math.hypot(final[0] - pad[0], final[1] - pad[1]))
    return MissionSummary(**fields)


def verdict(summary: MissionSummary) -> tuple[bool, str]:
    """(success, why not) of one flight by the thesis' criteria: the tree completed, the drone
    landed within `LANDING_M` of the pad centre, and it held the instrument centred (`CENTRED_M`
    in 3-D, `CENTRED_DEG`) for at least `CENTRED_FRACTION` of the inspection. ``why not`` is ""
    on success, else every criterion missed ("; "-joined). A summary without ground truth fails
    (nothing shows the criteria were met)."""
    why = []
    if summary.outcome != "completed":
        why.append(f"tree {summary.outcome}: {summary.reason}")
    if summary.landed is None:
        why.append("no ground truth")
    else:
        if not summary.landed:
            why.append("not landed")
        if not summary.landing_error_m <= LANDING_M:  # NaN fails too
            why.append(f"landed {100 * summary.landing_error_m:.1f} cm from the pad centre "
                       f"(> {100 * LANDING_M:.0f} cm)")
        if not summary.centred_fraction >= CENTRED_FRACTION:
            held = ("no inspection" if math.isnan(summary.centred_fraction)
                    else f"held centred {100 * summary.centred_fraction:.0f} % of the inspection")
            why.append(f"{held} (< {100 * CENTRED_FRACTION:.0f} %)")
    return not why, "; ".join(why)


def format_summary(s: MissionSummary) -> str:
    """The summary as the lines the terminal shows."""
    lines = [f"mission {s.outcome}: {s.reason}",
             f"  duration {s.duration_s:.1f} s; stages: " + ", ".join(f"{n} {d:.1f} s" for n, d in s.stages)]
    if s.inspection_s:
        centred = ("" if math.isnan(s.centred_fraction) else
                   f", held centred {s.centred_s:.1f} s ({100 * s.centred_fraction:.0f} %; median error "
                   f"{100 * s.median_centre_error_m:.1f} cm lateral / {s.median_centre_error_deg:.1f} deg; "
                   f"stand-off error median {100 * s.median_standoff_error_m:.1f} cm, max "
                   f"{100 * s.max_standoff_error_m:.1f} cm; 3-D median {100 * s.median_error_3d_m:.1f} cm)")
        lines.append(f"  inspection {s.inspection_s:.1f} s{centred}")
    lines.append(f"  tracking losses {s.tracking_losses}, source hand-overs {s.source_switches}, "
                 f"battery at the end {100 * s.battery_end:.0f} %")
    if s.landed is not None:
        landed = "landed" if s.landed else "NOT landed"
        lines.append(f"  {landed}, {100 * s.landing_error_m:.1f} cm from the pad centre")
    return "\n".join(lines)


def _draw_outline(image: np.ndarray, corners: np.ndarray | None) -> np.ndarray:
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if corners is not None:
        pts = np.round(np.asarray(corners, dtype=float)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], True, (0, 255, 0), 2, cv2.LINE_AA)
    return out


def write_record(directory: str | Path, context: MissionContext, summary: MissionSummary, *,
                 truth: Any = None) -> Path:
    """Write the mission's part of the flight record into ``directory`` (see the module docstring;
    ``truth`` as in `summarise`)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    log = context.log
    cols = MissionLog.COLUMNS
    rows = log.rows
    numeric = {c: np.array([r[i] for r in rows], dtype=float) for i, c in enumerate(cols)
               if c not in ("source", "switch", "stage", "track", "track_method")}
    text = {c: np.array([r[i] for r in rows], dtype=str) for i, c in enumerate(cols)
            if c in ("source", "switch", "stage", "track", "track_method")}
    np.savez_compressed(d / "mission.npz", **numeric, **text)
    with open(d / "mission.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows)
    truth = truth if truth is not None else getattr(context.drone, "truth", None)
    if truth is not None and len(truth) > 0:
        np.savez_compressed(d / "truth.npz", **truth.as_arrays())
    est = context.estimator
    meta = {
        "summary": summary.as_dict(),
        "instrument": context.options.instrument,
        "stage_log": context.stage_log,
        "events": [{"t": t, "event": k, **v} for t, k, v in log.events],
        "source_switches": [asdict(e) for e in context.switch.events],
        "landmarks": {k: np.asarray(v).tolist() for k, v in context.landmarks.items()},
        "corrections_accepted": dict(est.accepted),
        "corrections_gated": dict(est.gated),
        "map_scale": float(est.map_scale.scale) if math.isfinite(est.map_scale.scale) else None,
    }
    (d / "mission.json").write_text(json.dumps(meta, indent=1, default=float) + "\n", encoding="utf-8")
    snaps = d / "snapshots"
    snaps.mkdir(exist_ok=True)
    for t, target, image, corners in log.snapshots:
        cv2.imwrite(str(snaps / f"{t:07.2f}_{target}.png"), _draw_outline(image, corners))
    from .teacher_record import write_teacher_record

    write_teacher_record(d, context, truth)  # the teacher call's rows and figures (teacher.*)
    return d
