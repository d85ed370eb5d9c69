"""Campaign benchmark: the mission (or the teacher call) flown on N simulator seeds.

A thin caller of `labdrone.executive.campaign` (what ``labdrone campaign`` runs), in three modes:

- ``mission`` (default): the inspection mission; success per seed by the thesis' criteria
  (`labdrone.executive.mission_record.verdict`): the tree completed, the drone landed within
  10 cm of the pad centre, the instrument held centred — within 5 cm in 3-D and 5 deg of the
  stand-off view, from ground truth — for at least 90 % of the inspection. ``--lab
  labdrone/trees/lab_markers.toml`` flies it with marker boards as the only world source (the
  rows then count the marker localiser's fixes and misses, ``--mode markers`` is that shortcut);
- ``teacher-call``: a call asked ``--ask-s`` s into the mission (the inspection runs then), judged
  by the hold (camera within 10 cm of the teacher stand-off, face centred within 5 cm, square
  within 10 deg, >= 90 % of the held time), the inspection resumed, the landing (issue 13);
- ``teacher-follow``: the Fig. 4.21 variant (the teacher walks 1 m sideways and turns 30 deg during
  the hold): the time the centred view takes to come back (<= 5 s).

Prints per seed the figures and the success count; ``--json`` prints one JSON object (figure ->
value, with ``per_seed``). Seeds fly in ``--jobs`` processes, or on Ray with ``--ray [ADDRESS]``.

    python benchmarks/campaign.py [--seeds 20] [--first 0] [--seed-list 5,17,400-419] [--inspect-s 20]
        [--lab TOML] [--mode mission|markers|teacher-call|teacher-follow] [--ask-s 28] [--jobs 2]
        [--ray [ADDRESS]] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from labdrone.executive.campaign import CampaignError, parse_seed_list, run_seeds
from labdrone.executive.campaign.command import format_table, json_ready
from labdrone.executive.campaign.tasks import (
    TREES,
    MissionTask,
    TeacherCallTask,
    campaign_figures,
)

MODES = ("mission", "markers", "teacher-call", "teacher-follow")


def _teacher_table(rows: list[dict], figures: dict, follow: bool) -> str:
    def pct(v):
        return "-" if v is None or not math.isfinite(v) else f"{100 * v:.0f}"

    def cm(v):
        return "-" if v is None or not math.isfinite(v) else f"{100 * v:.1f}"

    lines = [f"{'seed':>5} {'ok':>3} {'in view %':>9} {'dist cm':>7} {'centre cm':>9} {'square':>6} {'closest':>7} "
             f"{'landing cm':>10}{' recov s' if follow else ''} {'wall s':>6}  reason"]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['seed']:5d}  NO  {r['error']}")
            continue
        rec = f" {r['recovery_s']:8.1f}" if follow else ""
        lines.append(f"{r['seed']:5d} {'yes' if r['success'] else 'NO':>3} {pct(r['ok_fraction']):>9} "
                     f"{cm(r['distance_error_m']):>7} {cm(r['offset_m']):>9} {r['square_deg']:6.1f} "
                     f"{r['min_distance_m']:7.2f} {cm(r['landing_error_m']):>10}{rec} {r['wall_s']:6.0f}  "
                     f"{r['reason']}")
    line = (f"successes: {figures['successes']}/{figures['seeds']}; median in view "
            f"{pct(figures.get('median_ok_fraction'))} % of the hold, stand-off error "
            f"{cm(figures.get('median_distance_error_m'))} cm, centring {cm(figures.get('median_offset_m'))} cm; "
            f"closest {figures.get('min_distance_m', math.nan):.2f} m; median landing "
            f"{cm(figures.get('median_landing_error_m'))} cm")
    if follow:
        line += (f"; recovery median {figures.get('median_recovery_s') or math.nan:.1f} s, "
                 f"max {figures.get('max_recovery_s', math.nan):.1f} s")
    return "\n".join(lines + [line])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--seed-list", "--only", dest="seed_list", default="",
                    help="seeds to fly instead of --first/--seeds, e.g. 5,17,400-419")
    ap.add_argument("--mode", choices=MODES, default="mission")
    ap.add_argument("--lab", help="lab description for the mission (default: the shipped trees/lab.toml)")
    ap.add_argument("--inspect-s", type=float, default=20.0)
    ap.add_argument("--ask-s", type=float, default=28.0, help="teacher-call: when the call is asked (s)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        seeds = parse_seed_list(args.seed_list) if args.seed_list else list(range(args.first, args.first + args.seeds))
    except CampaignError as exc:
        ap.error(str(exc))
    lab = args.lab if args.lab is not None else (str(TREES / "lab_markers.toml") if args.mode == "markers" else None)
    if lab is not None and not os.path.isfile(lab):
        ap.error(f"--lab: no such lab description: {lab}")
    if args.mode in ("mission", "markers"):
        task = MissionTask(lab=None if lab is None else os.path.abspath(lab), inspect_s=args.inspect_s)
    else:
        task = TeacherCallTask(ask_s=args.ask_s, follow=args.mode == "teacher-follow")
    try:
        rows = run_seeds(task, seeds, jobs=args.jobs, ray_address=args.ray, progress=sys.stderr)
    except CampaignError as exc:
        ap.error(str(exc))
    figures = {"mode": args.mode, "lab": None if lab is None else os.path.abspath(lab), **campaign_figures(rows)}
    if args.mode.startswith("teacher"):
        figures["min_distance_m"] = min((r["min_distance_m"] for r in rows if "min_distance_m" in r), default=math.nan)
        if args.mode == "teacher-follow":
            figures["max_recovery_s"] = max((r["recovery_s"] for r in rows if "recovery_s" in r), default=math.nan)
    if args.json:
        print(json.dumps(json_ready({**figures, "per_seed": rows}), default=str))
        return 0
    if args.mode.startswith("teacher"):
        print(_teacher_table(rows, figures, args.mode == "teacher-follow"))
    else:
        print(f"lab {figures['lab'] or 'trees/lab.toml (shipped)'}")
        print(format_table(rows, figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
