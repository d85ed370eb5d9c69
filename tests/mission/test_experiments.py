"""The thesis' experiments (`labdrone.executive.experiments`): each table shows the thesis' result.

One seeded flight per experiment (module-scoped fixtures) on its scenario's ``experiment.seed``,
the seed its sizes were tuned on (kicks 2, z-kick 2, moving 4, slam-vs-homography and full 3;
checked on seed 5); the figures are ground truth against the mission record
(`labdrone.executive.experiments.*.measure`). This file replaces test_perturbations.py: its kick, z-kick and
carried-instrument checks are here, with bigger, repeated kicks and the stand-off axis counted.
The CLI and scenario tests at the end are fast (no flight).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from labdrone.executive.cli import main as cli_main
from labdrone.executive.experiments import EXPERIMENTS, full, kicks, moving, slam, zkick
from labdrone.executive.experiments.command import format_table
from labdrone.executive.experiments.scenario import ExperimentError, fly, load_scenario
from labdrone.lab.overrides import dump_toml

slow = pytest.mark.slow


# ------------------------------------------------------------------------------------ kicks
@pytest.fixture(scope="module")
def kicked():
    scenario = load_scenario(kicks.SCENARIO)
    run = fly(scenario, scenario.settings["seed"], None)  # 2
    return run, kicks.measure(run, scenario)


@slow
def test_kicks_all_happen_during_the_inspection_and_it_completes(kicked):
    """Six pushes (two per axis) hit while the drone inspects (each leaves its 9 s of recovery
    inside it), the tree completes, and the experiment's verdict is a success."""
    run, row = kicked
    assert run.result.ok, run.summary.reason
    assert row["pushes"] == 6 and len(run.drone.truth.events_of("kick")) == 6
    assert all(k["in_inspection"] for k in row["kicks"])
    assert row["success"], row["why"]


@slow
@pytest.mark.parametrize("index", range(6))
def test_each_push_is_a_real_disturbance_and_is_recovered(kicked, index):
    """Each push throws the camera off the stand-off view (3-D > 30 cm or > 30 deg: far beyond the
    5 cm / 5 deg of centring); within 9 s it is centred again in 3-D (5 cm, the stand-off depth
    included, 5 deg, held 1 s)."""
    k = kicked[1]["kicks"][index]
    assert k["peak_error_m"] > 0.30 or k["peak_angle_deg"] > 30.0, k
    assert k["recovered"] and k["recentred_s"] <= 9.0, k


@slow
@pytest.mark.parametrize("index", [0, 1, 2, 3])
def test_lateral_and_yaw_pushes_throw_the_instrument_out_of_view(kicked, index):
    """y and yaw pushes: the whole panel leaves the true image (min visible share 0) and the tracker
    loses it for >= 10 frames; while it is lost, no pose source corrects the filter for most of
    the time (>= 50 %: the first 0.5 s still count as tracking), i.e. navdata and the prediction
    carry the estimate; it is re-acquired within 3 s, the estimate then within 25 cm of the truth
    (good enough to bring the instrument back into view: thesis Fig. 3.12)."""
    k = kicked[1]["kicks"][index]
    assert k["axis"] in ("y", "yaw")
    assert k["left_view"] and k["lost_frames"] >= 10 and k["min_visible"] == 0.0, k
    assert k["navdata_share"] >= 0.5, k
    assert k["reacquired_s"] <= 3.0, k
    assert k["estimate_error_at_reacquire_m"] < 0.25, k


# ------------------------------------------------------------------------------------ z-kick
@pytest.fixture(scope="module")
def z_kicked():
    scenario = load_scenario(zkick.SCENARIO)
    run, shadow = zkick.fly_with_shadow(scenario, scenario.settings["seed"], None)  # 2
    return run, shadow, zkick.measure(run, shadow, scenario)


@slow
def test_z_kick_really_lifts_the_drone_and_loses_the_homography(z_kicked):
    """The push lifts the drone > 45 cm (the instrument leaves the image) and the tracker loses it
    for >= 10 frames; the true height comes back within 5 cm of where it was."""
    row = z_kicked[2]
    assert row["rise_m"] > 0.45 and row["lost_frames"] >= 10, row
    assert row["returned_m"] < 0.05, row


@slow
def test_z_kick_thesis_rule_fails_and_labdrone_rule_recovers_in_the_same_run(z_kicked):
    """Same navdata, commands and homography poses: the thesis' rule took the jump for a floor step
    (>= 1) and its height estimate is off by > 20 cm when the instrument is found again (what the
    thesis' drone flew on: Fig. 3.26); LabDrone's took it for a kick (no floor step) and stays within
    8 cm of the true height while the homography is lost; the view is re-centred within 9 s (the
    firmware descends at half its climb gain)."""
    run, shadow, row = z_kicked
    assert row["success"], row["why"]
    assert row["thesis_floor_steps"] >= 1 and row["thesis_z_error_at_reacquire_m"] > 0.20, row
    assert row["labdrone_floor_steps"] == 0 and row["labdrone_kicks"] >= 1, row
    assert row["labdrone_max_z_error_m"] < 0.08 and row["recentred_s"] <= 9.0, row
    t_after = row["t_s"] + 10.0
    est_z = next(r[3] for r in run.mission.log.rows if r[0] >= t_after)
    assert abs(est_z - run.drone.truth.at(t_after).position[2]) < 0.05  # and later agrees with truth


# ------------------------------------------------------------------------------------ moving instrument
@pytest.fixture(scope="module")
def carried():
    scenario = load_scenario(moving.SCENARIO)
    run = fly(scenario, scenario.settings["seed"], None)  # 4
    return run, moving.measure(run, scenario)


@slow
def test_carried_instrument_is_followed_across_the_room(carried):
    """Carried 1.6 m (not 0.5 m along the bench) and turned: the true camera stays within 20 cm
    (3-D) and 5 deg of the moving stand-off view >= 90 % of the time it moves (the follower lags
    ~2 s: the panel is a fixed landmark to the estimator; median under 5 cm), is centred again
    (5 cm, 3-D) within 5 s of the stop, and has moved like the stand-off view (10 cm)."""
    run, row = carried
    assert run.result.ok, run.summary.reason
    assert row["path_m"] > 1.5
    assert row["followed_fraction"] >= 0.90 and row["median_error_3d_m"] < 0.05, row
    assert row["recentred_after_stop_s"] <= 5.0, row
    assert row["camera_offset_m"] <= 0.10 and row["camera_moved_m"] > 1.0, row
    assert row["success"], row["why"]


# ------------------------------------------------------------------------------------ SLAM vs homography
@pytest.fixture(scope="module")
def compared():
    scenario = load_scenario(slam.SCENARIO)
    run, shadow = slam.fly_with_shadow(scenario, scenario.settings["seed"], None)  # 3
    return run, shadow, slam.measure(run, shadow, scenario)


@slow
def test_slam_alone_is_at_least_three_times_worse_near_the_object(compared):
    """Near the object (the inspection) the SLAM source alone errs >= 3x the homography hand-over's
    error (camera relative to the instrument, median), the homography's is under 2 cm, and the
    SLAM sensor has lost tracking there (as the thesis' PTAM, Fig. 3.33)."""
    run, shadow, row = compared
    assert run.result.ok, run.summary.reason
    assert row["ratio"] >= 3.0, row
    assert row["homography_median_error_m"] < 0.02, row
    assert row["slam_tracking_near"] == 0.0, row
    assert row["success"], row["why"]


@slow
def test_slam_error_grows_as_the_instrument_fills_the_view(compared):
    """On the approach, the SLAM-only error closer than 2 m (view share > 3.5 %: degraded, jumps)
    exceeds the one beyond 2.5 m (no degradation), and the model made jumps."""
    row = compared[2]
    bands = row["slam_only_approach_error_m"]
    assert bands["1.6-2 m"] > bands["2.5-3.5 m"], bands
    assert row["slam_jumps"] >= 1


# ------------------------------------------------------------------------------------ full mission
@pytest.fixture(scope="module")
def full_flight():
    scenario = load_scenario(full.SCENARIO)
    run = fly(scenario, scenario.settings["seed"], None)  # 3
    return run, full.measure(run, scenario)


@slow
def test_full_mission_passes_the_thesis_criteria(full_flight):
    """The six stages in order; completed, landed within 10 cm of the pad centre, held centred
    (5 cm 3-D, 5 deg) >= 90 % of the inspection (mission_record.verdict)."""
    run, row = full_flight
    assert row["success"], row["why"]
    assert [name for name, _ in row["stages"]] == ["INITIALISE", "DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "LAND"]
    assert row["landing_error_m"] <= 0.10 and row["centred_fraction"] >= 0.90
    assert run.drone.slam.jumps >= 1  # the degraded SLAM model was in play


# ------------------------------------------------------------------------------------ fast: CLI, scenarios
def test_experiments_are_registered_with_their_scenarios():
    assert list(EXPERIMENTS) == ["kicks", "z-kick", "moving-instrument", "full", "slam-vs-homography"]
    for e in EXPERIMENTS.values():
        assert e.scenario.is_file() and e.thesis_result and e.description
        scenario = load_scenario(e.scenario)
        assert scenario.tree.endswith(".xml") and isinstance(scenario.settings["seed"], int)


def test_scenario_merges_onto_the_shipped_lab_and_round_trips(tmp_path):
    """[lab] keys merge (the oscilloscope gets its path, the other instruments stay), --set
    overrides one key, and the merged lab is written as TOML that reads back equal."""
    scenario = load_scenario(moving.SCENARIO, {"lab.sim.navdata.loss": "0.0", "experiment.inspect_s": "30"})
    names = [i["name"] for i in scenario.lab_doc["instruments"]]
    assert names == ["oscilloscope", "multimeter", "signal_generator"]
    assert len(scenario.lab_doc["instruments"][0]["path"]) == 5
    assert scenario.lab_doc["sim"]["navdata"]["loss"] == 0.0 and scenario.get("inspect_s", 0.0) == 30.0
    import tomllib

    assert tomllib.loads(dump_toml(scenario.lab_doc)) == scenario.lab_doc
    assert scenario.write_lab(tmp_path).endswith("lab.toml")
    with pytest.raises(ExperimentError, match="planar_lost_share"):
        load_scenario(slam.SCENARIO, {"lab.sim.slam.planar_lost_share": "2"}).write_lab(tmp_path)


def test_cli_rejects_an_unknown_experiment_listing_the_names(capsys):
    assert cli_main(["experiment", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown experiment 'nope'" in err and all(name in err for name in EXPERIMENTS)


def test_cli_rejects_bad_options(tmp_path, capsys):
    afile = tmp_path / "file"
    afile.write_text("x")
    assert cli_main(["experiment", "kicks", "--out", str(afile)]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert cli_main(["experiment", "kicks", "--seeds", "0"]) == 2
    assert cli_main(["experiment", "kicks", "--set", "nokey"]) == 2
    assert cli_main(["experiment", "kicks", "--set", "slam=false"]) == 2  # no section
    assert "expected experiment.KEY=VALUE" in capsys.readouterr().err
    assert cli_main(["experiment", "kicks", "--set", "sim.slam.bogus=1"]) == 2  # the lab reader names it
    err = capsys.readouterr().err
    assert "sim.slam" in err and "bogus" in err
    assert cli_main(["experiment", "kicks", "--set", "experiment.recovery=6"]) == 2  # misspelt recovery_s
    err = capsys.readouterr().err
    assert "no setting experiment.recovery" in err and "recovery_s" in err


def test_seed_task_pickles_for_a_process_pool():
    """`--seeds N --jobs J` hands `seed_task` bound to the experiment to worker processes."""
    import functools
    import pickle

    from labdrone.executive.experiments.command import seed_task

    task = pickle.loads(pickle.dumps(functools.partial(seed_task, "z-kick", None, {"experiment.inspect_s": "20"})))
    assert task.args == ("z-kick", None, {"experiment.inspect_s": "20"})


def test_table_lists_each_seed_and_the_details():
    rows = [{"seed": 2, "success": True, "why": "", "pushes": 2, "left_view": 1, "recovered": 2,
             "worst_recentred_s": 3.1, "kicks": [{"t_s": 19.0, "axis": "y"}, {"t_s": 27.0, "axis": "yaw"}]},
            {"seed": 3, "success": False, "why": "push y at 19 s not re-centred", "pushes": 2, "left_view": 1,
             "recovered": 1, "worst_recentred_s": math.inf}]
    text = format_table(EXPERIMENTS["kicks"], rows)
    assert "| 2 | yes | 2 | 1 | 2 | 3.1 |" in text and "| 3 | NO |" in text
    assert "Seed 2, kicks:" in text and "| 27 | yaw |" in text and "1/2 seeds succeeded." in text
    json.dumps(rows[0])  # rows are JSON-able
    assert np.isinf(rows[1]["worst_recentred_s"])
