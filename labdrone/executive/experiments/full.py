"""``full``: thesis §3.8.2, Figs. 3.28-3.29: the six-stage mission (``trees/inspect_instrument.xml``).

Take off and initialise the map (the scale manoeuvre), find and place the instrument, approach and
inspect it on its homography, go home on the world source, find the pad, land on it. The scenario
(``trees/experiments/full.toml``) is the shipped lab with the SLAM model's degradation near the
instrument switched on (as the thesis' PTAM, which lost tracking there: Fig. 3.28's red
stretches), the same lab as ``slam-vs-homography``.

Figures: the stages and their durations, the mission summary (held centred, errors, landing) and
the thesis' criteria (`labdrone.executive.mission_record.verdict`: the tree completed, landed
within 10 cm of the pad centre, held centred for >= 90 % of the inspection), plus the share of
the inspection during which the SLAM sensor tracked (0 when it is lost there, as in the thesis).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from labdrone.executive.mission_record import verdict

from .scenario import SCENARIO_DIR, fly, inspection, load_scenario, num

__all__ = ["SCENARIO", "run_seed", "measure"]

SCENARIO = SCENARIO_DIR / "full.toml"


def measure(run: Any, scenario: Any = None) -> dict[str, Any]:
    """The full-mission table row (module docstring)."""
    s = run.summary
    ok, why = verdict(s)
    start, end = inspection(run)
    truth = run.drone.truth
    sent = getattr(truth, "visual_poses_sent", None)
    tracked = [p.tracking for p, _ in sent if start <= p.t_capture <= end] if sent is not None else []
    return dict(
        success=bool(ok), why=why, outcome=s.outcome, duration_s=num(s.duration_s, 1),
        stages=[[name, num(d, 1)] for name, d in s.stages],
        inspection_s=num(s.inspection_s, 1), centred_fraction=num(s.centred_fraction),
        median_error_3d_m=num(s.median_error_3d_m), max_error_3d_m=num(s.max_error_3d_m),
        median_centre_error_m=num(s.median_centre_error_m), median_standoff_error_m=num(s.median_standoff_error_m),
        tracking_losses=int(s.tracking_losses), source_switches=int(s.source_switches),
        landed=s.landed, landing_error_m=num(s.landing_error_m),
        slam_tracking_during_inspection=num(np.mean(tracked) if tracked else float("nan"), 3))


def run_seed(seed: int, out_dir: str | None = None, overrides: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Fly the full six-stage mission with ``seed`` and judge it (a JSON-able row)."""
    scenario = load_scenario(SCENARIO, overrides)
    run = fly(scenario, seed, out_dir)
    return {"seed": seed, **measure(run, scenario)}
