"""`GroundTruth`: what really happened in a simulated flight, recorded beside what the executive saw.

The simulator appends the true state every step, every frame it took (with its true camera pose),
every navdata packet and visual pose it sent (with its fate: delivered or lost), the commands as
the drone applied them, and events (take-off, kicks, collisions, SLAM re-initialisations). Tests
and the flight record read it from ``SimDrone.truth``; the executive and the behaviours are never
handed it (they see only the `Drone` interface).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import CameraId, Command, ControlState, NavdataSample, VisualPose

from .dynamics import PlantState

__all__ = ["TruthSample", "TruthEvent", "FrameRecord", "GroundTruth"]


@dataclass(frozen=True, eq=False)
class TruthSample:
    """The true state at time ``t`` (s): world position (3,) m, velocity (3,) m/s, angles rad."""

    t: float
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    roll: float
    pitch: float
    yaw: float
    yaw_rate: float
    control_state: ControlState
    battery: float


@dataclass(frozen=True)
class TruthEvent:
    """Something that happened at ``t`` (s): ``kind`` ("takeoff", "kick", "collision", ...)."""

    t: float
    kind: str
    detail: str = ""


@dataclass(frozen=True, eq=False)
class FrameRecord:
    """A frame the camera took: capture/arrival time (arrival None if dropped), true pose."""

    t_capture: float
    t_received: float | None
    camera: CameraId
    seq: int
    camera_to_world: NDArray[np.float64]


class GroundTruth:
    """Append-only record of a simulated flight (see the module docstring)."""

    def __init__(self) -> None:
        self._t: list[float] = []
        self._x: list[tuple[float, ...]] = []
        self._cs: list[int] = []
        self._battery: list[float] = []
        self.events: list[TruthEvent] = []
        self.frames: list[FrameRecord] = []
        self.navdata_sent: list[tuple[NavdataSample, bool]] = []  # (sample, delivered)
        self.visual_poses_sent: list[tuple[VisualPose, float]] = []  # (pose, arrival time)
        self.commands_applied: list[tuple[float, Command]] = []
        self.slam_maps: list = []  # SlamMap objects, set by the simulator

    def record_state(self, s: PlantState, control_state: ControlState, battery: float) -> None:
        self._t.append(s.t)
        p, v = s.position, s.velocity
        self._x.append((p[0], p[1], p[2], v[0], v[1], v[2], s.roll, s.pitch, s.yaw, s.yaw_rate))
        self._cs.append(int(control_state))
        self._battery.append(battery)

    def record_event(self, t: float, kind: str, detail: str = "") -> None:
        self.events.append(TruthEvent(t, kind, detail))

    # -- reading -------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._t)

    @property
    def t(self) -> NDArray[np.float64]:
        """Times (N,) of the state records (s)."""
        return np.asarray(self._t)

    @property
    def states(self) -> NDArray[np.float64]:
        """(N, 10): x, y, z, vx, vy, vz (world, m, m/s), roll, pitch, yaw, yaw_rate (rad, rad/s),
        the layout of `labdrone.estimation.state.STATE_NAMES`."""
        return np.asarray(self._x, dtype=float).reshape(-1, 10)

    @property
    def control_states(self) -> list[ControlState]:
        return [ControlState(c) for c in self._cs]

    @property
    def battery(self) -> NDArray[np.float64]:
        return np.asarray(self._battery)

    def at(self, t: float) -> TruthSample:
        """The true state at ``t`` (s): linear between records (yaw the short way), discrete
        values from the record at or before ``t``."""
        times = self._t
        if not times:
            raise ValueError("GroundTruth.at: nothing recorded yet")
        i = bisect.bisect_right(times, t) - 1
        i = min(max(i, 0), len(times) - 1)
        x = np.asarray(self._x[i], dtype=float)
        if i + 1 < len(times) and times[i] <= t:
            s = (t - times[i]) / (times[i + 1] - times[i])
            x1 = np.asarray(self._x[i + 1], dtype=float)
            d = x1 - x
            d[8] = (d[8] + np.pi) % (2 * np.pi) - np.pi
            x = x + s * d
        return TruthSample(t=t, position=x[0:3], velocity=x[3:6], roll=float(x[6]), pitch=float(x[7]),
                           yaw=float(x[8]), yaw_rate=float(x[9]), control_state=ControlState(self._cs[i]),
                           battery=float(self._battery[i]))

    def events_of(self, kind: str) -> list[TruthEvent]:
        """The events of one kind, in time order."""
        return [e for e in self.events if e.kind == kind]

    def as_arrays(self) -> dict[str, NDArray]:
        """Everything as plain arrays, e.g. for ``numpy.savez`` in a flight record.

        Keys: ``t`` (N,), ``state`` (N, 10) (see `states`), ``control_state`` (N,), ``battery``
        (N,); ``frame_t_capture``/``frame_t_received`` (F,) (NaN if dropped), ``frame_seq`` (F,),
        ``frame_camera`` (F,) ("front"/"bottom"), ``frame_camera_to_world`` (F, 4, 4);
        ``event_t`` (E,), ``event_kind``/``event_detail`` (E,) strings.
        """
        frames = self.frames
        return {
            "t": self.t,
            "state": self.states,
            "control_state": np.asarray(self._cs, dtype=np.int16),
            "battery": self.battery,
            "frame_t_capture": np.array([f.t_capture for f in frames]),
            "frame_t_received": np.array([np.nan if f.t_received is None else f.t_received for f in frames]),
            "frame_seq": np.array([f.seq for f in frames], dtype=np.int64),
            "frame_camera": np.array([f.camera.value for f in frames], dtype=str),
            "frame_camera_to_world": np.array([f.camera_to_world for f in frames]).reshape(-1, 4, 4),
            "event_t": np.array([e.t for e in self.events]),
            "event_kind": np.array([e.kind for e in self.events], dtype=str),
            "event_detail": np.array([e.detail for e in self.events], dtype=str),
        }
