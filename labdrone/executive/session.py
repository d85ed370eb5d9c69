"""What a CLI command flies against: the drone factory table, the clock, the services.

`DRONES` maps ``--drone`` names to factories ``f(*, clock, seed) -> Drone``. The stub is the
default until the simulator lands; switching the default is the one line `DEFAULT_DRONE`.
Simulated drones run on a `SimClock`, the real AR.Drone on a `WallClock`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from labdrone.behaviours.navdata import NavdataCache

from .clock import SimClock, WallClock
from .registry import Services

__all__ = ["DRONES", "DEFAULT_DRONE", "DroneUnavailable", "make_services"]


class DroneUnavailable(RuntimeError):
    """The asked drone cannot be built in this installation (a missing module or class)."""


def _stub(*, clock: Any, seed: int) -> Any:
    from labdrone.drone.stub import StubDrone

    return StubDrone()  # scripted and deterministic: the seed has nothing to draw


def _lookup(module: str, name: str) -> Any:
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise DroneUnavailable(f"{module}.{name} is not available in this installation ({exc})") from None


def _sim(*, clock: Any, seed: int) -> Any:
    return _lookup("labdrone.drone.sim", "SimDrone")(seed=seed)


def _ardrone(*, clock: Any, seed: int) -> Any:
    return _lookup("labdrone.drone.ardrone2", "ArDroneClient")(clock=clock)


@dataclass(frozen=True)
class DroneChoice:
    """A ``--drone`` option: its factory and whether it runs on simulated time."""

    factory: Callable[..., Any]
    simulated: bool


DRONES: dict[str, DroneChoice] = {
    "stub": DroneChoice(_stub, simulated=True),
    "sim": DroneChoice(_sim, simulated=True),
    "ardrone": DroneChoice(_ardrone, simulated=False),
}
DEFAULT_DRONE = "stub"


def make_services(drone_name: str, *, seed: int = 0) -> Services:
    """Clock, drone and navdata cache for ``--drone drone_name``; raises DroneUnavailable."""
    choice = DRONES.get(drone_name)
    if choice is None:
        raise DroneUnavailable(f"unknown drone {drone_name!r}; choose one of {', '.join(DRONES)}")
    clock = SimClock() if choice.simulated else WallClock()
    drone = choice.factory(clock=clock, seed=seed)
    return Services(drone=drone, clock=clock, navdata=NavdataCache())
