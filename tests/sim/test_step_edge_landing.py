"""Landing beside and on the 6 cm cable_cover step: the rim on its edge tips off, never hangs in LANDING."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.drone.types import Command, ControlState


def _goto(drone, goal):
    """Test-only P-D on the *truth* (heading frame) to a world (x, y): the plant is under test."""

    def command(t):
        s = drone.truth.at(drone.t)
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        e, v = np.asarray(goal) - s.position[:2], s.velocity[:2]
        ex, ey = c * e[0] + sn * e[1], -sn * e[0] + c * e[1]
        vx, vy = c * v[0] + sn * v[1], -sn * v[0] + c * v[1]
        return Command(pitch=float(np.clip(0.6 * ex - 0.9 * vx, -0.5, 0.5)),
                       roll=float(np.clip(-(0.6 * ey - 0.9 * vy), -0.5, 0.5)))

    return command


def _land_at(make_drone, flight, goal, *, seed):
    """Fly to ``goal``, hover, land; returns (drone, seconds from the land command to LANDED or None)."""
    drone = make_drone(seed=seed)
    f = flight(drone)
    f.takeoff(5.0)
    f.run(15.0, _goto(drone, goal))
    f.run(16.0, Command.hover_command())
    assert drone.truth.at(16.0).control_state == ControlState.HOVERING
    drone.land()
    landed_after = None
    while f.t < 26.0 - 1e-9:
        f.run(f.t + 0.1, Command.hover_command())
        if landed_after is None and drone.truth.at(f.t).control_state == ControlState.LANDED:
            landed_after = f.t - 16.0
    return drone, f, landed_after


def test_landing_straddling_the_step_edge_slides_off_and_lands(make_drone, flight, lab):
    """Centre 0.15 m beside the step, rim over its top edge: the hull tips off onto the floor, LANDED in < 4 s."""
    bench = next(b for b in lab.benches if b.name == "cable_cover")
    assert bench.yaw_deg == 0.0  # the geometry below is written in the bench's axes = world axes
    r = lab.sim.dynamics.drone_radius_m
    x_edge = bench.center_m[0] - bench.size_m[0] / 2
    drone, f, landed_after = _land_at(make_drone, flight, (x_edge - 0.15, bench.center_m[1]), seed=3)
    hovering = drone.truth.at(16.0).position
    assert 0.05 < x_edge - hovering[0] < r - 0.05  # it did come down straddling the edge
    # 0.96 m at 0.45 m/s is 2.1 s, the slide off a 6 cm edge a few tenths more
    assert landed_after is not None and landed_after < 4.0, landed_after
    s = drone.truth.at(f.t)
    assert s.control_state == ControlState.LANDED
    assert s.position[2] == pytest.approx(0.0, abs=1e-9)  # on the floor, not hung on the edge
    assert x_edge - s.position[0] >= r - 1e-6  # slid off: the rim is clear of the step
    assert not f.navdata[-1].emergency and not f.navdata[-1].flying  # an edge is not a crash


def test_landing_with_the_centre_over_the_step_settles_on_its_top(make_drone, flight, lab):
    """Centre over the step's 0.5 m wide top, rim overhanging the floor both sides: it lands on the 6 cm top."""
    bench = next(b for b in lab.benches if b.name == "cable_cover")
    # no flow over the plain laminate: the hold keeps the drone still in the air, it moves with the
    # gusts (seed 3: 0.13 m while descending); start 0.4 m from the -y end, well inside the 1.6 m top
    goal = (bench.center_m[0], bench.center_m[1] - bench.size_m[1] / 2 + 0.4)
    drone, f, landed_after = _land_at(make_drone, flight, goal, seed=3)
    assert landed_after is not None and landed_after < 4.0, landed_after
    s = drone.truth.at(f.t)
    assert s.control_state == ControlState.LANDED and not f.navdata[-1].emergency
    assert s.position[2] == pytest.approx(bench.height_m, abs=1e-9)


def test_edge_support_geometry(shared_renderer, lab):
    """Scene.edge_support: the step's edge under a rim beside it, its outward normal and distance; none when clear or over the top."""
    scene = shared_renderer.scene
    bench = next(b for b in lab.benches if b.name == "cable_cover")
    x_edge = bench.center_m[0] - bench.size_m[0] / 2
    y = bench.center_m[1]
    e = scene.edge_support(x_edge - 0.1, y, 0.29)
    assert e is not None and e.bench == "cable_cover" and e.height_m == bench.height_m
    assert e.outward == pytest.approx((-1.0, 0.0), abs=1e-12) and e.centre_distance_m == pytest.approx(0.1, abs=1e-12)
    y_end = bench.center_m[1] + bench.size_m[1] / 2  # beside a corner: the normal points from the corner
    e = scene.edge_support(x_edge - 0.1, y_end + 0.1, 0.29)
    assert e.outward == pytest.approx((-math.sqrt(0.5), math.sqrt(0.5)), abs=1e-9)
    assert e.centre_distance_m == pytest.approx(math.hypot(0.1, 0.1), abs=1e-9)
    assert scene.edge_support(x_edge - 0.3, y, 0.29) is None  # rim clear of the step
    assert scene.edge_support(x_edge + 0.1, y, 0.29) is None  # centre over the top: that is the ground
