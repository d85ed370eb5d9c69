"""labdrone.executive: the program that loads a mission tree and flies it.

The CLI (`labdrone.executive.cli.main`), the tick loop (`Runner`) on a `SimClock` or
`WallClock`, sessions that open a drone and its services (`session`, `mission_session`), the
mission's shared context (`mission.MissionContext`: estimator, trackers, autopilot, telemetry),
flight records (`FlightRecord`, `mission_record`) and their report. Trees are loaded by
`labdrone.bt` with the drone's node palette (`labdrone.behaviours.drone_registry`).
"""

from .clock import Clock, SimClock, WallClock
from .record import FlightRecord, node_paths
from .runner import Hook, Runner, RunResult

__all__ = [
    "Clock",
    "SimClock",
    "WallClock",
    "FlightRecord",
    "node_paths",
    "Hook",
    "Runner",
    "RunResult",
]
