"""Acceptance on unseen seeds: the full mission on 5 simulator seeds that no tuning used.

The gains, thresholds and tests were tuned and checked on seeds 0-39 and 100-119; seeds 300-304
were never flown before this test was written. Each is flown through the campaign runner
(`labdrone.executive.campaign.run_seeds`, 2 worker processes) with the shipped tree and lab, and
judged by the thesis' criteria (`labdrone.executive.mission_record.verdict`): the tree completed,
landed within 10 cm of the pad centre, held centred — within 5 cm in 3-D and 5 deg of the
stand-off view, ground truth — for >= 90 % of the inspection. All 5 must succeed.
"""

from __future__ import annotations

import pytest

from labdrone.executive.campaign import run_seeds
from labdrone.executive.campaign.command import format_table
from labdrone.executive.campaign.tasks import MissionTask, campaign_figures
from labdrone.executive.mission_record import CENTRED_FRACTION, CENTRED_M, LANDING_M

pytestmark = pytest.mark.slow

UNSEEN = [300, 301, 302, 303, 304]


@pytest.fixture(scope="module")
def rows():
    out = run_seeds(MissionTask(), UNSEEN, jobs=2)
    print("\n" + format_table(out, campaign_figures(out)))  # the figures, shown with pytest -s
    return out


def test_every_unseen_seed_succeeds(rows):
    failed = {r["seed"]: r.get("why") or r.get("error") for r in rows if not r["success"]}
    assert not failed, failed
    assert [r["seed"] for r in rows] == UNSEEN


@pytest.mark.parametrize("k", range(len(UNSEEN)))
def test_per_seed_figures(rows, k):
    """The figures behind the verdict, each against its criterion, and the inspection the lab
    asks for: `InspectInstrument` ends once it has seen the instrument centred for 20 s, so the
    inspection lasts that (less a tick, 0.1 s) plus the moments it was not seen centred — here
    allowed 10 %."""
    r = rows[k]
    assert r["outcome"] == "completed", r["reason"]
    assert r["landed"] and r["landing_error_m"] <= LANDING_M, r
    assert r["centred_fraction"] >= CENTRED_FRACTION, r
    assert r["median_error_3d_m"] < CENTRED_M and r["median_centre_error_deg"] < 5.0, r
    assert 19.9 <= r["inspection_s"] <= 22.0, r
