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
4x4 true pose), never an image. A 15 min flight holds ~20 MB instead of ~95 MB of objects.
`frames` and `navdata_sent` are read-only sequence views that build their records on access.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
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


class _FrameView(Sequence):
    """``GroundTruth.frames``: a read-only sequence of `FrameRecord` built from the columns."""

    def __init__(self, cols: _Columns) -> None:
        self._cols = cols

    def __len__(self) -> int:
        return len(self._cols)

    def _record(self, i: int) -> FrameRecord:
        c = self._cols
        rx = float(c.view("t_received")[i])
        return FrameRecord(float(c.view("t_capture")[i]), None if np.isnan(rx) else rx,
                           _CAMERAS[int(c.view("camera")[i])], int(c.view("seq")[i]),
                           np.array(c.view("camera_to_world")[i]))

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self._record(k) for k in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"GroundTruth.frames: index {i} out of range for {n} frames")
        return self._record(i % n)

    def __iter__(self) -> Iterator[FrameRecord]:
        return (self._record(i) for i in range(len(self)))


class _NavdataView(Sequence):
    """``GroundTruth.navdata_sent``: a read-only sequence of (`NavdataRecord`, delivered)."""

    def __init__(self, cols: _Columns) -> None:
        self._cols = cols

    def __len__(self) -> int:
        return len(self._cols)

    def _record(self, i: int) -> tuple[NavdataRecord, bool]:
        c = self._cols
        rx = float(c.view("t_received")[i])
        return (NavdataRecord(float(c.view("t_capture")[i]), None if np.isnan(rx) else rx, int(c.view("seq")[i])),
                bool(c.view("delivered")[i]))

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self._record(k) for k in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"GroundTruth.navdata_sent: index {i} out of range for {n} packets")
        return self._record(i % n)

    def __iter__(self) -> Iterator[tuple[NavdataRecord, bool]]:
        return (self._record(i) for i in range(len(self)))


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
        self.events: list[TruthEvent] = []
        self.visual_poses_sent: list[tuple[VisualPose, float]] = []  # (pose, arrival time); 30 Hz at most
        self.commands_applied: list[tuple[float, Command]] = []  # 30 Hz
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

    def record_event(self, t: float, kind: str, detail: str = "") -> None:
        self.events.append(TruthEvent(t, kind, detail))

    # -- reading -------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._states)

    @property
    def nbytes(self) -> int:
        """Bytes held by the numpy columns (states, navdata, frames; capacity included)."""
        return self._states.nbytes + self._navdata.nbytes + self._frames.nbytes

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
        return _FrameView(self._frames)

    @property
    def navdata_sent(self) -> Sequence[tuple[NavdataRecord, bool]]:
        """Every navdata packet sent, in order: (`NavdataRecord`, delivered)."""
        return _NavdataView(self._navdata)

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
