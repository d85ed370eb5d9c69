"""A scripted, deterministic drone for tests and the demo: no physics, a firmware-like state machine.

`StubDrone` is a `SteppedDrone`: nothing happens between `step_to` calls, so a test (or the runner
with a simulated clock) decides exactly what time it is. It models the part of the AR.Drone
firmware that take-off/land behaviours observe:

    LANDED --takeoff()--> TAKING_OFF --takeoff_duration--> HOVERING (FLYING while a non-hover
    command is held) --land()--> LANDING --land_duration--> LANDED;
    emergency() from any state -> DEFAULT with the EMERGENCY bit, motors off, altitude 0.

Navdata is synthesised from that state at ``navdata_rate_hz`` (15 Hz: the demo navdata rate),
with the battery draining linearly while the motors turn. A script can replace or edit each
sample (``navdata_script``), drop samples to fake a lost link (return None), and feed frames
(``frames``). Every call the executive makes is recorded with its time in `events`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .types import CameraId, Command, ControlState, Frame, NavdataSample, StateBit

__all__ = ["StubDrone", "StubEvent", "StubState"]


@dataclass(frozen=True)
class StubEvent:
    """One call made on the stub: ``kind`` in takeoff/land/emergency/send/select_camera/close."""

    t: float
    kind: str
    command: Command | None = None
    camera: CameraId | None = None


@dataclass(frozen=True)
class StubState:
    """What the stub's firmware model holds at time ``t`` (s): control state, altitude (m), battery."""

    t: float
    control_state: ControlState
    altitude: float
    battery: float
    emergency: bool
    command: Command


NavdataScript = Callable[[StubState, NavdataSample], "NavdataSample | None"]
FrameScript = Callable[[float, CameraId], "Frame | None"]


class StubDrone:
    """Deterministic scripted drone (implements `labdrone.drone.interface.SteppedDrone`).

    Parameters
    ----------
    navdata_rate_hz : float
        Rate of synthesised navdata samples (Hz).
    takeoff_duration, land_duration : float
        Time the firmware spends in TAKING_OFF / LANDING (s).
    hover_altitude : float
        Altitude reached after take-off (m).
    battery : float
        Initial battery fraction in [0, 1].
    battery_drain_per_s : float
        Battery fraction used per second with the motors on.
    navdata_script : callable or None
        ``f(state, sample) -> sample or None``: edits (``dataclasses.replace``) or drops each
        synthesised sample.
    frames : sequence of Frame, or callable ``f(t, camera) -> Frame or None``, or None
        A sequence is released frame by frame when its ``t_received`` has passed.
    """

    def __init__(self, *, navdata_rate_hz: float = 15.0, takeoff_duration: float = 2.0,
                 land_duration: float = 1.5, hover_altitude: float = 1.0, battery: float = 1.0,
                 battery_drain_per_s: float = 1.0 / 720.0, navdata_script: NavdataScript | None = None,
                 frames: Sequence[Frame] | FrameScript | None = None):
        if not (math.isfinite(navdata_rate_hz) and navdata_rate_hz > 0):
            raise ValueError(f"StubDrone: navdata_rate_hz must be > 0; got {navdata_rate_hz!r}")
        if not 0.0 <= battery <= 1.0:
            raise ValueError(f"StubDrone: battery must be a fraction in [0, 1]; got {battery!r}")
        for label, value in (("takeoff_duration", takeoff_duration), ("land_duration", land_duration),
                             ("hover_altitude", hover_altitude), ("battery_drain_per_s", battery_drain_per_s)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"StubDrone: {label} must be finite and >= 0; got {value!r}")
        self.navdata_period = 1.0 / navdata_rate_hz
        self.takeoff_duration = takeoff_duration
        self.land_duration = land_duration
        self.hover_altitude = hover_altitude
        self.battery_drain_per_s = battery_drain_per_s
        self.navdata_script = navdata_script
        self.frames = frames
        self.events: list[StubEvent] = []
        self.closed = False

        self._t = 0.0
        self._state = ControlState.LANDED
        self._t_state = 0.0
        self._alt_state = 0.0
        self._emergency = False
        self._battery = battery
        self._command = Command.hover_command()
        self._camera = CameraId.FRONT
        self._seq = 0
        self._next_sample_t = 0.0
        self._pending: list[NavdataSample] = []
        self._frame_index = 0
        self._latest_frame: Frame | None = None

    # --- Drone protocol ---------------------------------------------------------------------
    @property
    def camera(self) -> CameraId:
        return self._camera

    @property
    def now(self) -> float:
        """Time the stub has been stepped to (s)."""
        return self._t

    def takeoff(self) -> None:
        self.events.append(StubEvent(self._t, "takeoff"))
        if self._state == ControlState.LANDED and not self._emergency:
            self._enter(ControlState.TAKING_OFF)

    def land(self) -> None:
        self.events.append(StubEvent(self._t, "land"))
        if self._state in (ControlState.TAKING_OFF, ControlState.HOVERING, ControlState.FLYING):
            self._enter(ControlState.LANDING)

    def emergency(self) -> None:
        self.events.append(StubEvent(self._t, "emergency"))
        self._emergency = True
        self._enter(ControlState.DEFAULT)

    def send(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"StubDrone.send expects a Command; got {type(command).__name__}")
        self.events.append(StubEvent(self._t, "send", command=command))
        self._command = command

    def select_camera(self, camera: CameraId) -> None:
        self.events.append(StubEvent(self._t, "select_camera", camera=CameraId(camera)))
        self._camera = CameraId(camera)

    def poll_navdata(self) -> list[NavdataSample]:
        out, self._pending = self._pending, []
        return out

    def latest_frame(self) -> Frame | None:
        frame, self._latest_frame = self._latest_frame, None
        return frame

    def close(self) -> None:
        self.events.append(StubEvent(self._t, "close"))
        self.closed = True

    # --- SteppedDrone -----------------------------------------------------------------------
    def step_to(self, t: float) -> None:
        """Advance the firmware model to ``t`` (s), emitting the navdata samples due by then."""
        if not math.isfinite(t) or t < self._t:
            raise ValueError(f"StubDrone.step_to: time must not decrease; at {self._t!r}, asked {t!r}")
        while self._next_sample_t <= t:
            self._advance(self._next_sample_t)
            self._emit(self._next_sample_t)
            self._seq += 1
            self._next_sample_t = self._seq * self.navdata_period  # no accumulated rounding drift
        self._advance(t)
        self._collect_frames(t)

    # --- model ------------------------------------------------------------------------------
    def state(self) -> StubState:
        """The firmware model's state at the current time."""
        return StubState(self._t, self._state, self._altitude(self._t), self._battery, self._emergency,
                         self._command)

    def _enter(self, state: ControlState) -> None:
        self._alt_state = self._altitude(self._t)  # a landing starts from where the drone is
        self._state = state
        self._t_state = self._t

    def _motors_on(self) -> bool:
        return self._state in (ControlState.TAKING_OFF, ControlState.HOVERING, ControlState.FLYING,
                               ControlState.LANDING)

    def _advance(self, t: float) -> None:
        if t < self._t:
            return
        if self._motors_on():
            self._battery = max(0.0, self._battery - self.battery_drain_per_s * (t - self._t))
        self._t = t
        if self._state == ControlState.TAKING_OFF and t - self._t_state >= self.takeoff_duration:
            self._enter(ControlState.HOVERING)
        elif self._state == ControlState.LANDING and t - self._t_state >= self.land_duration:
            self._enter(ControlState.LANDED)
        if self._state in (ControlState.HOVERING, ControlState.FLYING):
            self._state = ControlState.HOVERING if self._command.hover else ControlState.FLYING

    def _altitude(self, t: float) -> float:
        if self._state == ControlState.TAKING_OFF:
            return self.hover_altitude * min(1.0, (t - self._t_state) / max(self.takeoff_duration, 1e-9))
        if self._state == ControlState.LANDING:
            return self._alt_state * max(0.0, 1.0 - (t - self._t_state) / max(self.land_duration, 1e-9))
        if self._state in (ControlState.HOVERING, ControlState.FLYING):
            return self.hover_altitude
        return 0.0

    def _emit(self, t: float) -> None:
        bits = StateBit.NAVDATA_DEMO | StateBit.COMMAND_ACK | StateBit.CAMERA_READY
        if self._motors_on():
            bits |= StateBit.FLYING
        if self._emergency:
            bits |= StateBit.EMERGENCY
        if self._battery < 0.2:
            bits |= StateBit.LOW_BATTERY
        sample = NavdataSample(t_capture=t, t_received=t, seq=self._seq, state=bits,
                               control_state=self._state, battery=self._battery, roll=0.0, pitch=0.0,
                               yaw=0.0, altitude=self._altitude(t), vx=0.0, vy=0.0)
        if self.navdata_script is not None:
            sample = self.navdata_script(self.state(), sample)
        if sample is not None:
            self._pending.append(sample)

    def _collect_frames(self, t: float) -> None:
        if self.frames is None:
            return
        if callable(self.frames):
            frame = self.frames(t, self._camera)
            if frame is not None:
                self._latest_frame = frame
            return
        while self._frame_index < len(self.frames) and self.frames[self._frame_index].t_received <= t:
            self._latest_frame = self.frames[self._frame_index]
            self._frame_index += 1

    # --- test helpers -----------------------------------------------------------------------
    def calls(self, kind: str) -> list[StubEvent]:
        """Recorded events of one kind, in order."""
        return [e for e in self.events if e.kind == kind]
