"""Teacher-call campaign: a call asked during the inspection, on N simulator seeds (issue 13).

Each seed flies ``trees/inspect_instrument.xml`` with the policy's call request written at
``--ask-s`` (the inspection is running then), and is judged from ground truth:

- the hold: the front camera within 10 cm of ``teacher_standoff_m`` from the teacher's face, the
  face within 5 cm of the optical axis, square within 10 deg, for >= 90 % of the held time
  (`labdrone.executive.teacher_record`), the full ``teacher_call_s`` held;
- the mission then: the inspection resumed with its centred time and completed, the drone landed
  within 10 cm of the pad centre.

Prints per seed the hold's share in view, its median stand-off / centring / square errors, the
closest approach to the face, the landing error, and the success count; ``--follow`` flies the
Fig. 4.21 variant instead (the teacher walks 1 m sideways and turns 30 deg 6 s into the hold)
and prints the time the centred view took to come back. ``--json`` prints one JSON object.

    python benchmarks/bench_teacher_call.py [--seeds 10] [--first 0] [--only 3,7] [--ask-s 28] [--follow] [--jobs 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAIN_TREE = str(ROOT / "labdrone" / "trees" / "inspect_instrument.xml")
CALL_ONLY = str(ROOT / "tests" / "mission" / "data" / "teacher_call_only.xml")
OK_FRACTION = 0.90
LANDING_M = 0.10
RECOVERY_S = 5.0


def _follow_lab(directory: str, t_move: float) -> str:
    from labdrone.lab import default_lab_path

    src = default_lab_path()
    text = src.read_text(encoding="utf-8").replace('"assets/', f'"{src.parent / "assets"}/')
    path_toml = (f"\n[[teacher.path]]\nt_s = {t_move}\ncenter_m = [2.5, -2.75, 1.2]\nfacing_deg = 90.0\n"
                 f"[[teacher.path]]\nt_s = {t_move + 2.0}\ncenter_m = [3.5, -2.75, 1.2]\nfacing_deg = 120.0\n")
    text = text.replace("present = true\n", "present = true\n" + path_toml, 1)
    path = os.path.join(directory, "lab.toml")
    Path(path).write_text(text, encoding="utf-8")
    return path


def fly(seed: int, ask_s: float, follow: bool) -> dict:
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from labdrone.drone.types import CameraId
    from labdrone.executive.mission_run import fly_mission
    from labdrone.executive.teacher_record import call_figures, truth_view, view_ok

    t0 = time.perf_counter()
    row: dict = {"seed": seed}
    with tempfile.TemporaryDirectory() as tmp:
        if follow:
            t_move = 28.0
            run = fly_mission(CALL_ONLY, seed=seed, lab_path=_follow_lab(tmp, t_move),
                              entries={"intervention_call_teacher": 0.0}, max_time=200)
        else:
            def factory(session):
                mission, done = session.services.mission, []

                def hook(t: float) -> None:
                    if t >= ask_s and not done:
                        mission.blackboard.set("intervention_call_teacher", t)
                        done.append(t)
                return hook
            run = fly_mission(MAIN_TREE, seed=seed, before_tick=factory, max_time=300)
    row["wall_s"] = time.perf_counter() - t0
    s = run.summary
    figs = call_figures(run.mission, run.drone.truth)
    fig = figs[0] if figs else {}
    row.update(calls=len(figs), held=bool(fig.get("held")), hold_s=fig.get("hold_s", 0.0),
               ok_fraction=fig.get("ok_fraction", math.nan),
               distance_error_m=fig.get("median_distance_error_m", math.nan),
               offset_m=fig.get("median_offset_m", math.nan), p95_offset_m=fig.get("p95_offset_m", math.nan),
               square_deg=fig.get("median_square_deg", math.nan), min_distance_m=fig.get("min_distance_m", math.nan),
               landing_error_m=s.landing_error_m, completed=bool(run.result.ok), reason=s.reason,
               duration_s=s.duration_s)
    ends = [d for _, k, d in run.mission.log.events if k == "inspect_end"]
    row["inspection_resumed"] = (not follow and len(ends) >= 2 and ends[0]["status"] == "INVALID"
                                 and ends[-1]["status"] == "SUCCESS")
    if follow:
        lab = run.mission.lab
        ts = np.arange(t_move, t_move + 15.0, 0.05)
        ok = view_ok(truth_view(lab, run.mission.camera_to_body[CameraId.FRONT], run.drone.truth, ts),
                     lab.mission.teacher_standoff_m)
        n = int(round(1.0 / 0.05))
        back = next((ts[i] for i in range(len(ts) - n) if ts[i] >= t_move + 2.0 and ok[i:i + n].all()), math.nan)
        row["recovery_s"] = back - (t_move + 2.0)
        row["success"] = bool(row["held"] and row["recovery_s"] <= RECOVERY_S and row["completed"]
                              and s.landing_error_m <= LANDING_M)
    else:
        row["success"] = bool(row["held"] and row["ok_fraction"] >= OK_FRACTION and row["inspection_resumed"]
                              and row["completed"] and s.landed and s.landing_error_m <= LANDING_M)
    return row


def _median(values: list[float]) -> float:
    v = sorted(x for x in values if not math.isnan(x))
    return v[len(v) // 2] if v else math.nan


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--only", default="", help="comma-separated seeds to fly instead of --first/--seeds")
    ap.add_argument("--ask-s", type=float, default=28.0, help="when the call is asked (s; the inspection runs)")
    ap.add_argument("--follow", action="store_true", help="Fig. 4.21: the teacher walks and turns during the hold")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        seeds = ([int(v) for v in args.only.split(",")] if args.only
                 else list(range(args.first, args.first + args.seeds)))
    except ValueError:
        ap.error(f"--only: expected comma-separated integer seeds, got {args.only!r}")
    n = len(seeds)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(fly, seeds, [args.ask_s] * n, [args.follow] * n))
    figures = {"seeds": n, "successes": sum(r["success"] for r in rows),
               "median_ok_fraction": _median([r["ok_fraction"] for r in rows]),
               "median_distance_error_m": _median([r["distance_error_m"] for r in rows]),
               "median_offset_m": _median([r["offset_m"] for r in rows]),
               "median_square_deg": _median([r["square_deg"] for r in rows]),
               "min_distance_m": min((r["min_distance_m"] for r in rows), default=math.nan),
               "median_landing_error_m": _median([r["landing_error_m"] for r in rows])}
    if args.follow:
        figures["median_recovery_s"] = _median([r["recovery_s"] for r in rows])
        figures["max_recovery_s"] = max((r["recovery_s"] for r in rows), default=math.nan)
    if args.json:
        figures["per_seed"] = rows
        print(json.dumps(figures, default=float))
        return 0
    extra = " recov s" if args.follow else ""
    print(f"{'seed':>4} {'ok':>3} {'in view %':>9} {'dist cm':>7} {'centre cm':>9} {'p95 cm':>6} {'square':>6} "
          f"{'closest':>7} {'landing cm':>10}{extra} {'wall s':>6}  reason")
    for r in rows:
        rec = f" {r['recovery_s']:7.1f}" if args.follow else ""
        print(f"{r['seed']:4d} {'yes' if r['success'] else 'NO':>3} {100 * r['ok_fraction']:9.0f} "
              f"{100 * r['distance_error_m']:7.1f} {100 * r['offset_m']:9.1f} {100 * r['p95_offset_m']:6.1f} "
              f"{r['square_deg']:6.1f} {r['min_distance_m']:7.2f} {100 * r['landing_error_m']:10.1f}{rec} "
              f"{r['wall_s']:6.0f}  {r['reason']}")
    line = (f"successes: {figures['successes']}/{n}; median in view {100 * figures['median_ok_fraction']:.0f} % of the "
            f"hold, stand-off error {100 * figures['median_distance_error_m']:.1f} cm, centring "
            f"{100 * figures['median_offset_m']:.1f} cm, square {figures['median_square_deg']:.1f} deg; closest "
            f"{figures['min_distance_m']:.2f} m; median landing {100 * figures['median_landing_error_m']:.1f} cm")
    if args.follow:
        line += f"; recovery median {figures['median_recovery_s']:.1f} s, max {figures['max_recovery_s']:.1f} s"
    print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
