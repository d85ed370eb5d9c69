"""``z-kick``: thesis §3.8.1, Figs. 3.23-3.26: an upward push with the homography lost, under two
altitude rules in the same flight.

The thesis' filter took an ultrasound change over a threshold between two readings as a floor step
and dropped it, so after a fast vertical push it believed the drone still at its old height and
the drone "was not able to go back" (Figs. 3.23, 3.26). LabDrone's `AltitudeObserver` asks the
accelerometer: a jump it explains is a kick, observed. The scenario (``trees/experiments/
z-kick.toml``: no map source, the ultrasound at 25 Hz, one 0.25 s push up during the inspection,
enough to lift the instrument out of the image) flies LabDrone's rule, and a shadow estimator
(`ShadowEstimator`) with the thesis' rule (`AltitudeObserver.thesis_rule`) is fed the same navdata,
commands and homography poses.

Figures: ``rise_m`` (true push height), ``lost_frames`` (the homography lost), per rule the
largest height-estimate error while the tracker has lost the instrument, from ``settle_s`` after
the push on (``*_max_z_error_m``), and the
error when the instrument is found again (``*_z_error_at_reacquire_m``: what the drone would have
flown on, at the moment the homography could correct it), floor steps and kicks counted;
``recentred_s`` (LabDrone, 3-D within ``recentred_m``), ``returned_m`` (true height back).
The thesis' rule "fails" when its height error at re-acquisition exceeds ``failed_m``; LabDrone's
"recovers" when its error stays under ``recovered_m`` and the view is re-centred in ``recovery_s``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from labdrone.estimation import AltitudeObserver
from labdrone.executive.mission_record import view_errors

from .scenario import (
    SCENARIO_DIR,
    fly,
    inspection,
    load_scenario,
    num,
    settled_after,
    track_episodes,
)
from .shadow import ShadowEstimator

__all__ = ["SCENARIO", "run_seed", "measure", "fly_with_shadow"]

SCENARIO = SCENARIO_DIR / "z-kick.toml"


def fly_with_shadow(scenario: Any, seed: int, out_dir: str | None) -> tuple[Any, ShadowEstimator]:
    """The flight (LabDrone's rule) and its shadow (the thesis' rule)."""
    shadow = ShadowEstimator(altitude=AltitudeObserver.thesis_rule())
    run = fly(scenario, seed, out_dir, before_tick=shadow.hook)
    if out_dir is not None:
        shadow.save(os.path.join(out_dir, "shadow.npz"), "thesis altitude rule (shadow)")
    return run, shadow


def kicks_duration(scenario: Any) -> float:
    """The scenario's push duration (s; 0 for an instant kick)."""
    kicks = scenario.lab_doc.get("sim", {}).get("kicks", [])
    return float(kicks[0].get("duration_s", 0.0)) if kicks else 0.0


def measure(run: Any, shadow: ShadowEstimator, scenario: Any) -> dict[str, Any]:
    """The z-kick table row (module docstring)."""
    get = scenario.get
    window, recovery_s = get("window_s", 8.0), get("recovery_s", 8.0)
    failed_m, recovered_m = get("failed_m", 0.2), get("recovered_m", 0.08)
    truth = run.drone.truth
    start, end = inspection(run)
    kicks = truth.events_of("kick")
    why = []
    if not run.result.ok:
        why.append(f"tree failed: {run.summary.reason}")
    if len(kicks) != 1:
        return dict(success=False, why=f"{len(kicks)} pushes happened, 1 planned")
    t_k = kicks[0].t
    before = float(truth.at(t_k - 0.5).position[2])
    rise = max(float(truth.at(t_k + 0.05 * k).position[2]) for k in range(40)) - before
    episodes = [e for e in track_episodes(run, t_k - 0.1, t_k + window) if e[0] <= t_k + 1.0]
    worst = max(episodes, key=lambda e: e[2], default=None)
    lost_frames = 0 if worst is None else worst[2]
    t_back = math.inf if worst is None else worst[1]
    t_eval = t_back if math.isfinite(t_back) else t_k + window

    # the height error while the homography is lost, once the push is over (during the push the
    # estimate lags the 25 Hz ultrasound by a reading or two: 0.2-0.4 m at 4-8 m/s, for both rules)
    t_lost = t_k if worst is None else worst[0]
    t_after = max(t_lost, t_k + kicks_duration(scenario) + get("settle_s", 0.3))

    def z_errors(t: np.ndarray, z: np.ndarray) -> tuple[float, float]:
        sel = (t >= t_after) & (t <= t_eval)
        errs = np.array([abs(z[i] - truth.at(float(t[i])).position[2]) for i in np.nonzero(sel)[0]])
        k = int(np.searchsorted(t, t_eval))
        at = abs(z[min(k, len(z) - 1)] - truth.at(float(t[min(k, len(t) - 1)])).position[2])
        return (float(errs.max()) if errs.size else math.nan), float(at)

    rows = np.array([(r[0], r[3]) for r in run.mission.log.rows])
    ours_max, ours_at = z_errors(rows[:, 0], rows[:, 1])
    sh = shadow.table()
    thesis_max, thesis_at = z_errors(sh[:, 0], sh[:, 3])
    err = view_errors(run.mission, truth, t_k, min(end, t_k + window + 2.0))
    recentred = settled_after(err, t_back if math.isfinite(t_back) else t_k, metres=get("recentred_m", 0.05),
                              degrees=get("recentred_deg", 5.0), hold_s=get("hold_s", 1.0))
    returned = abs(float(truth.at(t_k + window).position[2]) - before)
    own, theirs = run.mission.estimator, shadow.estimator
    thesis_failed = thesis_at > failed_m
    ours_recovered = ours_max < recovered_m and recentred - t_k <= recovery_s
    if not start < t_k < end - window:
        why.append(f"push at {t_k:.1f} s not inside the inspection ({start:.1f}-{end:.1f} s)")
    if lost_frames < int(get("lost_frames_min", 10.0)):
        why.append(f"the homography was lost for only {lost_frames} frames")
    if not thesis_failed:
        why.append(f"the thesis' rule did not fail: height error {thesis_at:.2f} m at re-acquisition "
                   f"(<= {failed_m:g} m)")
    if not ours_recovered:
        why.append(f"LabDrone's rule did not recover: height error up to {ours_max:.2f} m, re-centred "
                   f"{recentred - t_k:.1f} s after the push")
    return dict(
        success=not why, why="; ".join(why), t_s=num(t_k, 2), push=kicks[0].detail, rise_m=num(rise),
        lost_frames=int(lost_frames), reacquired_s=num(t_back - t_k, 2),
        labdrone_max_z_error_m=num(ours_max), labdrone_z_error_at_reacquire_m=num(ours_at),
        labdrone_kicks=int(own.kicks), labdrone_floor_steps=int(own.floor_steps),
        thesis_max_z_error_m=num(thesis_max), thesis_z_error_at_reacquire_m=num(thesis_at),
        thesis_kicks=int(theirs.kicks), thesis_floor_steps=int(theirs.floor_steps),
        thesis_rule_failed=bool(thesis_failed), labdrone_recovered=bool(ours_recovered),
        recentred_s=num(recentred - t_k, 2), returned_m=num(returned))


def run_seed(seed: int, out_dir: str | None = None, overrides: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Fly the z-kick scenario with ``seed``, both rules, and measure it (a JSON-able row)."""
    scenario = load_scenario(SCENARIO, overrides)
    run, shadow = fly_with_shadow(scenario, seed, out_dir)
    return {"seed": seed, **measure(run, shadow, scenario)}
