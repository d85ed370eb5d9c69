"""What a CLI command flies against: the drone factory table, the clock, services and hooks.

`DRONES` maps ``--drone`` names to factories ``f(*, clock, seed, lab) -> Drone``. The simulator
is the default (`DEFAULT_DRONE`); the stub stays available as ``--drone stub``.
Simulated drones run on a `SimClock`, the real AR.Drone on a `WallClock`. ``--drone ardrone:HOST``
names the AR.Drone's address (`split_drone`; ``labdrone run`` and ``labdrone check`` read it
alike); without it the address comes from ``LABDRONE_ARDRONE_HOST``, else 192.168.1.1.

`open_session` is the one place that assembles a run: later issues add their services (lab
description, estimator, autopilot, perception, telemetry) to the `MissionServices` it builds and their
per-tick work to ``before_tick`` / ``after_tick`` (the runner drains navdata itself). It also opens
the two sessions of a raw record (`labdrone.drone.ardrone2.recording`): the AR.Drone flown with a
``recorder`` (its clock wrapped so the executive's readings are kept), and a replay of one
(``replay``: the `ReplayDrone` on its `ReplayClock`, a real-drone session run offline).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

from labdrone.behaviours.navdata import NavdataCache
from labdrone.behaviours.registry import MissionServices

from .clock import PacedSimClock, SimClock, WallClock
from .runner import Hook

__all__ = ["DRONES", "DEFAULT_DRONE", "DroneChoice", "DroneUnavailable", "Session", "open_session", "split_drone"]


class DroneUnavailable(RuntimeError):
    """The asked drone cannot be built: a missing module or class, or a bad lab description."""


def _stub(*, clock: Any, seed: int, lab: Any) -> Any:
    from labdrone.drone.stub import StubDrone

    return StubDrone()  # scripted and deterministic: the seed has nothing to draw


def _lookup(module: str, name: str) -> Any:
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise DroneUnavailable(f"{module}.{name} is not available in this installation ({exc})") from None


def _sim(*, clock: Any, seed: int, lab: Any) -> Any:
    return _lookup("labdrone.drone.sim", "SimDrone")(lab, seed=seed, t0=clock.now())


def _ardrone(*, clock: Any, seed: int, lab: Any, recorder: Any = None, host: str | None = None) -> Any:
    """The AR.Drone client on the link of the environment (`ArDroneLink.from_environment`), at
    ``host`` if given; a host that does not resolve is refused before any socket opens."""
    link_class = _lookup("labdrone.drone.ardrone2.link", "ArDroneLink")
    resolve_host = _lookup("labdrone.drone.ardrone2.link", "resolve_host")
    try:
        link = link_class.from_environment()
        if host is not None:
            link = replace(link, host=host)
        resolve_host(link.host)
    except ValueError as exc:
        raise DroneUnavailable(f"ardrone: {exc}") from None
    return _lookup("labdrone.drone.ardrone2", "ArDroneClient")(clock=clock, lab=lab, link=link, recorder=recorder)


def _replay_choice(record: Any) -> DroneChoice:
    """The replay of a raw record: a real-drone session (wall-time behaviour, no stepping) on the
    record's clock."""
    def factory(*, clock: Any, seed: int, lab: Any) -> Any:
        return _lookup("labdrone.drone.ardrone2.replay", "ReplayDrone")(record, clock)

    return DroneChoice(factory, simulated=False, needs_lab=True)


@dataclass(frozen=True)
class DroneChoice:
    """A ``--drone`` option: its factory, whether it runs on simulated time, whether it needs
    the lab description."""

    factory: Callable[..., Any]
    simulated: bool
    needs_lab: bool


DRONES: Mapping[str, DroneChoice] = MappingProxyType({
    "stub": DroneChoice(_stub, simulated=True, needs_lab=False),
    "sim": DroneChoice(_sim, simulated=True, needs_lab=True),
    "ardrone": DroneChoice(_ardrone, simulated=False, needs_lab=True),
})
DEFAULT_DRONE = "sim"


def split_drone(text: str) -> tuple[str, str | None]:
    """``--drone`` as written, ``NAME`` or ``ardrone:HOST``: (name, host or None).

    Raises
    ------
    ValueError
        An unknown name, a host given to a drone other than ardrone, or a HOST that is neither an
        IPv4 address nor a host name; the message says what was expected.
    """
    name, sep, host = text.partition(":")
    if name not in DRONES:
        raise ValueError(f"unknown drone {name!r}; choose one of {', '.join(DRONES)} (ardrone:HOST for an "
                         f"AR.Drone at HOST)")
    if not sep:
        return name, None
    if name != "ardrone":
        raise ValueError(f"{text!r}: only the ardrone drone takes a host (ardrone:HOST); {name} runs in this process")
    from labdrone.drone.ardrone2.link import check_host

    try:
        return name, check_host(host)
    except ValueError as exc:
        raise ValueError(f"{text!r}: HOST: {exc}") from None


@dataclass
class Session:
    """MissionServices and per-tick hooks of one run; `close` releases what was opened."""

    services: MissionServices
    simulated: bool
    before_tick: list[Hook] = field(default_factory=list)
    after_tick: list[Hook] = field(default_factory=list)

    def close(self) -> None:
        """Close the outputs (camera video, telemetry) and the drone link (it does not land: the
        runner's shutdown does that)."""
        mission = self.services.mission
        for listener in getattr(mission, "frame_listeners", ()):
            close = getattr(listener, "close", None)
            if close is not None:
                close()
        student = getattr(mission, "student", None)
        if student is not None:
            student.service.close()
        teacher = getattr(mission, "teacher", None)
        if teacher is not None:
            teacher.close()
        if self.services.telemetry is not None:
            self.services.telemetry.close()
        if self.services.drone is not None:
            self.services.drone.close()


def open_session(drone_name: str, *, seed: int = 0, lab_path: str | None = None, mission: Any = None,
                 realtime: bool = False, recorder: Any = None, replay: Any = None) -> Session:
    """Clock, drone, navdata cache and lab description for ``--drone drone_name`` (a `DRONES`
    name, or ``ardrone:HOST``: `split_drone`).

    With a lab description the mission services are attached too (``labdrone.executive.
    mission_session``: estimator, autopilot, trackers, telemetry; ``mission`` is its
    `MissionSetup`, default: the lab's) and their per-tick hooks.

    The lab description (``lab_path``, default the shipped ``trees/lab.toml``) is read when the
    drone needs it or when a path is given. ``realtime`` paces a simulated drone to the wall clock
    (`PacedSimClock`), for runs a ground station watches; the real drone always runs on wall time.
    ``recorder`` (a `RawRecorder`, ``ardrone`` only) keeps the raw record of the flight; ``replay``
    (a loaded `DroneRecord`; ``drone_name`` is then only its label) flies that record again.

    Raises
    ------
    DroneUnavailable
        Unknown name, a drone this installation cannot build, or an invalid lab description.
    """
    host = None
    if replay is None:
        try:
            name, host = split_drone(drone_name)
        except ValueError as exc:
            raise DroneUnavailable(str(exc)) from None
        choice = DRONES[name]
    else:
        choice = _replay_choice(replay)
    if recorder is not None and choice.factory is not _ardrone:
        raise DroneUnavailable(f"a raw record is kept for the ardrone drone only; got {drone_name!r}")
    lab = None
    if choice.needs_lab or lab_path is not None:
        from labdrone.lab import LabConfigError, default_lab_path, load_lab

        try:
            lab = load_lab(lab_path if lab_path is not None else default_lab_path())
        except LabConfigError as exc:
            raise DroneUnavailable(f"lab description: {exc}") from None
    clock: Any
    if replay is not None:
        clock = _lookup("labdrone.drone.ardrone2.replay", "ReplayClock")(replay.segments)
    elif not choice.simulated:
        clock = WallClock() if recorder is None else recorder.wrap_clock(WallClock())
    else:
        clock = PacedSimClock() if realtime else SimClock()
    extra: dict[str, Any] = {} if recorder is None else {"recorder": recorder}
    if host is not None:
        extra["host"] = host
    drone = choice.factory(clock=clock, seed=seed, lab=lab, **extra)
    services = MissionServices(drone=drone, clock=clock, navdata=NavdataCache(), lab=lab)
    if lab is None:
        return Session(services, choice.simulated)
    from labdrone.lab import LabConfigError

    from .mission_session import MissionSetup, attach_mission
    from .teacher import attach_teacher

    try:
        services, context = attach_mission(services, lab=lab, simulated=choice.simulated,
                                           setup=mission if mission is not None else MissionSetup())
        attach_teacher(context)  # the interventions and the teacher call (thesis §4.7): MissionContext.teacher
    except (ValueError, LabConfigError, OSError) as exc:
        drone.close()
        raise DroneUnavailable(f"mission services: {exc}") from None
    before: list[Hook] = [context.before_tick]
    if context.student is not None:
        before.append(context.student)  # after the mission's hook: the tree then sees this tick's state
    if services.telemetry is not None:
        # The ground's emergency stop cuts the motors before anything else runs, tree or not.
        from .runner import GroundKill

        before.insert(0, GroundKill(services.telemetry, drone, services.navdata))
    return Session(services, choice.simulated, before_tick=before, after_tick=[context.after_tick])
