"""The "push" kick (a hand shoving the drone over a fraction of a second) and the ultrasound rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.drone.sim.config import KickConfig
from labdrone.drone.types import Command

from .conftest import Flight


def _hovering(make_drone, kicks, **sections):
    drone = make_drone(kicks=tuple(kicks), wind={"gust_std_m_s": 0.0}, **sections)
    f = Flight(drone)
    f.takeoff(settle_until=5.0)
    return drone, f


def test_vertical_push_moves_the_drone_and_the_sensors_see_it(make_drone):
    """+0.5 m over 0.2 s: the body ends 0.5 m higher (the hand wins over the climb loop: 3 cm for
    the loop's braking after the release), the accelerometer saw > 2 g up, and at the AR.Drone's
    25 Hz ultrasound consecutive readings differ by more than the 11 cm floor-step threshold."""
    kick = KickConfig(t_s=6.0, axis="z", delta=0.5, kind="push", duration_s=0.2)
    drone, f = _hovering(make_drone, [kick], navdata={"ultrasound_rate_hz": 25.0, "loss": 0.0})
    f.run(8.0, Command.hover_command())
    before, after = drone.truth.at(5.9).position[2], drone.truth.at(6.25).position[2]
    assert after - before == pytest.approx(0.5, abs=0.03)
    assert drone.truth.events_of("kick")[0].detail == "z +0.5 m push over 0.2 s"
    got = [n for n in f.navdata if 5.9 <= n.t_capture <= 6.4]
    alts = np.array([n.altitude for n in got])
    az = np.array([n.az for n in got])
    assert az.max() > 2.0 * 9.81 + 9.81  # specific force: g plus the push's > 2 g
    steps = np.diff(np.unique(alts))  # new readings only (they repeat between pings)
    assert np.max(np.abs(steps)) > 0.11


def test_yaw_push_turns_the_heading_smoothly(make_drone):
    """A 60 deg push over 1 s turns the true heading on a smooth profile (half way at 0.5 s, no
    step between two 5 ms records bigger than the profile's peak rate allows)."""
    kick = KickConfig(t_s=6.0, axis="yaw", delta=60.0, kind="push", duration_s=1.0)
    drone, f = _hovering(make_drone, [kick])
    f.run(7.5, Command.hover_command())
    yaw = np.array([drone.truth.at(6.0 + 0.005 * k).yaw for k in range(201)])
    turned = np.degrees(np.unwrap(yaw) - yaw[0])
    # the firmware's yaw-rate loop brakes only the body's own motion: the hand's stroke is whole
    assert turned[-1] == pytest.approx(60.0, abs=1.5)
    assert turned[100] == pytest.approx(30.0, abs=1.5)
    peak_per_step = 2.0 * 60.0 / 1.0 * 0.005  # deg per 5 ms at the profile's peak rate (2 delta / T)
    assert np.max(np.abs(np.diff(turned))) <= peak_per_step * 1.1


def test_ultrasound_repeats_between_pings(make_drone):
    """ultrasound_rate_hz = 25: the 200 Hz packets carry a new altitude 25 times a second."""
    drone, f = _hovering(make_drone, [], navdata={"ultrasound_rate_hz": 25.0, "loss": 0.0})
    f.run(6.0, Command.hover_command())
    alts = [n.altitude for n in f.navdata if 5.0 <= n.t_capture < 6.0]
    changes = sum(1 for a, b in zip(alts, alts[1:]) if a != b)
    # 25 pings in the second; +-1 for where the window cuts the ping train (a lost packet does not
    # hide a change: the next one still differs)
    assert changes == pytest.approx(25, abs=1)
    assert len(alts) > 150 and all(math.isfinite(a) for a in alts)
