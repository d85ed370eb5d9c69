"""The drone's node palette: the services its leaves are built with, and the registry holding them.

`MissionServices` is what the executive hands the builder when it flies a tree: the drone, the
clock, the navdata cache and the mission's services. `drone_registry` is BT.CPP's built-in nodes
(`labdrone.bt.NodeRegistry.builtin`) plus every drone leaf of `LEAVES`, refusing a leaf that asks
for a service `MissionServices` does not have.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from labdrone.bt.registry import NodeRegistry

from .navdata import NavdataCache

__all__ = ["MissionServices", "SERVICE_NAMES", "drone_registry"]


@dataclass(frozen=True)
class MissionServices:
    """What drone node factories may ask for by name. Absent services are None.

    Attributes
    ----------
    drone : Drone
        The drone flown (``labdrone.drone.interface.Drone``).
    clock : Clock
        The executive clock (``labdrone.executive.clock``).
    navdata : NavdataCache
        Navdata drained by the runner each tick.
    lab, estimator, autopilot, perception, telemetry, recorder : object or None
        Lab description, EKF, autopilot, perception services, MAVLink bridge, flight recorder.
    mission : object or None
        The mission's shared state (``labdrone.executive.mission.MissionContext``: stage,
        landmarks, perception request, ground commands), read and written by mission leaves.
    """

    drone: Any = None
    clock: Any = None
    navdata: NavdataCache | None = None
    lab: Any = None
    estimator: Any = None
    autopilot: Any = None
    perception: Any = None
    telemetry: Any = None
    recorder: Any = None
    mission: Any = None

    def get(self, name: str) -> Any:
        """The service called ``name``, or None when this run has none."""
        return getattr(self, name, None)

    def provided(self) -> tuple[str, ...]:
        """Names of the services that are present."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name) is not None)


SERVICE_NAMES: tuple[str, ...] = tuple(f.name for f in fields(MissionServices))


def drone_registry() -> NodeRegistry:
    """BT.CPP's built-in nodes and every drone leaf (`labdrone.behaviours.LEAVES`)."""
    from . import LEAVES

    registry = NodeRegistry.builtin(service_names=SERVICE_NAMES)
    for leaf in LEAVES:
        registry.register_leaf(leaf)
    return registry
