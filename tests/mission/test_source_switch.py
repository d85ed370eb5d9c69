"""`SourceSwitch`: the world source far, the homography near, with hysteresis and a loss timeout."""

from __future__ import annotations

import pytest

from labdrone.executive.source_switch import WORLD, SourceSwitch


def test_hands_over_near_and_back_far_with_hysteresis():
    """Object below near_m takes over; between near_m and far_m nothing changes either way;
    above far_m the world source is back. Every hand-over is recorded once."""
    sw = SourceSwitch(near_m=2.3, far_m=2.8, lost_s=0.4)
    assert sw.update(0.0, "object", 2.5) == WORLD  # in the band, coming from far: stays world
    assert sw.update(0.1, "object", 2.2) == "object"
    assert sw.update(0.2, "object", 2.6) == "object"  # in the band, coming from near: stays object
    assert sw.update(0.3, "object", 2.9) == WORLD
    assert [(e.t, e.source) for e in sw.events] == [(0.1, "object"), (0.3, WORLD)]
    assert sw.feeds(WORLD) and not sw.feeds("object")


def test_object_lost_gives_back_to_world_after_timeout():
    """Frames without the object keep it in charge for lost_s, then the world source takes over."""
    sw = SourceSwitch(near_m=2.3, far_m=2.8, lost_s=0.4)
    sw.update(0.0, "object", 1.5)
    assert sw.update(0.3, "object", None) == "object"
    assert sw.update(0.45, "object", None) == WORLD
    assert "not tracked" in sw.events[-1].reason


def test_pad_takes_over_at_any_distance_and_perception_off_is_world():
    """always_near: the pad under the bottom camera takes over at once; no tracking at all: world."""
    sw = SourceSwitch()
    assert sw.update(0.0, "pad", 3.5, always_near=True) == "pad"
    assert sw.update(0.1, None, None) == WORLD


@pytest.mark.parametrize("near,far", [(2.0, 2.0), (2.5, 2.0), (0.0, 1.0)])
def test_bad_thresholds_are_refused(near, far):
    """far must exceed near (no hysteresis otherwise) and both be positive."""
    with pytest.raises(ValueError, match="SourceSwitch"):
        SourceSwitch(near_m=near, far_m=far)
