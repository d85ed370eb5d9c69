"""`GroundTruth`: what really happened in a simulated flight, recorded beside what the executive saw.

The simulator appends the true state every step, every frame it took (with its true camera pose),
every navdata packet and visual pose it sent (with its fate: delivered or lost), the commands as
the drone applied them, and events (take-off, kicks, collisions, SLAM re-initialisations). Tests
and the executive's flight record (``labdrone.executive.mission_record``) read it from
``SimDrone.truth``; behaviours are never handed it (they see only the `Drone` interface), so
nothing a mission decides can lean on the truth.

Storage is compact: growable numpy columns (+25 % capacity when full, amortised O(1)), not
objects: per 5 ms step the state (10 float64), time, control state and battery (~100 bytes);
per navdata packet (t_capture, t_received, seq, delivered); per frame (times, camera, seq, the
4x4 true pose), never an image; per SLAM pose and applied command their numbers. A 15 min flight
holds ~25 MB instead of ~95 MB of objects. `frames`, `navdata_sent`, `visual_poses_sent` and
`commands_applied` are read-only sequence views that build their records on access.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labdrone.drone.types import CameraId, Command, ControlState, NavdataSample, VisualPose

from .dynamics import PlantState

__all__ = ["TruthSample", "TruthEvent", "FrameRecord", "NavdataRecord", "GroundTruth"]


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


@dataclass(frozen=True)
class NavdataRecord:
    """A navdata packet the drone sent: capture time, arrival time (None if lost), sequence number."""

    t_capture: float
    t_received: float | None
    seq: int


_CAMERAS = (CameraId.FRONT, CameraId.BOTTOM)


class _Columns:
    """Named numpy columns that grow by a quarter when full (amortised O(1) appends, at most 25 %
    spare capacity); ``view(name)`` is the filled part (no copy)."""

    def __init__(self, spec: dict[str, tuple[tuple[int, ...], type]], capacity: int = 1024) -> None:
        self._spec = spec
        self._n = 0
        self._data = {k: np.empty((capacity, *shape), dtype=dt) for k, (shape, dt) in spec.items()}

    def __len__(self) -> int:
        return self._n

    def append(self, **row) -> None:
        n = self._n
        if n == len(next(iter(self._data.values()))):
            for k, a in self._data.items():
                grown = np.empty((len(a) + max(len(a) // 4, 1), *a.shape[1:]), dtype=a.dtype)
                grown[:n] = a[:n]
                self._data[k] = grown
        for k, v in row.items():
            self._data[k][n] = v
        self._n = n + 1

    def view(self, name: str) -> NDArray:
        v = self._data[name][:self._n]
        v.flags.writeable = False
        return v

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self._data.values())


class _RecordView(Sequence):
    """A read-only sequence over `_Columns` whose items ``build(i)`` makes on access."""

    def __init__(self, cols: _Columns, build, what: str) -> None:
        self._cols, self._build, self._what = cols, build, what

    def __len__(self) -> int:
        return len(self._cols)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self._build(k) for k in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"GroundTruth.{self._what}: index {i} out of range for {n} records")
        return self._build(i % n)

    def __iter__(self):
        return (self._build(i) for i in range(len(self)))


class GroundTruth:
    """Append-only, compact record of a simulated flight (see the module docstring)."""

    def __init__(self) -> None:
        self._states = _Columns({"t": ((), np.float64), "x": ((10,), np.float64), "cs": ((), np.int8),
                                 "battery": ((), np.float64)}, capacity=4096)
        self._navdata = _Columns({"t_capture": ((), np.float64), "t_received": ((), np.float64),
                                  "seq": ((), np.int64), "delivered": ((), np.bool_)}, capacity=4096)
        self._frames = _Columns({"t_capture": ((), np.float64), "t_received": ((), np.float64),
                                 "camera": ((), np.int8), "seq": ((), np.int64),
                                 "camera_to_world": ((4, 4), np.float64)}, capacity=512)
        self._poses = _Columns({"t_capture": ((), np.float64), "arrival": ((), np.float64),
                                "position_map": ((3,), np.float64), "camera_to_map": ((3, 3), np.float64),
                                "tracking": ((), np.bool_), "quality": ((), np.float64), "map_id": ((), np.int32),
                                "source": ((), np.int8)}, capacity=512)
        self._pose_sources: list[str] = []
        self._commands = _Columns({"t": ((), np.float64), "rpgy": ((4,), np.float64), "hover": ((), np.bool_)},
                                  capacity=512)
        self.events: list[TruthEvent] = []
        self.slam_maps: list = []  # SlamMap objects, set by the simulator

    # -- recording (the simulator) ------------------------------------------------------------

    def record_state(self, s: PlantState, control_state: ControlState, battery: float) -> None:
        p, v = s.position, s.velocity
        self._states.append(t=s.t, x=(p[0], p[1], p[2], v[0], v[1], v[2], s.roll, s.pitch, s.yaw, s.yaw_rate),
                            cs=int(control_state), battery=battery)

    def record_navdata(self, sample: NavdataSample, delivered: bool) -> None:
        """A navdata packet sent (``sample.t_received`` is its arrival time if delivered)."""
        self._navdata.append(t_capture=sample.t_capture, t_received=sample.t_received if delivered else np.nan,
                             seq=sample.seq, delivered=bool(delivered))

    def record_frame(self, t_capture: float, t_received: float | None, camera: CameraId, seq: int,
                     camera_to_world: NDArray[np.float64]) -> None:
        """A frame taken: capture time, arrival (None: dropped), camera, sequence, true pose (4, 4)."""
        self._frames.append(t_capture=t_capture, t_received=np.nan if t_received is None else t_received,
                            camera=_CAMERAS.index(camera), seq=seq, camera_to_world=camera_to_world)

    def record_visual_pose(self, pose: VisualPose, arrival: float) -> None:
        """A pose the SLAM sensor model sent, arriving at ``arrival`` (s)."""
        if pose.source not in self._pose_sources:
            self._pose_sources.append(pose.source)
        self._poses.append(t_capture=pose.t_capture, arrival=arrival, position_map=pose.position_map,
                           camera_to_map=pose.camera_to_map, tracking=pose.tracking, quality=pose.quality,
                           map_id=pose.map_id, source=self._pose_sources.index(pose.source))

    def record_command(self, t: float, command: Command) -> None:
        """A PCMD as the drone applied it at ``t`` (s)."""
        self._commands.append(t=t, rpgy=(command.roll, command.pitch, command.gaz, command.yaw), hover=command.hover)

    def record_event(self, t: float, kind: str, detail: str = "") -> None:
        self.events.append(TruthEvent(t, kind, detail))

    # -- reading -------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._states)

    @property
    def nbytes(self) -> int:
        """Bytes held by the numpy columns (states, navdata, frames, poses, commands; spare capacity included)."""
        return sum(c.nbytes for c in (self._states, self._navdata, self._frames, self._poses, self._commands))

    @property
    def t(self) -> NDArray[np.float64]:
        """Times (N,) of the state records (s); a read-only view."""
        return self._states.view("t")

    @property
    def states(self) -> NDArray[np.float64]:
        """(N, 10): x, y, z, vx, vy, vz (world, m, m/s), roll, pitch, yaw, yaw_rate (rad, rad/s),
        the layout of `labdrone.estimation.state.STATE_NAMES`; a read-only view."""
        return self._states.view("x")

    @property
    def control_states(self) -> list[ControlState]:
        return [ControlState(c) for c in self._states.view("cs")]

    @property
    def control_state_codes(self) -> NDArray[np.int8]:
        """(N,) ``int(ControlState)`` of every state record (cheaper than `control_states`)."""
        return self._states.view("cs")

    @property
    def battery(self) -> NDArray[np.float64]:
        return self._states.view("battery")

    @property
    def frames(self) -> Sequence[FrameRecord]:
        """Every frame taken, in order (`FrameRecord`s built on access)."""
        return _RecordView(self._frames, self._frame, "frames")

    @property
    def navdata_sent(self) -> Sequence[tuple[NavdataRecord, bool]]:
        """Every navdata packet sent, in order: (`NavdataRecord`, delivered)."""
        return _RecordView(self._navdata, self._navdata_record, "navdata_sent")

    @property
    def visual_poses_sent(self) -> Sequence[tuple[VisualPose, float]]:
        """Every SLAM-sensor pose sent, in order: (`VisualPose`, arrival time (s))."""
        return _RecordView(self._poses, self._pose, "visual_poses_sent")

    @property
    def commands_applied(self) -> Sequence[tuple[float, Command]]:
        """Every PCMD the drone applied, in order: (time (s), `Command`)."""
        return _RecordView(self._commands, self._command, "commands_applied")

    def _frame(self, i: int) -> FrameRecord:
        c = self._frames
        rx = float(c.view("t_received")[i])
        return FrameRecord(float(c.view("t_capture")[i]), None if np.isnan(rx) else rx,
                           _CAMERAS[int(c.view("camera")[i])], int(c.view("seq")[i]),
                           np.array(c.view("camera_to_world")[i]))

    def _navdata_record(self, i: int) -> tuple[NavdataRecord, bool]:
        c = self._navdata
        rx = float(c.view("t_received")[i])
        return (NavdataRecord(float(c.view("t_capture")[i]), None if np.isnan(rx) else rx, int(c.view("seq")[i])),
                bool(c.view("delivered")[i]))

    def _pose(self, i: int) -> tuple[VisualPose, float]:
        c = self._poses
        pose = VisualPose(t_capture=float(c.view("t_capture")[i]), position_map=np.array(c.view("position_map")[i]),
                          camera_to_map=np.array(c.view("camera_to_map")[i]), tracking=bool(c.view("tracking")[i]),
                          quality=float(c.view("quality")[i]), source=self._pose_sources[int(c.view("source")[i])],
                          map_id=int(c.view("map_id")[i]))
        return pose, float(c.view("arrival")[i])

    def _command(self, i: int) -> tuple[float, Command]:
        c = self._commands
        r, p, g, y = (float(v) for v in c.view("rpgy")[i])
        return float(c.view("t")[i]), Command(roll=r, pitch=p, gaz=g, yaw=y, hover=bool(c.view("hover")[i]))

    def at(self, t: float) -> TruthSample:
        """The true state at ``t`` (s): linear between records (yaw the short way), discrete
        values from the record at or before ``t``; held at the first/last record outside them."""
        times = self.t
        if len(times) == 0:
            raise ValueError("GroundTruth.at: nothing recorded yet")
        i = int(np.searchsorted(times, t, side="right")) - 1
        i = min(max(i, 0), len(times) - 1)
        states = self.states
        x = np.array(states[i], dtype=float)
        if i + 1 < len(times) and times[i] <= t:
            s = (t - times[i]) / (times[i + 1] - times[i])
            d = states[i + 1] - x
            d[8] = (d[8] + np.pi) % (2 * np.pi) - np.pi
            x = x + s * d
        return TruthSample(t=t, position=x[0:3], velocity=x[3:6], roll=float(x[6]), pitch=float(x[7]),
                           yaw=float(x[8]), yaw_rate=float(x[9]), control_state=ControlState(int(self._states.view("cs")[i])),
                           battery=float(self.battery[i]))

    def events_of(self, kind: str) -> list[TruthEvent]:
        """The events of one kind, in time order."""
        return [e for e in self.events if e.kind == kind]

    def as_arrays(self) -> dict[str, NDArray]:
        """Everything as plain arrays, e.g. for ``numpy.savez`` in a flight record.

        Keys: ``t`` (N,), ``state`` (N, 10) (see `states`), ``control_state`` (N,), ``battery``
        (N,); ``frame_t_capture``/``frame_t_received`` (F,) (NaN if dropped), ``frame_seq`` (F,),
        ``frame_camera`` (F,) ("front"/"bottom"), ``frame_camera_to_world`` (F, 4, 4);
        ``navdata_t_capture``/``navdata_t_received`` (M,) (NaN if lost), ``navdata_seq`` (M,),
        ``navdata_delivered`` (M,); ``event_t`` (E,), ``event_kind``/``event_detail`` (E,) strings.
        """
        f, n = self._frames, self._navdata
        cams = np.array([c.value for c in _CAMERAS], dtype=str)
        return {
            "t": np.array(self.t),
            "state": np.array(self.states).reshape(-1, 10),
            "control_state": np.array(self._states.view("cs"), dtype=np.int16),
            "battery": np.array(self.battery),
            "frame_t_capture": np.array(f.view("t_capture")),
            "frame_t_received": np.array(f.view("t_received")),
            "frame_seq": np.array(f.view("seq")),
            "frame_camera": cams[f.view("camera").astype(np.intp)] if len(f) else np.array([], dtype=str),
            "frame_camera_to_world": np.array(f.view("camera_to_world")).reshape(-1, 4, 4),
            "navdata_t_capture": np.array(n.view("t_capture")),
            "navdata_t_received": np.array(n.view("t_received")),
            "navdata_seq": np.array(n.view("seq")),
            "navdata_delivered": np.array(n.view("delivered")),
            "event_t": np.array([e.t for e in self.events]),
            "event_kind": np.array([e.kind for e in self.events], dtype=str),
            "event_detail": np.array([e.detail for e in self.events], dtype=str),
        }
