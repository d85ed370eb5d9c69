"""Fly a `SimDrone` on its true state and collect its camera frames with their truth.

For perception tests and benchmarks that want frames as the mission gets them (the simulator's
whole camera pipeline: rolling shutter, blur, exposure drift, noise, corrupted slices, drops,
fetched with ``latest_frame()``) together with what each frame really saw:

- `stream_frames`: steps a drone at the executive's tick, sends a command each tick and yields
  every fetched frame with its `FrameRecord` (the camera pose at exposure, ``drone.truth.frames``);
- `hold_in_front`: the drone holding a stand-off in front of an instrument panel, optionally
  yawing sinusoidally, and the frames it fetched as `CapturedFrame`s (frame, true
  ``camera_to_object``, true camera angular rate);
- `truth_pilot`: the PD position/yaw controller on the true state that flies it (it stands in for
  the autopilot; the perception under test never sees the truth);
- `true_camera_rate`: the camera's true angular velocity (what a gyro would give), by a central
  difference of the true attitude.

The truth is read from ``SimDrone.truth``; this module is for tests and benchmarks only, the
executive never imports it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import CameraId, Command, Frame
from labdrone.geometry import invert_transform, pose_to_transform
from labdrone.lab import HomeConfig, LabConfig

from .drone import SimDrone
from .truth import FrameRecord, GroundTruth, TruthSample

__all__ = ["TICK_S", "CapturedFrame", "HoldFlight", "stream_frames", "hold_in_front", "truth_pilot",
           "true_camera_rate"]

TICK_S = 1.0 / 30.0
"""The executive's tick (s): how often `stream_frames` steps the drone, commands it and fetches a frame."""

_POSITION_GAIN = 1.2  # tilt command per m of horizontal error (body axes)
_VELOCITY_GAIN = 1.5  # tilt command per m/s of horizontal velocity (damping)
_CLIMB_GAIN = 1.5  # gaz per m of height error
_YAW_GAIN = 1.5  # yaw command per rad of heading error
_COMMAND_LIMIT = 0.5  # |roll|, |pitch|, |gaz|, |yaw| commands at most (of the firmware's full range)


@dataclasses.dataclass(frozen=True, eq=False)
class CapturedFrame:
    """A frame a simulated drone fetched and what it really saw.

    Attributes
    ----------
    frame : Frame
        The frame as ``latest_frame()`` gave it.
    camera_to_object : ndarray, shape (4, 4)
        True pose of the camera (OpenCV frame) in the object's plane frame at exposure.
    camera_rate : ndarray, shape (3,)
        True angular velocity of the camera at exposure (rad/s, camera frame), as a gyro would give it.
    """

    frame: Frame
    camera_to_object: NDArray[np.float64]
    camera_rate: NDArray[np.float64]


@dataclasses.dataclass(frozen=True, eq=False)
class HoldFlight:
    """A `hold_in_front` flight: the lab as flown (home moved to the stand-off), the drone (its
    ``truth`` covers the flight) and the frames kept, in order."""

    lab: LabConfig
    drone: SimDrone
    frames: tuple[CapturedFrame, ...]


def truth_pilot(state: TruthSample, target: NDArray[np.float64], yaw_target: float) -> Command:
    """A PD position/yaw controller on the true state (stands in for the autopilot in tests).

    Parameters
    ----------
    state : TruthSample
        The true state (``drone.truth.at(t)``).
    target : ndarray, shape (3,)
        Where to hold (m, world).
    yaw_target : float
        Heading to hold (rad, world, positive = left of +x).

    Returns
    -------
    Command
        Tilt, climb and yaw commands, each clipped to +-0.5: the horizontal error and velocity are
        taken in the body axes (FLU); positive pitch accelerates +x, positive roll accelerates -y,
        positive yaw turns left (`labdrone.geometry`).
    """
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    e = target - state.position
    ex, ey = c * e[0] + s * e[1], -s * e[0] + c * e[1]  # world -> body (FLU), horizontal
    vx, vy = c * state.velocity[0] + s * state.velocity[1], -s * state.velocity[0] + c * state.velocity[1]

    def clip(v: float) -> float:
        return float(max(-_COMMAND_LIMIT, min(_COMMAND_LIMIT, v)))

    return Command(roll=clip(-(_POSITION_GAIN * ey - _VELOCITY_GAIN * vy)),
                   pitch=clip(_POSITION_GAIN * ex - _VELOCITY_GAIN * vx),
                   gaz=clip(_CLIMB_GAIN * e[2]),
                   yaw=clip(_YAW_GAIN * math.remainder(yaw_target - state.yaw, 2 * math.pi)))


def true_camera_rate(truth: GroundTruth, camera_to_body: NDArray[np.float64], t: float, *,
                     dt: float = 0.0025) -> NDArray[np.float64]:
    """The camera's true angular velocity at ``t`` (s): a central difference of the attitude.

    Parameters
    ----------
    truth : GroundTruth
        The flight's truth; it must cover ``t - dt .. t + dt`` (read it after the flight).
    camera_to_body : ndarray, shape (4, 4)
        The camera's mounting (``lab.front_camera.camera_to_body``).
    t : float
        When (s), e.g. a frame's ``t_capture``.
    dt : float
        Half the differencing interval (s); the default is half a 200 Hz physics step.

    Returns
    -------
    ndarray, shape (3,)
        rad/s in the camera frame: log(R(t-dt)^T R(t+dt)) / (2 dt).
    """
    def camera_to_world(tt: float) -> NDArray[np.float64]:
        s = truth.at(tt)
        return pose_to_transform(s.position, s.roll, s.pitch, s.yaw) @ camera_to_body

    a, b = camera_to_world(t - dt), camera_to_world(t + dt)
    return cv2.Rodrigues(a[:3, :3].T @ b[:3, :3])[0].ravel() / (2 * dt)


def stream_frames(drone: SimDrone, command: Callable[[float], Command], *, tick_s: float = TICK_S,
                  camera: CameraId | None = None,
                  t_start: float = 0.0) -> Iterator[tuple[float, Frame, FrameRecord]]:
    """Step ``drone`` tick by tick and yield each frame it fetched with its truth, endlessly.

    Each tick, as the executive does: ``step_to(t)``, ``send(command(t))``, ``latest_frame()``
    (every tick, so the camera pipeline develops every frame whether or not the caller keeps it).
    The caller takes off before and stops by leaving the loop.

    Parameters
    ----------
    drone : SimDrone
        The drone, its clock at ``t_start``.
    command : callable
        ``command(t)``: the command to send at tick time ``t`` (s), after the step to ``t`` (it may
        read ``drone.truth.at(t)``).
    tick_s : float
        Tick period (s).
    camera : CameraId or None
        Yield only this camera's frames (None: all).
    t_start : float
        The drone's current time (s); the first tick is at ``t_start + tick_s``.

    Yields
    ------
    (t, frame, record) : (float, Frame, FrameRecord)
        The tick time (s), the fetched frame and the simulator's record of it (``camera_to_world``
        at exposure).

    Raises
    ------
    ValueError
        If ``tick_s`` is not a positive finite number.
    RuntimeError
        If a fetched frame has no record in ``drone.truth.frames`` (the simulator records every
        frame it takes before it can arrive).
    """
    if not (math.isfinite(tick_s) and tick_s > 0.0):
        raise ValueError(f"stream_frames: tick_s must be a positive finite period (s); got {tick_s!r}")
    records: dict[tuple[CameraId, int], FrameRecord] = {}
    n_read = 0
    t = t_start
    while True:
        t += tick_s  # accumulated, as a tick loop keeps its clock
        drone.step_to(t)
        drone.send(command(t))
        frame = drone.latest_frame()
        if frame is None or (camera is not None and frame.camera is not camera):
            continue
        key = (frame.camera, frame.seq)
        if key not in records:
            taken = drone.truth.frames
            records.update(((r.camera, r.seq), r) for r in taken[n_read:])
            n_read = len(taken)
        if key not in records:
            raise RuntimeError(f"stream_frames: frame {frame.seq} of the {frame.camera.name} camera fetched at "
                               f"t={t:.3f} s has no record in drone.truth.frames ({n_read} records)")
        yield t, frame, records[key]



def hold_in_front(lab: LabConfig, instrument: str, *, seed: int, distance: float, n_frames: int,
                  above: float = 0.05, yaw_amplitude_deg: float = 0.0, yaw_period_s: float = 3.0,
                  pilot_after_s: float = 3.0, settle_s: float = 6.0, tick_s: float = TICK_S) -> HoldFlight:
    """Fly a `SimDrone` holding a stand-off in front of an instrument; keep its front-camera frames.

    The drone starts on the floor ``distance`` m in front of the panel centre (along the panel's
    outward normal at t = 0), facing it; it takes off, hovers on the firmware until
    ``pilot_after_s``, then `truth_pilot` holds it there ``above`` m higher than the panel centre.
    From ``settle_s`` on, the heading target swings by ``yaw_amplitude_deg * sin(2 pi (t -
    settle_s) / yaw_period_s)`` (12 deg at 3 s: up to 25 deg/s) and the front-camera frames fetched
    are kept until there are ``n_frames``.

    Parameters
    ----------
    lab : LabConfig
        The lab; its ``home`` is replaced by the stand-off.
    instrument : str
        Name of the instrument to face (``lab.instrument(name)``).
    seed : int
        The simulator's seed.
    distance : float
        Stand-off of the body centre from the panel centre (m, horizontal; the camera is its
        ``camera_to_body`` lever arm nearer).
    n_frames : int
        How many front-camera frames to keep (>= 1).
    above : float
        Hold height above the panel centre (m).
    yaw_amplitude_deg, yaw_period_s : float
        The heading swing (deg, 0: none) and its period (s).
    pilot_after_s, settle_s : float
        When the pilot takes over from the take-off hover, and when frames start being kept (s).
    tick_s : float
        Tick period (s).

    Returns
    -------
    HoldFlight
        The lab as flown, the drone (its truth covers the flight) and the `CapturedFrame`s, the
        truth ``camera_to_object`` taken with the panel's pose at each frame's exposure.

    Raises
    ------
    ValueError
        If ``distance`` or ``yaw_period_s`` is not positive, ``n_frames`` < 1, or the panel faces
        straight up or down (no horizontal stand-off direction).
    """
    if not distance > 0.0:
        raise ValueError(f"hold_in_front: distance must be > 0 m; got {distance!r}")
    if not yaw_period_s > 0.0:
        raise ValueError(f"hold_in_front: yaw_period_s must be > 0 s; got {yaw_period_s!r}")
    if n_frames < 1:
        raise ValueError(f"hold_in_front: n_frames must be >= 1; got {n_frames!r}")
    panel = lab.instrument(instrument)
    object_to_world = panel.plane_to_world(0.0)
    outward = -object_to_world[:2, 2]  # the plane's z is the inward normal
    norm = float(np.hypot(*outward))
    if norm < 1e-6:
        raise ValueError(f"hold_in_front: the panel of {instrument!r} faces straight up or down; "
                         "expected a panel with a horizontal outward normal")
    outward /= norm
    centre = object_to_world[:3, 3]
    home = (float(centre[0] + distance * outward[0]), float(centre[1] + distance * outward[1]))
    home_yaw = math.atan2(-outward[1], -outward[0])  # looking at the panel
    lab = dataclasses.replace(lab, home=HomeConfig(home, math.degrees(home_yaw)))
    drone = SimDrone(lab, seed=seed)
    target = np.array([home[0], home[1], centre[2] + above])
    amplitude = math.radians(yaw_amplitude_deg)

    def command(t: float) -> Command:
        if t <= pilot_after_s:
            return Command.hover_command()
        swing = amplitude * math.sin(2 * math.pi * max(0.0, t - settle_s) / yaw_period_s)
        return truth_pilot(drone.truth.at(t), target, home_yaw + swing)

    drone.takeoff()
    kept: list[tuple[Frame, FrameRecord]] = []
    for t, frame, record in stream_frames(drone, command, tick_s=tick_s, camera=CameraId.FRONT):
        if t > settle_s:
            kept.append((frame, record))
            if len(kept) == n_frames:
                break
    camera_to_body = lab.front_camera.camera_to_body
    frames = tuple(
        CapturedFrame(frame, invert_transform(panel.plane_to_world(frame.t_capture)) @ record.camera_to_world,
                      true_camera_rate(drone.truth, camera_to_body, frame.t_capture))
        for frame, record in kept)
    return HoldFlight(lab, drone, frames)
