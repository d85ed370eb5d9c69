"""Fixtures of the simulator tests: the default lab, a shared renderer, a flight helper."""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import pytest

from labdrone.drone.sim import Renderer, SimDrone
from labdrone.drone.types import Command
from labdrone.lab import LabConfig, default_lab_path, load_lab

TICK_S = 1.0 / 30.0  # the executive's tick


@pytest.fixture(scope="session")
def lab() -> LabConfig:
    return load_lab(default_lab_path())


@pytest.fixture(scope="session")
def shared_renderer(lab) -> Renderer:
    return Renderer(lab)


@pytest.fixture
def make_drone(lab, shared_renderer) -> Callable[..., SimDrone]:
    """``make_drone(seed=..., **sim_sections)``: a SimDrone on the default lab, with [sim]
    sections replaced field by field, e.g. ``navdata={"loss": 0.0}``."""

    def make(*, seed: int = 11, lab_override: LabConfig | None = None, **sections) -> SimDrone:
        base = lab_override if lab_override is not None else lab
        sim = base.sim
        for name, fields in sections.items():
            if isinstance(fields, dict):
                sim = replace(sim, **{name: replace(getattr(sim, name), **fields)})
            else:
                sim = replace(sim, **{name: fields})
        the_lab = replace(base, sim=sim)
        renderer = shared_renderer if lab_override is None else None
        return SimDrone(the_lab, seed=seed, renderer=renderer)

    return make


class Flight:
    """Drives a SimDrone like the executive does: one tick every 1/30 s, draining everything."""

    def __init__(self, drone: SimDrone) -> None:
        self.drone = drone
        self.t = drone.t
        self.navdata = []
        self.frames = []
        self.poses = []
        self.keep_frames = False

    def run(self, until: float, command: Command | Callable[[float], Command] | None = None) -> None:
        while self.t < until - 1e-9:
            self.t = min(self.t + TICK_S, until)
            if command is not None:
                self.drone.send(command(self.t) if callable(command) else command)
            self.drone.step_to(self.t)
            self.navdata.extend(self.drone.poll_navdata())
            self.poses.extend(self.drone.poll_visual_poses())
            if self.keep_frames:
                f = self.drone.latest_frame()
                if f is not None:
                    self.frames.append(f)

    def takeoff(self, settle_until: float) -> None:
        self.drone.takeoff()
        self.run(settle_until)


@pytest.fixture
def flight() -> Callable[[SimDrone], Flight]:
    return Flight


def goto_on_truth(drone: SimDrone, goal, *, kp: float = 0.6, kd: float = 0.9, kz: float = 1.0):
    """Test-only position controller on the *truth* (x, y[, z]) in the heading frame: it exercises
    the plant and the sensors, not an estimator. Returns a ``command(t)`` for `Flight.run`."""
    import math

    import numpy as np

    def command(t: float) -> Command:
        s = drone.truth.at(drone.t)
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        dx, dy = goal[0] - s.position[0], goal[1] - s.position[1]
        ex, ey = c * dx + sn * dy, -sn * dx + c * dy
        vx = c * s.velocity[0] + sn * s.velocity[1]
        vy = -sn * s.velocity[0] + c * s.velocity[1]
        pitch = float(np.clip(kp * ex - kd * vx, -0.5, 0.5))
        roll = float(np.clip(-(kp * ey - kd * vy), -0.5, 0.5))  # positive roll accelerates -y
        gaz = 0.0 if len(goal) < 3 else float(np.clip(kz * (goal[2] - s.position[2]), -1.0, 1.0))
        return Command(roll=roll, pitch=pitch, gaz=gaz)

    return command
