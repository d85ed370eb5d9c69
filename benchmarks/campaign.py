"""Campaign: the inspection mission flown on N simulator seeds (issue 7's acceptance figure).

Success per seed: the tree completed, the drone landed within 10 cm of the pad centre, and the
instrument was held centred (within 5 cm and 5 deg of the stand-off view, from ground truth) for
at least 90 % of the inspection time. Prints the per-seed figures and the success count;
``--json`` prints one JSON object (figure -> value). Seeds fly in parallel processes (``--jobs``).

    python benchmarks/campaign.py [--seeds 20] [--first 0] [--only 5,17] [--inspect-s 20] [--jobs 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

TREE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "trees", "inspect_instrument.xml")
LANDING_M = 0.10
CENTRED_FRACTION = 0.90


def fly(seed: int, inspect_s: float) -> dict:
    import cv2

    cv2.setNumThreads(1)
    from labdrone.executive.mission_run import fly_mission
    from labdrone.executive.mission_session import MissionSetup

    t0 = time.perf_counter()
    run = fly_mission(TREE, seed=seed, setup=MissionSetup(inspect_s=inspect_s))
    wall = time.perf_counter() - t0
    s = run.summary
    ok = (run.result.ok and bool(s.landed) and s.landing_error_m <= LANDING_M
          and s.centred_fraction >= CENTRED_FRACTION)
    return {"seed": seed, "success": ok, "reason": s.reason, "duration_s": s.duration_s, "wall_s": wall,
            "centred_fraction": s.centred_fraction, "centre_error_m": s.median_centre_error_m,
            "landing_error_m": s.landing_error_m, "tracking_losses": s.tracking_losses}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(fly, seeds, [args.inspect_s] * len(seeds)))
    n_ok = sum(r["success"] for r in rows)
    fin = [r for r in rows if not math.isnan(r["landing_error_m"])]
    figures = {"seeds": len(rows), "successes": n_ok,
               "median_landing_error_m": sorted(r["landing_error_m"] for r in fin)[len(fin) // 2] if fin else math.nan,
               "median_centred_fraction": sorted(r["centred_fraction"] for r in rows)[len(rows) // 2],
               "median_sim_over_wall": sorted(r["duration_s"] / r["wall_s"] for r in rows)[len(rows) // 2]}
    if args.json:
        figures["per_seed"] = rows
        print(json.dumps(figures, default=float))
        return 0
    print(f"{'seed':>4} {'ok':>3} {'landing cm':>10} {'centred %':>9} {'centre cm':>9} {'losses':>6} {'sim s':>6} "
          f"{'wall s':>6}  reason")
    for r in rows:
        print(f"{r['seed']:4d} {'yes' if r['success'] else 'NO':>3} {100 * r['landing_error_m']:10.1f} "
              f"{100 * r['centred_fraction']:9.0f} {100 * r['centre_error_m']:9.1f} {r['tracking_losses']:6d} "
              f"{r['duration_s']:6.1f} {r['wall_s']:6.1f}  {r['reason']}")
    print(f"successes: {n_ok}/{len(rows)}; median landing error {100 * figures['median_landing_error_m']:.1f} cm, "
          f"median centred {100 * figures['median_centred_fraction']:.0f} %, "
          f"median {figures['median_sim_over_wall']:.1f}x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
