"""Campaign on a given lab: the inspection mission flown on N simulator seeds, e.g. with marker boards
as the only world source (``trees/lab_markers.toml``, the default here).

The success criteria are campaign.py's (the thesis' acceptance figure, imported from there): the
tree completed, the drone landed within 10 cm of the pad centre, and the instrument was held
centred (within 5 cm and 5 deg, from ground truth) for at least 90 % of the inspection time.
Besides campaign.py's figures it prints, per seed, the marker localiser's fixes and misses.

    python benchmarks/campaign_markers.py [--lab trees/lab_markers.toml] [--seeds 20] [--first 0]
                                          [--only 5,17] [--inspect-s 20] [--jobs 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from campaign import CENTRED_FRACTION, LANDING_M, TREE

MARKER_LAB = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "labdrone", "trees", "lab_markers.toml")


def fly(seed: int, inspect_s: float, lab: str) -> dict:
    import cv2

    cv2.setNumThreads(1)
    from labdrone.executive.mission_run import fly_mission
    from labdrone.executive.mission_session import MissionSetup

    t0 = time.perf_counter()
    run = fly_mission(TREE, seed=seed, lab_path=lab, setup=MissionSetup(inspect_s=inspect_s))
    wall = time.perf_counter() - t0
    s = run.summary
    m = run.mission
    ok = (run.result.ok and bool(s.landed) and s.landing_error_m <= LANDING_M
          and s.centred_fraction >= CENTRED_FRACTION)
    markers = getattr(m, "markers", None)
    return {"seed": seed, "success": ok, "reason": s.reason, "duration_s": s.duration_s, "wall_s": wall,
            "centred_fraction": s.centred_fraction, "centre_error_m": s.median_centre_error_m,
            "landing_error_m": s.landing_error_m, "tracking_losses": s.tracking_losses,
            "marker_fixes": 0 if markers is None else markers.fixes,
            "marker_misses": 0 if markers is None else markers.misses,
            "world_accepted": m.estimator.accepted.get("world", 0), "world_gated": m.estimator.gated.get("world", 0)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lab", default=MARKER_LAB, help="lab description (default: trees/lab_markers.toml)")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--only", default="", help="comma-separated seeds to fly instead of --first/--seeds")
    ap.add_argument("--inspect-s", type=float, default=20.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        seeds = ([int(v) for v in args.only.split(",")] if args.only
                 else list(range(args.first, args.first + args.seeds)))
    except ValueError:
        ap.error(f"--only: expected comma-separated integer seeds, got {args.only!r}")
    if not os.path.isfile(args.lab):
        ap.error(f"--lab: no such lab description: {args.lab}")
    lab = os.path.abspath(args.lab)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(fly, seeds, [args.inspect_s] * len(seeds), [lab] * len(seeds)))
    n_ok = sum(r["success"] for r in rows)
    fin = [r for r in rows if not math.isnan(r["landing_error_m"])]
    figures = {"lab": lab, "seeds": len(rows), "successes": n_ok,
               "median_landing_error_m": sorted(r["landing_error_m"] for r in fin)[len(fin) // 2] if fin else math.nan,
               "max_landing_error_m": max((r["landing_error_m"] for r in fin), default=math.nan),
               "median_centred_fraction": sorted(r["centred_fraction"] for r in rows)[len(rows) // 2],
               "min_centred_fraction": min(r["centred_fraction"] for r in rows),
               "median_sim_over_wall": sorted(r["duration_s"] / r["wall_s"] for r in rows)[len(rows) // 2]}
    if args.json:
        figures["per_seed"] = rows
        print(json.dumps(figures, default=float))
        return 0
    print(f"lab {lab}")
    print(f"{'seed':>4} {'ok':>3} {'landing cm':>10} {'centred %':>9} {'centre cm':>9} {'losses':>6} {'fixes':>6} "
          f"{'misses':>6} {'gated':>5} {'sim s':>6} {'wall s':>6}  reason")
    for r in rows:
        print(f"{r['seed']:4d} {'yes' if r['success'] else 'NO':>3} {100 * r['landing_error_m']:10.1f} "
              f"{100 * r['centred_fraction']:9.0f} {100 * r['centre_error_m']:9.1f} {r['tracking_losses']:6d} "
              f"{r['marker_fixes']:6d} {r['marker_misses']:6d} {r['world_gated']:5d} {r['duration_s']:6.1f} "
              f"{r['wall_s']:6.1f}  {r['reason']}")
    print(f"successes: {n_ok}/{len(rows)}; median landing error {100 * figures['median_landing_error_m']:.1f} cm "
          f"(max {100 * figures['max_landing_error_m']:.1f}), median centred "
          f"{100 * figures['median_centred_fraction']:.0f} % (min {100 * figures['min_centred_fraction']:.0f}), "
          f"median {figures['median_sim_over_wall']:.1f}x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
