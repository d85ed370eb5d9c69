"""The thesis' experiments as lab scenarios (``labdrone experiment NAME``).

Each experiment is a scenario file under ``labdrone/trees/experiments/`` (lab description keys
laid over the shipped lab, `labdrone.executive.experiments.scenario`) and a module that flies it
and measures what the thesis' figures show, by ground truth. `EXPERIMENTS` maps the CLI names to
`Experiment` records; ``run_seed(seed, out_dir, overrides)`` flies one seed and returns a
JSON-able row (``seed``, ``success``, the figures); it is a module-level function, so a process
pool or Ray can run it (`labdrone.executive.campaign.run_seeds`).

- ``kicks``: §3.8.1, Figs. 3.12-3.22 (`kicks`);
- ``z-kick``: §3.8.1, Figs. 3.23-3.26, the thesis' altitude rule beside LabDrone's (`zkick`);
- ``moving-instrument``: §3.8.1, Fig. 3.27 (`moving`);
- ``full``: §3.8.2, Figs. 3.28-3.29 (`full`);
- ``slam-vs-homography``: §3.4.5, §3.8.3, Figs. 3.31-3.33 (`slam`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from . import full, kicks, moving, slam, zkick

__all__ = ["Experiment", "EXPERIMENTS"]


@dataclass(frozen=True)
class Experiment:
    """One experiment: its CLI ``name``, what it does, the thesis' result it reproduces, its
    scenario file and ``run_seed(seed, out_dir, overrides) -> row``."""

    name: str
    description: str
    thesis_result: str
    scenario: Path
    run_seed: Callable[[int, str | None, Mapping[str, str]], dict[str, Any]]
    figures: tuple[str, ...]  # the row keys the table shows, in order


EXPERIMENTS: Mapping[str, Experiment] = MappingProxyType({e.name: e for e in (
    Experiment(
        "kicks",
        "repeated pushes along y, yaw and x (the stand-off axis) during the inspection, big enough to "
        "throw the instrument out of view (y, yaw); no map source",
        "§3.8.1, Figs. 3.12-3.22: kicks along X, Y and yaw made the object tracking fail (object out of "
        "view); navdata and the Kalman prediction brought the drone back where tracking resumed, and "
        "the object was centred again 'very fast'",
        kicks.SCENARIO, kicks.run_seed,
        ("pushes", "left_view", "recovered", "worst_recentred_s")),
    Experiment(
        "z-kick",
        "an upward push with the homography lost: LabDrone's altitude rule flies, the thesis' rule "
        "(every ultrasound jump is a floor step) runs in a shadow estimator on the same measurements",
        "§3.8.1, Figs. 3.23-3.26: not robust along z: the ultrasound jump was filtered out as a floor "
        "step and the drone 'was not able to go back and recover after the last kick'",
        zkick.SCENARIO, zkick.run_seed,
        ("rise_m", "lost_frames", "thesis_z_error_at_reacquire_m", "labdrone_max_z_error_m",
         "thesis_rule_failed", "labdrone_recovered", "recentred_s")),
    Experiment(
        "moving-instrument",
        "the instrument carried 1.6 m across the room and turned during the inspection; no map source",
        "§3.8.1, Fig. 3.27: the drone 'corrects for the respective movement of the object and follow[s] "
        "it across the room with precision'",
        moving.SCENARIO, moving.run_seed,
        ("path_m", "followed_fraction", "median_error_3d_m", "max_error_3d_m", "recentred_after_stop_s",
         "camera_offset_m")),
    Experiment(
        "full",
        "the six-stage mission (trees/inspect_instrument.xml), the SLAM model degrading near the instrument",
        "§3.8.2, Figs. 3.28-3.29: take off, SLAM initialisation and scale, object detection and "
        "localisation, inspection on the homography, return home on SLAM, pad, landing: completed",
        full.SCENARIO, full.run_seed,
        ("outcome", "centred_fraction", "median_error_3d_m", "landing_error_m", "slam_tracking_during_inspection")),
    Experiment(
        "slam-vs-homography",
        "near the instrument: the SLAM source alone (shadow estimator, as the thesis' offline replay "
        "of [15]) against the mission's homography hand-over",
        "§3.4.5, §3.8.3, Figs. 3.31-3.33: PTAM 'drifts and gives bad estimate when the drone is close "
        "to the object' and 'loses tracking as soon as the drone approaches'; the homography holds",
        slam.SCENARIO, slam.run_seed,
        ("homography_median_error_m", "slam_only_median_error_m", "ratio", "slam_tracking_near", "slam_jumps")),
)})
