"""The tick loop: fixed rate, hooks, stop conditions, failsafe landing, flight record.

Each tick at ``t_k = t_0 + k / rate_hz`` (DESIGN.md, runtime model):

1. the clock reaches ``t_k`` (a `SimClock` jumps there, a `WallClock` sleeps until then);
2. a `SteppedDrone` is stepped to ``t_k`` (the simulator runs in lockstep);
3. the navdata the drone received is drained into ``services.navdata``;
4. the before-tick hooks run (later: estimator, perception, ...), each called with ``t_k``;
5. the tree is ticked once;
6. the flight record notes every status change, then the after-tick hooks run (autopilot,
   telemetry...).

The loop stops when the root returns SUCCESS or FAILURE, when ``max_time`` has passed, when
`Runner.request_stop` was called (the CLI's SIGINT/SIGTERM handler), or when a hook or the tick
raises. Then the tree is halted (``stop(INVALID)``: every running behaviour's ``terminate``
runs) unless it finished, and the drone is told to land whenever the newest navdata says it is
airborne, or when no navdata ever arrived (landing a landed drone is harmless; not landing a
flying one is not).
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from labdrone.drone.interface import SteppedDrone
from labdrone.drone.types import ControlState

from .record import FlightRecord
from .registry import Services

__all__ = ["Hook", "RunResult", "Runner"]

Hook = Callable[[float], None]


@dataclass(frozen=True)
class RunResult:
    """How a run ended.

    Attributes
    ----------
    status : Status
        The root's last status (INVALID when halted).
    reason : str
        "success", "failure", "max_time", "stopped: <why>" or "exception: <what>".
    ticks : int
        Number of ticks run.
    t_end : float
        Clock time of the last tick (s).
    landed_by_failsafe : bool
        Whether the shutdown told the drone to land.
    overruns : int
        Ticks that started more than one period late (wall clock only).
    """

    status: Status
    reason: str
    ticks: int
    t_end: float
    landed_by_failsafe: bool
    overruns: int = 0

    @property
    def ok(self) -> bool:
        return self.reason == "success"


class Runner:
    """Ticks one tree at a fixed rate against the services.

    Parameters
    ----------
    root : py_trees.behaviour.Behaviour
        The tree (``BuiltTree.root``).
    services : Services
        Must hold ``clock``; ``drone`` and ``navdata`` are used when present.
    rate_hz : float
        Tick rate (Hz); 30 is the AR.Drone command rate.
    max_time : float or None
        Stop after this long (s, clock time since the first tick).
    before_tick, after_tick : sequence of callables ``f(t)``
    record : FlightRecord or None
    """

    def __init__(self, root: Behaviour, *, services: Services, rate_hz: float = 30.0,
                 max_time: float | None = None, before_tick: Sequence[Hook] = (),
                 after_tick: Sequence[Hook] = (), record: FlightRecord | None = None):
        if services.clock is None:
            raise ValueError("Runner: services.clock is required")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"Runner: rate_hz must be a positive number; got {rate_hz!r}")
        if max_time is not None and not (math.isfinite(max_time) and max_time >= 0):
            raise ValueError(f"Runner: max_time must be >= 0 seconds; got {max_time!r}")
        self.root = root
        self.services = services
        self.clock = services.clock
        self.period = 1.0 / rate_hz
        self.max_time = max_time
        self.before_tick = list(before_tick)
        self.after_tick = list(after_tick)
        self.record = record
        self._stop_reason: str | None = None
        # decided once: a runtime-checkable Protocol isinstance test is too slow for every tick
        self._stepped = isinstance(services.drone, SteppedDrone)

    def request_stop(self, why: str) -> None:
        """Ask the loop to stop before its next tick (safe to call from a signal handler)."""
        if self._stop_reason is None:
            self._stop_reason = why

    def _tick(self, t: float) -> None:
        drone = self.services.drone
        if self._stepped:
            drone.step_to(t)
        if self.services.navdata is not None and drone is not None:
            self.services.navdata.drain(drone, t)
        for hook in self.before_tick:
            hook(t)
        self.root.tick_once()

    def run(self) -> RunResult:
        """Tick until a stop condition; always ends with the failsafe shutdown."""
        t0 = self.clock.now()
        ticks = 0  # ticks run
        slot = 0  # index of the next scheduled tick time t0 + slot * period
        overruns = 0
        reason = ""
        t = t0
        if self.record is not None:
            self.record.event(t0, "start", rate_hz=1.0 / self.period, max_time=self.max_time)
        while True:
            t_next = t0 + slot * self.period
            self.clock.sleep_until(t_next)
            now = self.clock.now()
            if now - t_next > self.period:  # late by more than a tick: skip the missed slots, do not burst
                overruns += 1
                slot = int((now - t0) / self.period)
                t_next = t0 + slot * self.period
            slot += 1
            if self._stop_reason is not None:
                reason = f"stopped: {self._stop_reason}"
                break
            if self.max_time is not None and t_next - t0 > self.max_time + 1e-9:
                reason = "max_time"
                break
            t = t_next
            try:
                self._tick(t)
                ticks += 1
                if self.record is not None:
                    self.record.after_tick(t, ticks)
                for hook in self.after_tick:
                    hook(t)
            except Exception as exc:  # noqa: BLE001 - in flight, any failure ends in a controlled landing
                reason = f"exception: {type(exc).__name__}: {exc}"
                if self.record is not None:
                    self.record.event(t, "exception", error=reason, traceback=traceback.format_exc())
                break
            if self.root.status == Status.SUCCESS:
                reason = "success"
                break
            if self.root.status == Status.FAILURE:
                reason = "failure"
                break
        return self._shutdown(t, reason, ticks, overruns)

    def _shutdown(self, t: float, reason: str, ticks: int, overruns: int) -> RunResult:
        status = self.root.status
        if status == Status.RUNNING:
            try:
                self.root.stop(Status.INVALID)
            except Exception as exc:  # noqa: BLE001 - keep going: landing matters more
                if self.record is not None:
                    self.record.event(t, "exception", error=f"halting the tree: {exc!r}")
            if self.record is not None:
                self.record.after_tick(t, ticks)
        landed = False
        drone = self.services.drone
        if drone is not None:
            latest = self.services.navdata.latest if self.services.navdata is not None else None
            airborne = latest is None or (latest.control_state.airborne
                                          and latest.control_state != ControlState.LANDING)
            if airborne:
                try:
                    drone.land()
                    landed = True
                except Exception as exc:  # noqa: BLE001 - report it; an emergency cut-out would drop the drone
                    reason = f"{reason}; failsafe land() failed: {type(exc).__name__}: {exc}"
                if self.record is not None:
                    self.record.event(t, "failsafe", action="land", reason=reason, ok=landed)
        if self.record is not None:
            self.record.event(t, "stop", reason=reason, status=status.name, ticks=ticks, overruns=overruns)
        return RunResult(status, reason, ticks, t, landed, overruns)
