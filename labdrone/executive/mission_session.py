"""Assembling the mission services of a run from the lab description (used by `open_session`).

`MissionSetup` is what the CLI says (instrument, inspection time, telemetry URL, tlog path,
progress); `attach_mission` builds the `MissionContext` (estimator, autopilot, trackers, the
MAVLink bridge when asked for) into the run's `MissionServices` and returns its per-tick hooks.
`mission_entries` gives the root blackboard entries the mission trees read (``{@key}``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from labdrone.behaviours.registry import MissionServices

from .mission import MissionContext, MissionOptions, progress_stream
from .video_feed import VideoFeed, video_options

__all__ = ["MissionSetup", "attach_mission", "check_instrument", "mission_entries"]


@dataclass(frozen=True)
class MissionSetup:
    """The run's mission options; None fields come from the lab description.

    Attributes
    ----------
    instrument : str or None
        Instrument to inspect (default: the lab's first).
    inspect_s : float or None
        Inspection time (s) (default: ``[mission] inspect_s``).
    mavlink_url : str or None
        Telemetry endpoint (``udpout:HOST:PORT``...); None: no telemetry unless ``tlog_path``.
    tlog_path : str or None
        Record the MAVLink traffic there (the bridge then runs, on the lab's endpoint if no URL).
    quiet : bool
        No progress line.
    video : tuple of str
        Camera video targets (`labdrone.executive.video_feed`): a ``udp://`` or ``rtp://`` stream
        and/or a recording path; empty: no video.
    student : str or None
        The student's webcam source (`labdrone.executive.student.open_student_source`: a video
        file, a synthetic-student script, ``camera:N``); None: the student is not watched.
    web : str or None
        ``[HOST:]PORT`` of the web page (`labdrone.executive.web`); the bridge then runs (the
        page's controls take its command path), on the lab's endpoint if no URL.
    """

    instrument: str | None = None
    inspect_s: float | None = None
    mavlink_url: str | None = None
    tlog_path: str | None = None
    quiet: bool = True
    video: tuple[str, ...] = ()
    student: str | None = None
    web: str | None = None


def check_instrument(lab: Any, name: object, *, where: str) -> str:
    """``name`` if the lab has an instrument of that name, else ValueError naming the lab's.

    ``where`` says who asked (``"--instrument"``, ``"--set instrument"``): a mission must not take
    off to look for an instrument the lab does not have.
    """
    names = [i.name for i in lab.instruments]
    if not isinstance(name, str) or name not in names:
        raise ValueError(f"{where}: the lab ({lab.source}) has no instrument {name!r}; "
                         f"its instruments: {', '.join(names)}")
    return name


def attach_mission(services: MissionServices, *, lab: Any, simulated: bool,
                   setup: MissionSetup) -> tuple[MissionServices, MissionContext]:
    """``services`` with the mission's services filled in, and the `MissionContext`.

    Raises ValueError when ``setup.instrument`` is not one of the lab's instruments.
    """
    instrument = lab.instruments[0].name if setup.instrument is None else check_instrument(
        lab, setup.instrument, where="--instrument")
    inspect_s = lab.mission.inspect_s if setup.inspect_s is None else float(setup.inspect_s)
    options = MissionOptions(instrument=instrument, inspect_s=inspect_s,
                             simulated=simulated,
                             progress=progress_stream(setup.quiet))
    bridge = None
    if setup.mavlink_url is not None or setup.tlog_path is not None or setup.web is not None:
        from labdrone.telemetry import BridgeOptions, MavlinkBridge, StagePolicy

        bridge = MavlinkBridge(services.clock, options=BridgeOptions(
            url=setup.mavlink_url or lab.mavlink.endpoint, source_system=lab.mavlink.system_id,
            source_component=lab.mavlink.component_id, tlog_path=setup.tlog_path,
            instrument_count=len(lab.instruments), ground_timeout_s=lab.failsafe.ground_link_timeout_s),
            policy=StagePolicy(teacher_present=lab.teacher.present))
    context = MissionContext(lab=lab, drone=services.drone, clock=services.clock, navdata=services.navdata,
                             options=options, bridge=bridge)
    video = video_options(list(setup.video), simulated=simulated)
    if video is not None:
        from labdrone.telemetry import VideoOut

        cam = lab.front_camera
        context.frame_listeners.append(VideoFeed(VideoOut(video, width=cam.width, height=cam.height), context))
    if setup.student is not None:
        from .student import StudentFeed, StudentService, StudentStateEstimator, open_student_source

        cam = lab.student.webcam
        source = open_student_source(setup.student, clock=services.clock, width=cam.width, height=cam.height)
        service = StudentService(source, StudentStateEstimator(lab), clock=services.clock, threaded=not simulated)
        context.student = StudentFeed(service, context)
    services = dataclasses.replace(services, estimator=context.estimator, autopilot=context.autopilot,
                                   telemetry=bridge, mission=context)
    return services, context


def mission_entries(context: MissionContext) -> dict[str, Any]:
    """Root blackboard entries of the mission trees, from the options and the lab description."""
    lab = context.lab
    return {
        "instrument": context.options.instrument,
        "inspect_s": context.options.inspect_s,
        "standoff_m": lab.mission.instrument_standoff_m,
        "return_altitude_m": lab.mission.return_altitude_m,
        "pad_search_altitude_m": lab.mission.pad_search_altitude_m,
        "battery_return": lab.failsafe.battery_return_fraction,
        "navdata_timeout_s": 3.0,
        "localisation_lost_s": lab.failsafe.localisation_lost_s,
        "teacher_standoff_m": lab.mission.teacher_standoff_m,
        "teacher_call_s": lab.mission.teacher_call_s,
    }
