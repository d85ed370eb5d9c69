"""The inspection mission with marker boards as the only world source, in the simulator.

``trees/lab_markers.toml``: the room lengthened to 12 m, the oscilloscope (the lab's first
instrument, the mission's default) 9.6 m from the pad, ArUco grid boards on the walls, and the SLAM
sensor model off (``[sim.slam] enabled = false``, as on the real AR.Drone 2.0). The same
``trees/inspect_instrument.xml`` then takes the map branches (``HasMapSource`` succeeds: the boards
are a map source), and the boards localise the drone all the way there and back; without them the
mission would fly 8 m of navdata odometry each way. Acceptance bounds are the map mission's
(test_full_mission.py): landed within 10 cm of the pad centre, the instrument centred (5 cm, 5 deg)
at least 90 % of the inspection, by ground truth.
"""

from __future__ import annotations

import math

import pytest

from labdrone.executive.mission_run import fly_mission
from labdrone.executive.mission_session import MissionSetup
from labdrone.lab import default_lab_path

from .conftest import MAIN_TREE

pytestmark = pytest.mark.slow

MARKER_LAB = str(default_lab_path().with_name("lab_markers.toml"))
STAGE_ORDER = ["INITIALISE", "DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "LAND"]


# One seed here; the many-seed evidence is the campaign (benchmarks/campaign.py --mode markers).
@pytest.fixture(scope="module", params=[1])
def flight(request):
    return fly_mission(MAIN_TREE, seed=request.param, lab_path=MARKER_LAB, setup=MissionSetup(inspect_s=8.0),
                       max_time=200.0)


def test_far_instrument_mission_lands_on_the_pad(flight):
    """The mission to the instrument 9.6 m away succeeds and lands within 10 cm of the pad centre (truth)."""
    lab = flight.mission.lab
    far = lab.instrument(flight.mission.options.instrument)
    assert math.hypot(far.center_m[0], far.center_m[1]) > 5.0
    s = flight.summary
    assert flight.result.ok, s.reason
    assert s.landed
    assert s.landing_error_m <= 0.10


def test_far_instrument_held_centred(flight):
    """The inspection is seen centred for the asked 8 s; by truth centred >= 90 % of it."""
    end = next(e for e in flight.mission.log.events if e[1] == "inspect_end")
    assert end[2]["status"] == "SUCCESS" and end[2]["centred_s"] >= 8.0
    assert flight.summary.centred_fraction >= 0.90


def test_boards_are_the_world_source(flight):
    """No SLAM sensor model runs, yet the tree saw a map source: stage 1 ended on the boards'
    metric scale (no pad fix), stages in order, and the world source corrected the filter."""
    m = flight.mission
    assert flight.drone.has_world_source is False  # the simulator's SLAM sensor model is off
    assert m.has_map_source and m.markers is not None
    kinds = [k for _, k, _ in m.log.events]
    assert "scale_good" in kinds and "pad_fix" not in kinds
    names = [name for _, name in m.stage_log if name != "IDLE"]
    assert names == STAGE_ORDER
    assert m.estimator.accepted.get("world", 0) > 300
    assert m.markers.fixes > 10 * m.markers.misses


def test_world_source_carries_the_way_out_and_home(flight):
    """Between the pad and the instrument and on the way home the filter is corrected by the
    boards: the localisation is never lost for more than half a second while the drone travels."""
    m = flight.mission
    cols = m.log.COLUMNS
    t_i, src_i, stage_i = cols.index("t"), cols.index("source"), cols.index("stage")
    travel = [r for r in m.log.rows if r[stage_i] in ("DETECT", "GO_HOME")]
    assert travel
    worst, since = 0.0, None
    for r in travel:
        if r[src_i] == "none":
            since = r[t_i] if since is None else since
            worst = max(worst, r[t_i] - since)
        else:
            since = None
    assert worst <= 0.5
    assert any(r[src_i] == "world" for r in m.log.rows if r[stage_i] == "GO_HOME")
