"""The per-seed tasks a campaign runs, and the campaign's figures over their rows.

Each task is a frozen dataclass (picklable: it travels to a worker process or a Ray node) whose
``__call__(seed) -> dict`` flies one simulated flight and returns its JSON-able row, ``success``
judged by its criteria:

- `MissionTask`: the mission tree; success by the thesis' criteria
  (`labdrone.executive.mission_record.verdict`: completed, landed within 10 cm of the pad centre,
  held centred — 5 cm in 3-D and 5 deg of the stand-off view — for >= 90 % of the inspection).
  The row has the summary's ground-truth figures and, with marker boards in the lab, the marker
  localiser's fixes and misses;
- `TeacherCallTask`: the mission with a teacher call asked during the inspection (or, ``follow``,
  the Fig. 4.21 variant: the teacher walks and turns during the hold), judged by the teacher
  call's criteria (`labdrone.executive.teacher_record.call_figures`);
- `ExperimentTask`: one of ``labdrone experiment``'s experiments (its ``run_seed``).

`campaign_figures(rows)` sums the rows up: the success count, the failing seeds and why, the
medians of the figures.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["TREES", "ExperimentTask", "MissionTask", "TeacherCallTask", "campaign_figures"]

TREES = Path(__file__).resolve().parents[2] / "trees"
"""The shipped trees and labs (``inspect_instrument.xml``, ``lab.toml``, ``lab_markers.toml``)."""

CALL_ONLY_TREE = Path(__file__).resolve().parents[3] / "tests" / "mission" / "data" / "teacher_call_only.xml"
"""The follow variant's tree (take off, answer the call, land): a test tree of the source checkout."""
TEACHER_OK_FRACTION = 0.90  # the hold in view >= 90 % of its time (issue 13's criterion)
TEACHER_RECOVERY_S = 5.0  # Fig. 4.21: the centred view back within 5 s of the teacher's move


def _single_threaded_cv() -> None:
    import cv2

    cv2.setNumThreads(1)  # one process per core: OpenCV's own threads only contend


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


@dataclass(frozen=True)
class MissionTask:
    """Fly ``tree`` on the lab ``lab`` (None: the shipped one) for one seed (see the module
    docstring); ``inspect_s`` overrides the lab's inspection time."""

    tree: str = str(TREES / "inspect_instrument.xml")
    lab: str | None = None
    inspect_s: float | None = None
    max_time: float = 400.0

    def __call__(self, seed: int) -> dict[str, Any]:
        _single_threaded_cv()
        from labdrone.executive.mission_record import verdict
        from labdrone.executive.mission_run import fly_mission
        from labdrone.executive.mission_session import MissionSetup

        t0 = time.perf_counter()
        run = fly_mission(self.tree, seed=seed, lab_path=self.lab, setup=MissionSetup(inspect_s=self.inspect_s),
                          max_time=self.max_time)
        wall = time.perf_counter() - t0
        s = run.summary
        ok, why = verdict(s)
        m = run.mission
        markers = getattr(m, "markers", None)
        return {
            "seed": seed, "success": ok, "why": why, "outcome": s.outcome, "reason": s.reason,
            "duration_s": s.duration_s, "wall_s": wall, "inspection_s": s.inspection_s,
            "centred_fraction": s.centred_fraction, "centred_s": s.centred_s,
            "median_centre_error_m": s.median_centre_error_m, "median_centre_error_deg": s.median_centre_error_deg,
            "median_standoff_error_m": s.median_standoff_error_m, "max_standoff_error_m": s.max_standoff_error_m,
            "median_error_3d_m": s.median_error_3d_m, "max_error_3d_m": s.max_error_3d_m,
            "landed": s.landed, "landing_error_m": s.landing_error_m,
            "tracking_losses": s.tracking_losses, "source_switches": s.source_switches,
            "marker_fixes": 0 if markers is None else markers.fixes,
            "marker_misses": 0 if markers is None else markers.misses,
            "world_accepted": m.estimator.accepted.get("world", 0), "world_gated": m.estimator.gated.get("world", 0),
        }


def _follow_lab(directory: str, t_move: float) -> str:
    """The shipped lab with the teacher walking 1 m sideways and turning 30 deg over 2 s from
    ``t_move`` (Fig. 4.21)."""
    from labdrone.lab import default_lab_path
    from labdrone.lab.overrides import lab_with_overrides

    path = [{"t_s": t_move, "center_m": [2.5, -2.75, 1.2], "facing_deg": 90.0},
            {"t_s": t_move + 2.0, "center_m": [3.5, -2.75, 1.2], "facing_deg": 120.0}]
    return str(lab_with_overrides(default_lab_path(), {"teacher.path": path}, directory))


@dataclass(frozen=True)
class TeacherCallTask:
    """The teacher call for one seed: asked ``ask_s`` s into the run (the inspection runs then)
    during the mission, or, ``follow``, the call-only tree with the teacher moving ``t_move`` s in."""

    ask_s: float = 28.0
    follow: bool = False
    t_move: float = 28.0

    def __call__(self, seed: int) -> dict[str, Any]:
        _single_threaded_cv()
        import numpy as np

        from labdrone.drone.types import CameraId
        from labdrone.executive.mission_record import LANDING_M
        from labdrone.executive.mission_run import fly_mission
        from labdrone.executive.teacher_record import call_figures, truth_view, view_ok

        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            if self.follow:
                run = fly_mission(str(CALL_ONLY_TREE), seed=seed, lab_path=_follow_lab(tmp, self.t_move),
                                  entries={"intervention_call_teacher": 0.0}, max_time=200)
            else:
                ask_s = self.ask_s

                def factory(session):
                    mission, done = session.services.mission, []

                    def hook(t: float) -> None:
                        if t >= ask_s and not done:
                            mission.blackboard.set("intervention_call_teacher", t)
                            done.append(t)
                    return hook
                run = fly_mission(str(TREES / "inspect_instrument.xml"), seed=seed, before_tick=factory, max_time=300)
        s = run.summary
        figs = call_figures(run.mission, run.drone.truth)
        fig = figs[0] if figs else {}
        row: dict[str, Any] = {
            "seed": seed, "wall_s": time.perf_counter() - t0, "calls": len(figs), "held": bool(fig.get("held")),
            "hold_s": fig.get("hold_s", 0.0), "ok_fraction": fig.get("ok_fraction", math.nan),
            "distance_error_m": fig.get("median_distance_error_m", math.nan),
            "offset_m": fig.get("median_offset_m", math.nan), "p95_offset_m": fig.get("p95_offset_m", math.nan),
            "square_deg": fig.get("median_square_deg", math.nan), "min_distance_m": fig.get("min_distance_m", math.nan),
            "landing_error_m": s.landing_error_m, "completed": s.outcome == "completed", "reason": s.reason,
            "duration_s": s.duration_s}
        landed_ok = bool(s.landed) and s.landing_error_m <= LANDING_M
        if self.follow:
            lab = run.mission.lab
            ts = np.arange(self.t_move, self.t_move + 15.0, 0.05)
            ok = view_ok(truth_view(lab, run.mission.camera_to_body[CameraId.FRONT], run.drone.truth, ts),
                         lab.mission.teacher_standoff_m)
            n = round(1.0 / 0.05)  # the view held 1 s counts as back
            moved = self.t_move + 2.0
            back = next((ts[i] for i in range(len(ts) - n) if ts[i] >= moved and ok[i:i + n].all()), math.nan)
            row["recovery_s"] = float(back - moved)
            row["success"] = bool(row["held"] and row["recovery_s"] <= TEACHER_RECOVERY_S and row["completed"]
                                  and s.landing_error_m <= LANDING_M)
        else:
            ends = [d for _, k, d in run.mission.log.events if k == "inspect_end"]
            row["inspection_resumed"] = (len(ends) >= 2 and ends[0]["status"] == "INVALID"
                                         and ends[-1]["status"] == "SUCCESS")
            row["success"] = bool(row["held"] and row["ok_fraction"] >= TEACHER_OK_FRACTION
                                  and row["inspection_resumed"] and row["completed"] and landed_ok)
        return row


@dataclass(frozen=True)
class ExperimentTask:
    """One seed of the experiment ``name`` (``labdrone.executive.experiments.EXPERIMENTS``):
    ``run_seed(seed, out_dir, overrides)``, each seed writing under ``out_dir/seed_NNNN``."""

    name: str
    out_dir: str | None = None
    overrides: Mapping[str, str] = field(default_factory=dict)

    def __call__(self, seed: int) -> dict[str, Any]:
        _single_threaded_cv()
        from labdrone.executive.experiments import EXPERIMENTS

        out = None if self.out_dir is None else os.path.join(self.out_dir, f"seed_{seed:04d}")
        t0 = time.perf_counter()
        row = dict(EXPERIMENTS[self.name].run_seed(seed, out, dict(self.overrides)))
        row.setdefault("wall_s", time.perf_counter() - t0)
        return row


def _median(values: Sequence[Any]) -> float | None:
    v = sorted(float(x) for x in values
               if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x))
    if not v:
        return None
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def campaign_figures(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The campaign's figures: ``seeds``, ``successes``, ``failed`` (seed -> why: the row's
    ``why``, ``error`` or ``reason``), the median of every numeric figure the rows have
    (``median_<key>``; NaN-free), the worst landing error and centred fraction when present, and
    the median ratio of simulated to wall time."""
    out: dict[str, Any] = {"seeds": len(rows), "successes": sum(bool(r.get("success")) for r in rows)}
    out["failed"] = {str(r["seed"]): str(r.get("why") or r.get("error") or r.get("reason") or "")
                     for r in rows if not r.get("success")}
    keys = [k for k in dict.fromkeys(k for r in rows for k in r)
            if k != "seed" and any(isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool) for r in rows)]
    for k in keys:
        out[f"median_{k}"] = _median([r.get(k) for r in rows])
    landing = [r["landing_error_m"] for r in rows if _finite(r.get("landing_error_m")) is not None]
    if landing:
        out["max_landing_error_m"] = max(landing)
    centred = [r["centred_fraction"] for r in rows if _finite(r.get("centred_fraction")) is not None]
    if centred:
        out["min_centred_fraction"] = min(centred)
    out["median_sim_over_wall"] = _median([r["duration_s"] / r["wall_s"] for r in rows
                                           if r.get("duration_s") and r.get("wall_s")])
    return out
