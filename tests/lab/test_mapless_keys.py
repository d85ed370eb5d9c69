"""The lab keys of the map-less mission: ``[mission] max_dead_reckoning_s`` and ``[sim.slam] enabled``."""

from __future__ import annotations

import tomllib

import pytest

from labdrone.lab import LabConfigError, MissionConfig, default_lab_path, parse_lab


def _doc() -> dict:
    with default_lab_path().open("rb") as f:
        return tomllib.load(f)


def _parse(doc: dict):
    return parse_lab(doc, file=default_lab_path())


def test_shipped_lab_values():
    """The shipped lab flies 30 s of odometry at most and keeps its SLAM sensor on (map mode)."""
    lab = _parse(_doc())
    assert lab.mission.max_dead_reckoning_s == 30.0
    assert lab.sim.slam.enabled is True


def test_keys_are_optional_with_their_defaults():
    """Without the keys: the dataclass default dead-reckoning bound, the SLAM sensor on."""
    doc = _doc()
    del doc["mission"]["max_dead_reckoning_s"]
    del doc["sim"]["slam"]["enabled"]
    lab = _parse(doc)
    assert lab.mission.max_dead_reckoning_s == MissionConfig.max_dead_reckoning_s == 30.0
    assert lab.sim.slam.enabled is True


def test_slam_can_be_disabled():
    """``[sim.slam] enabled = false`` reaches the simulator config; a SimDrone then has no world source."""
    from labdrone.drone.sim import SimDrone

    doc = _doc()
    doc["sim"]["slam"]["enabled"] = False
    lab = _parse(doc)
    assert lab.sim.slam.enabled is False
    drone = SimDrone(lab, seed=0)
    assert drone.has_world_source is False
    drone.step_to(1.0)
    assert drone.poll_visual_poses() == []


@pytest.mark.parametrize("bad", [0.0, -5.0, 601.0, "long", True, float("nan")])
def test_malformed_dead_reckoning_bound_is_refused(bad):
    """A non-number, a bool, 0, negative, NaN or over 600 s is refused naming the key and the range."""
    doc = _doc()
    doc["mission"]["max_dead_reckoning_s"] = bad
    with pytest.raises(LabConfigError) as info:
        _parse(doc)
    msg = str(info.value)
    assert "mission.max_dead_reckoning_s:" in msg and "a number in (0.0, 600.0]" in msg, msg


@pytest.mark.parametrize("bad", ["no", 0, 1.0])
def test_malformed_slam_switch_is_refused(bad):
    """``enabled`` must be a TOML boolean."""
    doc = _doc()
    doc["sim"]["slam"]["enabled"] = bad
    with pytest.raises(LabConfigError, match=r"sim\.slam\.enabled: .*true or false"):
        _parse(doc)
