"""The inspection mission without a map source, the real AR.Drone 2.0's case, in the simulator.

``[sim.slam] enabled = false``: no world source. The same ``trees/inspect_instrument.xml`` then
takes the map-less branch (``HasMapSource`` fails): a pad fix after take-off, navdata odometry to
the instrument, its homography near it, odometry home, the pad's homography for the landing;
dead reckoning bounded by ``[mission] max_dead_reckoning_s``. Acceptance bounds are the map
mission's (test_full_mission.py): landed within 10 cm of the pad centre, the instrument centred
(5 cm, 5 deg) at least 90 % of the inspection, by ground truth.
"""

from __future__ import annotations

import math

import pytest

from labdrone.drone.types import ControlState
from labdrone.executive.mission_run import fly_mission
from labdrone.executive.mission_session import MissionSetup

from .conftest import MAIN_TREE, lab_variant

pytestmark = pytest.mark.slow

NO_SLAM = {r"^enabled = true": "enabled = false"}
STAGE_ORDER = ["INITIALISE", "DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "LAND"]


def _mapless_lab(directory, replace=None) -> str:
    return lab_variant(directory, replace={**NO_SLAM, **(replace or {})})


# Two seeds here; the emulator mission (tests/ardrone2) flies the map-less branch too.
@pytest.fixture(scope="module", params=[1, 4])
def flight(request, tmp_path_factory):
    lab = _mapless_lab(tmp_path_factory.mktemp(f"mapless{request.param}"))
    return fly_mission(MAIN_TREE, seed=request.param, lab_path=lab, setup=MissionSetup(inspect_s=8.0),
                       max_time=200.0)


def test_mapless_mission_lands_on_the_pad(flight):
    """Without a world source the mission succeeds and lands within 10 cm of the pad centre (truth)."""
    s = flight.summary
    assert flight.result.ok, s.reason
    assert s.landed
    assert s.landing_error_m <= 0.10


def test_mapless_instrument_held_centred(flight):
    """The inspection is seen centred for the asked 8 s; by truth centred >= 90 % of it."""
    end = next(e for e in flight.mission.log.events if e[1] == "inspect_end")
    assert end[2]["status"] == "SUCCESS" and end[2]["centred_s"] >= 8.0
    assert flight.summary.centred_fraction >= 0.90


def test_mapless_branch_taken_and_no_world_source(flight):
    """The tree took the map-less branch (pad fix, no scale manoeuvre), stages in order, no
    world pose ever reached the filter; the pad and the instrument's homography did."""
    m = flight.mission
    kinds = [k for _, k, _ in m.log.events]
    assert not m.has_map_source
    assert "pad_fix" in kinds and "scale_good" not in kinds
    names = [name for _, name in m.stage_log if name != "IDLE"]
    assert names == STAGE_ORDER
    accepted = m.estimator.accepted
    assert accepted.get("world", 0) == 0
    assert accepted.get("pad", 0) > 0 and accepted.get("object", 0) > 0


def test_mapless_pad_fix_is_metric(flight):
    """At the pad fix the estimate agrees with the truth within 5 cm horizontally (the pad's
    homography at ~1 m: corner noise 0.5 px is ~2 mm; the 5 cm allow the fused filter's lag)."""
    t, _, detail = next(e for e in flight.mission.log.events if e[1] == "pad_fix")
    true = flight.drone.truth.at(t).position
    est = detail["position"]
    assert math.hypot(est[0] - true[0], est[1] - true[1]) < 0.05


def test_mapless_dead_reckoning_timeout_lands_in_place(tmp_path):
    """With max_dead_reckoning_s = 3 the odometry leg from the pad to the instrument outlasts
    it: failsafe localisation_lost within a tick of 3 s after the last landmark fix, then a
    controlled landing where the drone is (not at the pad, not a crash)."""
    lab = _mapless_lab(tmp_path, replace={r"^max_dead_reckoning_s = 30.0": "max_dead_reckoning_s = 3.0"})
    run = fly_mission(MAIN_TREE, seed=2, lab_path=lab, setup=MissionSetup(inspect_s=8.0), max_time=60.0)
    m = run.mission
    assert m.failsafe == "localisation_lost"
    assert not run.result.ok
    t_failsafe = next(t for t, k, _ in m.log.events if k == "failsafe")
    cols = m.log.COLUMNS
    t_i, src_i = cols.index("t"), cols.index("source")
    last_fix = max(r[t_i] for r in m.log.rows if r[src_i] != "none" and r[t_i] < t_failsafe)
    # 3 s after the last tick a source corrected, plus the tick that sees it and one of slack
    assert 3.0 <= t_failsafe - last_fix <= 3.0 + 2.5 / 30.0
    truth = run.drone.truth
    t_land = next(e.t for e in truth.events if e.kind == "state" and e.detail == "LANDING")
    assert t_failsafe <= t_land <= t_failsafe + 0.5  # the Land request, through the 0.1 s command link
    at = truth.at(t_failsafe)
    where, speed = at.position, math.hypot(at.velocity[0], at.velocity[1])
    final_state, x = truth.control_states[-1], truth.states[-1]
    assert final_state == ControlState.LANDED
    # in place: the firmware's hover brakes the travel speed with its 0.9 s time constant (lab
    # [sim.dynamics] hover_brake_time_constant_s), i.e. coasts speed * 0.9 m, plus 0.3 m of drift
    # in the ~2 s descent (over the plain patch it has no optical flow to hold on)
    assert math.hypot(x[0] - where[0], x[1] - where[1]) < speed * 0.9 + 0.3
    assert math.hypot(x[0], x[1]) > 0.5  # it left the pad, and did not fly back to it
