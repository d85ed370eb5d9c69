"""Kicks (velocity impulses and hand displacements) and the simulated firmware's climb/descent asymmetry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labdrone.config_reader import TableReader
from labdrone.drone.sim.config import KickConfig, parse_sim_config
from labdrone.drone.types import Command
from labdrone.geometry import angle_diff

from .conftest import Flight


def _hovering_drone(make_drone, kicks, **sections):
    drone = make_drone(kicks=tuple(kicks), wind={"gust_std_m_s": 0.0}, **sections)
    f = Flight(drone)
    f.takeoff(settle_until=5.0)
    return drone, f


def test_yaw_displacement_kick_turns_the_heading_by_its_angle(make_drone):
    """A 90 deg displacement kick turns the true heading by 90 deg at once (the old rate impulse of
    90 deg/s turned it by 6.3 deg); the firmware (yaw-rate loop, no heading hold) keeps the new heading."""
    kick = KickConfig(t_s=6.0, axis="yaw", delta=90.0, kind="displacement")
    drone, f = _hovering_drone(make_drone, [kick])
    f.run(8.0, Command.hover_command())
    before, after = drone.truth.at(6.0 - 0.005), drone.truth.at(6.0 + 0.005)
    # 0.5 deg: two 5 ms truth records of the residual hover yaw rate around the kick
    assert math.degrees(angle_diff(after.yaw, before.yaw)) == pytest.approx(90.0, abs=0.5)
    assert math.degrees(angle_diff(drone.truth.at(8.0).yaw, before.yaw)) == pytest.approx(90.0, abs=2.0)
    assert drone.truth.events_of("kick")[0].detail == "yaw +90 deg displacement"


def test_position_displacement_kick_moves_the_drone_and_a_velocity_kick_only_pushes(make_drone):
    """x +0.4 m displacement: the drone is 0.4 m further at once; a 0.8 m/s velocity kick moves it
    gradually (after 5 ms by 4 mm), and the hover hold brakes it within tens of cm (thesis §3.8.1)."""
    kicks = [KickConfig(t_s=6.0, axis="x", delta=0.4, kind="displacement"), KickConfig(t_s=9.0, axis="y", delta=0.8)]
    drone, f = _hovering_drone(make_drone, kicks)
    f.run(12.0, Command.hover_command())
    jump = drone.truth.at(6.0 + 0.005).position - drone.truth.at(6.0 - 0.005).position
    np.testing.assert_allclose(jump, [0.4, 0.0, 0.0], atol=0.01)  # 1 cm: the hover drift of two steps
    step = drone.truth.at(9.0 + 0.005).position - drone.truth.at(9.0 - 0.005).position
    assert abs(step[1]) < 0.02
    pushed = drone.truth.at(12.0).position - drone.truth.at(9.0).position
    assert 0.1 < pushed[1] < 1.0  # braked by the firmware's hover: pushed away by tens of cm
    details = [e.detail for e in drone.truth.events_of("kick")]
    assert details == ["x +0.4 m displacement", "y +0.8 m/s"]


def test_a_push_through_a_wall_is_blocked_and_recorded(make_drone):
    """A displacement into a wall leaves the drone where it was and says what blocked it."""
    # home is (0, 0), the -x wall at -1.5 m: a 1.4 m push backwards puts the 0.29 m hull through it
    kick = KickConfig(t_s=6.0, axis="x", delta=-1.4, kind="displacement")
    drone, f = _hovering_drone(make_drone, [kick])
    assert drone.lab.room.x_range_m[0] == -1.5 and drone.lab.home.position_m == (0.0, 0.0)
    f.run(6.5, Command.hover_command())
    x0 = drone.truth.at(5.995).position[0]
    assert abs(drone.truth.at(6.005).position[0] - x0) < 0.01
    assert "blocked by" in drone.truth.events_of("kick")[0].detail


def test_kick_kinds_and_units_are_read_from_the_lab():
    """[[sim.kicks]] kind = "displacement" is parsed; an unknown kind and a 3 m push are refused by key."""
    from labdrone.config_reader import LabConfigError

    def parse(kick):
        return parse_sim_config(TableReader({"kicks": [kick]}, file=Path("lab.toml"), path="sim"))

    k = parse({"t_s": 3.0, "axis": "yaw", "delta": 45.0, "kind": "displacement"}).kicks[0]
    assert (k.kind, k.unit) == ("displacement", "deg")
    assert parse({"t_s": 3.0, "axis": "x", "delta": 0.8}).kicks[0].unit == "m/s"
    with pytest.raises(LabConfigError, match=r"sim\.kicks\[0\]\.kind: expected one of 'velocity'"):
        parse({"t_s": 3.0, "axis": "x", "delta": 0.3, "kind": "shove"})
    with pytest.raises(LabConfigError, match=r"sim\.kicks\[0\]\.delta: expected a number in \[-2.0, 2.0\]"):
        parse({"t_s": 3.0, "axis": "x", "delta": 3.0, "kind": "displacement"})


def test_simulated_firmware_descends_faster_than_it_climbs_by_its_descent_gain(make_drone):
    """Steady climb rate at gaz +0.4 is 0.4 * control_vz_max; at gaz -0.4 it is descent_gain (1.7,
    not the model's 2) times that, downwards."""
    drone, f = _hovering_drone(make_drone, [])
    vz_max = drone.lab.firmware.control_vz_max
    gain = drone.lab.sim.dynamics.descent_gain
    f.run(7.0, Command(gaz=0.4))
    up = drone.truth.at(7.0).velocity[2]
    f.run(9.0, Command(gaz=-0.4))
    down = drone.truth.at(9.0).velocity[2]
    # 2 %: after 2 s the climb loop's 0.35 s lag has settled to exp(-5.7) = 0.3 %; hover drift is slow
    assert up == pytest.approx(0.4 * vz_max, rel=0.02)
    assert down == pytest.approx(-0.4 * vz_max * gain, rel=0.02)
    assert gain == pytest.approx(1.7)
