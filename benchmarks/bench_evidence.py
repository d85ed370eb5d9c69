"""Dempster–Shafer combination cost: `labdrone.estimation.evidence` against pyds, same inputs, same run.

Usage: ``python benchmarks/bench_evidence.py [--json] [--pairs N] [--batches B]``

Inputs: ``N`` pairs of random mass functions on a 5-hypothesis frame, each with all 31 non-empty
focal sets (seeded). Figures (medians over ``B`` interleaved batches, each combining every pair
once; CPU time of this process, ``time.process_time``, as the machine is shared):

- ``dempster_us``, ``yager_us``: one `dempster` / `yager` combination of two such mass functions;
- ``pyds_dempster_us``: py-dempster-shafer 0.7 (``import pyds``) ``combine_conjunctive`` (its
  Dempster rule, normalised) on the same pairs;
- ``pyds_over_ours``: ``pyds_dempster_us / dempster_us``;
- ``fuse11_yager_us``: `combine` of 11 sources at once with Yager's rule (the affect estimator's
  fusion per update: 11 evidences, most of them simple support functions).

Before timing, every pair's result is checked against pyds (largest mass difference printed as
``max_abs_diff_vs_pyds``). Single-threaded: BLAS is limited to one thread before numpy loads.
pyds is a benchmark-only comparison (``pip install py-dempster-shafer``), not a dependency; without
it the pyds figures are null.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import statistics
import time

import numpy as np

from labdrone.estimation.evidence import Frame, MassFunction, combine, dempster, yager

try:
    import pyds
except ImportError:  # pragma: no cover - optional comparison
    pyds = None

NAMES = ("h1", "h2", "h3", "h4", "h5")


def random_pairs(n_pairs: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Dense mass vectors (32,) with every non-empty set focal (masses drawn uniform, normalised)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_pairs):
        pair = []
        for _ in range(2):
            m = rng.uniform(0.05, 1.0, 32)
            m[0] = 0.0
            pair.append(m / m.sum())
        out.append((pair[0], pair[1]))
    return out


def to_pyds(m: np.ndarray) -> pyds.MassFunction:
    return pyds.MassFunction({frozenset(NAMES[i] for i in range(5) if k >> i & 1): float(m[k])
                              for k in range(1, 32)})


def check_against_pyds(frame: Frame, ours: list, theirs: list) -> float:
    worst = 0.0
    for (a, b), (pa, pb) in zip(ours, theirs):
        m = dempster(a, b).masses
        p = pa.combine_conjunctive(pb)
        for k in range(1, 32):
            worst = max(worst, abs(m[k] - p[frozenset(frame.names_of(k))]))
    if worst > 1e-12:
        raise RuntimeError(f"dempster disagrees with pyds by {worst:.3g} (expected <= 1e-12)")
    return worst


def per_call_us(fn, pairs: list, reps: int) -> float:
    t0 = time.process_time()
    for _ in range(reps):
        for a, b in pairs:
            fn(a, b)
    return (time.process_time() - t0) / (reps * len(pairs)) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--pairs", type=int, default=50, help="random input pairs")
    parser.add_argument("--batches", type=int, default=31, help="interleaved timing batches")
    args = parser.parse_args()

    frame = Frame(NAMES)
    vectors = random_pairs(args.pairs, seed=12)
    ours = [(MassFunction.from_array(frame, a), MassFunction.from_array(frame, b)) for a, b in vectors]
    theirs = [(to_pyds(a), to_pyds(b)) for a, b in vectors] if pyds is not None else []
    worst = check_against_pyds(frame, ours, theirs) if theirs else None

    rng = np.random.default_rng(13)
    sources = []
    for i in range(11):  # the estimator's mix: a few dense sources, the rest simple support
        if i < 3:
            m = rng.uniform(0.05, 1.0, 32)
            m[0] = 0.0
            sources.append(MassFunction.from_array(frame, m / m.sum()))
        else:
            sources.append(MassFunction.simple(frame, int(rng.integers(1, 31)), float(rng.uniform(0, 0.9))))

    for a, b in ours[:5]:  # warm the frame's tables and the BLAS path
        dempster(a, b)
        yager(a, b)
    d_us, y_us, p_us, f_us = [], [], [], []
    for _ in range(args.batches):
        d_us.append(per_call_us(dempster, ours, 40))
        y_us.append(per_call_us(yager, ours, 40))
        if theirs:
            p_us.append(per_call_us(lambda a, b: a.combine_conjunctive(b), theirs, 1))
        t0 = time.process_time()
        for _ in range(200):
            combine(sources, rule="yager")
        f_us.append((time.process_time() - t0) / 200 * 1e6)

    d, y, f = statistics.median(d_us), statistics.median(y_us), statistics.median(f_us)
    p = statistics.median(p_us) if p_us else None
    figures = {
        "dempster_us": round(d, 3),
        "yager_us": round(y, 3),
        "pyds_dempster_us": round(p, 1) if p is not None else None,
        "pyds_over_ours": round(p / d, 1) if p is not None else None,
        "fuse11_yager_us": round(f, 2),
        "dempster_us_min": round(min(d_us), 3),
        "max_abs_diff_vs_pyds": worst,
        "pairs": args.pairs,
        "batches": args.batches,
    }
    if args.json:
        print(json.dumps(figures))
        return
    print(f"one combination, 5 hypotheses, all 31 focal sets each ({args.pairs} random pairs, "
          f"median of {args.batches} batches, CPU time):")
    print(f"  dempster (ours)                  {d:8.2f} us   (fastest batch {min(d_us):.2f} us)")
    print(f"  yager (ours)                     {y:8.2f} us")
    if p is not None:
        print(f"  pyds combine_conjunctive         {p:8.1f} us   -> ours {p / d:.0f}x faster")
        print(f"  largest mass difference vs pyds  {worst:.2e}")
    else:
        print("  pyds not installed (pip install py-dempster-shafer): no comparison")
    print(f"fusion of 11 sources at once, Yager: {f:8.2f} us")


if __name__ == "__main__":
    main()
