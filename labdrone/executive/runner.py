"""The tick loop: fixed rate, hooks, stop conditions, failsafe landing, flight record.

Before the first tick the runner waits (stepping a `SteppedDrone`, draining navdata, on the
tick grid) until the drone link has delivered its first navdata sample, at most
``first_navdata_timeout`` s: the simulator's first packet is ~32 ms late, a real AR.Drone's a
few hundred ms, and conditions judging battery or link freshness must not fail on "nothing yet".
No sample by then ends the run before any tick, with a message naming the drone link.

Each tick at ``t_k = t_0 + k / rate_hz`` (DESIGN.md, runtime model):

1. the clock reaches ``t_k`` (a `SimClock` jumps there, a `WallClock` sleeps until then);
2. a `SteppedDrone` is stepped to ``t_k`` (the simulator runs in lockstep);
3. the navdata the drone received is drained into ``services.navdata``;
4. the before-tick hooks run (estimator, perception, the ground kill switch `GroundKill`...),
   each called with ``t_k``;
5. the tree is ticked once;
6. the flight record notes every status change, then the after-tick hooks run (autopilot,
   telemetry...).

The loop stops when the root returns SUCCESS or FAILURE, when ``max_time`` has passed, when
`Runner.request_stop` was called (the CLI's SIGINT/SIGTERM handler), or when a hook or the tick
raises. Then the tree is halted (``stop(INVALID)``: every running behaviour's ``terminate``
runs) unless it finished, and, whenever the newest navdata says the drone is airborne (or no
navdata ever arrived after the tree ran), the failsafe landing runs: AT commands are
unacknowledged UDP, so the runner keeps stepping/draining navdata on the tick grid and re-sends
``land()`` every ``land_resend_s`` until a sample received after the request says LANDED, at
most ``land_timeout`` s; if it never does, it cuts the motors (``drone.emergency()``) with a loud
warning. Only then does `run` return (and the caller close the link).

Exceptions raised by leaves do not end the run: `labdrone.behaviours.Leaf` turns them into
FAILURE for the tree's failsafe; the runner counts them (`RunResult.leaf_exceptions`) and lists
them in the flight record's ``leaf_exceptions`` event.
"""

from __future__ import annotations

import logging
import math
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from labdrone.behaviours.registry import MissionServices
from labdrone.bt.base import Leaf
from labdrone.bt.ports import Literal
from labdrone.bt.skipping import is_skipped
from labdrone.drone.interface import SteppedDrone
from labdrone.drone.types import ControlState, NavdataSample

from .record import FlightRecord

__all__ = ["Hook", "RunResult", "Runner", "KillSource", "GroundKill", "sample_down", "ground_command_kinds"]

Hook = Callable[[float], None]
_LOG = logging.getLogger("labdrone.executive")


def sample_down(sample: NavdataSample) -> bool:
    """Whether a navdata sample shows the drone on the ground: LANDED with the FLYING bit clear,
    or motors cut (emergency) in a non-airborne state."""
    if sample.control_state == ControlState.LANDED and not sample.flying:
        return True
    return sample.emergency and not sample.control_state.airborne


def ground_command_kinds(root: Behaviour) -> frozenset[str] | None:
    """The ground command kinds a tree reads: the literal ``kind`` ports of its
    ``CommandRequested`` leaves; None when one is bound to a blackboard entry (unknowable)."""
    kinds: set[str] = set()
    for node in root.iterate():
        if getattr(node, "NODE_ID", "") != "CommandRequested":
            continue
        binding = node.ports.binding("kind")
        if isinstance(binding, Literal):
            kinds.add(str(binding.value))
        else:
            return None
    return frozenset(kinds)


@dataclass(frozen=True)
class RunResult:
    """How a run ended.

    Attributes
    ----------
    status : Status
        The root's last status (INVALID when halted).
    reason : str
        "success", "failure", "max_time", "stopped: <why>", "exception: <what>" or
        "no navdata: <why>" (the drone link never delivered a sample before the first tick).
    ticks : int
        Number of ticks run.
    t_end : float
        Clock time of the last tick (s).
    landed_by_failsafe : bool
        Whether the shutdown told the drone to land.
    overruns : int
        Ticks that started more than one period late (wall clock only).
    leaf_exceptions : int
        Exceptions leaves raised and turned into FAILURE (`Leaf.exceptions`, summed).
    land_confirmed : bool or None
        After a failsafe landing: whether navdata confirmed LANDED (False: timed out, the motors
        were cut). None when the shutdown did not land.
    t_shutdown : float
        Clock time when the shutdown finished (s): ``t_end`` plus the time the failsafe landing
        took to be confirmed.
    """

    status: Status
    reason: str
    ticks: int
    t_end: float
    landed_by_failsafe: bool
    overruns: int = 0
    leaf_exceptions: int = 0
    land_confirmed: bool | None = None
    t_shutdown: float = math.nan

    @property
    def ok(self) -> bool:
        return self.reason == "success"


class KillSource(Protocol):
    """What `GroundKill` reads: the MAVLink bridge (``MavlinkBridge.take_kill_requests``)."""

    def take_kill_requests(self) -> list[Any]:
        """Kill commands (emergency stop, flight termination, forced disarm) received since the
        last call, after handling the input that arrived."""
        ...


class GroundKill:
    """Before-tick hook: cut the motors when the ground asks, whatever the tree does.

    ``emergency_stop`` (COMPONENT_ARM_DISARM forced, param2 21196), ``flight_termination``
    (DO_FLIGHTTERMINATION) from ``source`` make it call ``drone.emergency()`` at once, and again
    every ``resend_s`` until a navdata sample received after the first call shows the EMERGENCY
    bit or the motors off (AT*REF is unacknowledged UDP; the AR.Drone toggles its emergency state
    on each REF with the emergency bit, so it stops re-sending once confirmed). The tree still
    sees the command through the blackboard (the bridge queues it for the mission too).

    Parameters
    ----------
    source : KillSource
    drone : Drone
    navdata : NavdataCache
    resend_s : float
        Re-send period (s) until the cut-out is confirmed.
    """

    def __init__(self, source: KillSource, drone: Any, navdata: Any, *, resend_s: float = 0.5):
        if not (math.isfinite(resend_s) and resend_s > 0):
            raise ValueError(f"GroundKill: resend_s must be a positive number of seconds; got {resend_s!r}")
        self.source = source
        self.drone = drone
        self.navdata = navdata
        self.resend_s = resend_s
        self.t_kill: float | None = None
        self.t_sent = -math.inf
        self.sends = 0
        self.confirmed = False
        self.requests: list[Any] = []

    def _send(self, t: float) -> None:
        self.t_sent = t
        self.sends += 1
        self.drone.emergency()

    def __call__(self, t: float) -> None:
        for request in self.source.take_kill_requests():
            self.requests.append(request)
            if self.t_kill is None:
                self.t_kill = t
                kind = getattr(getattr(request, "kind", None), "value", request)
                _LOG.critical("ground asked for %s at t=%.3f s: cutting the motors", kind, t)
                self._send(t)
        if self.t_kill is None or self.confirmed:
            return
        latest = self.navdata.latest if self.navdata is not None else None
        if latest is not None and latest.t_received > self.t_kill and (latest.emergency or not latest.flying):
            self.confirmed = True
            return
        if t - self.t_sent >= self.resend_s - 1e-9:
            self._send(t)


class Runner:
    """Ticks one tree at a fixed rate against the services.

    Parameters
    ----------
    root : py_trees.behaviour.Behaviour
        The tree (``BuiltTree.root``).
    services : MissionServices
        Must hold ``clock``; ``drone`` and ``navdata`` are used when present; a ``telemetry``
        bridge is told the ground command kinds the tree reads (`ground_command_kinds`).
    rate_hz : float
        Tick rate (Hz); 30 is the AR.Drone command rate.
    max_time : float or None
        Stop after this long (s, clock time since the run started, the navdata wait included).
    before_tick, after_tick : sequence of callables ``f(t)``
    record : FlightRecord or None
    first_navdata_timeout : float or None
        Wait at most this long (s) for the first navdata sample before the first tick (only with
        a drone and a navdata cache); None: tick at once.
    land_timeout : float
        How long (s) the failsafe landing waits for navdata saying LANDED before it cuts the motors.
    land_resend_s : float
        Period (s) at which the failsafe re-sends ``land()`` until LANDED is seen.
    """

    def __init__(self, root: Behaviour, *, services: MissionServices, rate_hz: float = 30.0,
                 max_time: float | None = None, before_tick: Sequence[Hook] = (),
                 after_tick: Sequence[Hook] = (), record: FlightRecord | None = None,
                 first_navdata_timeout: float | None = 5.0, land_timeout: float = 20.0,
                 land_resend_s: float = 0.5):
        if services.clock is None:
            raise ValueError("Runner: services.clock is required")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"Runner: rate_hz must be a positive number; got {rate_hz!r}")
        if max_time is not None and not (math.isfinite(max_time) and max_time >= 0):
            raise ValueError(f"Runner: max_time must be >= 0 seconds; got {max_time!r}")
        if first_navdata_timeout is not None and not (math.isfinite(first_navdata_timeout)
                                                      and first_navdata_timeout >= 0):
            raise ValueError(f"Runner: first_navdata_timeout must be >= 0 seconds or None; "
                             f"got {first_navdata_timeout!r}")
        for label, value in (("land_timeout", land_timeout), ("land_resend_s", land_resend_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Runner: {label} must be a positive number of seconds; got {value!r}")
        self.root = root
        self.services = services
        self.clock = services.clock
        self.period = 1.0 / rate_hz
        self.max_time = max_time
        self.before_tick = list(before_tick)
        self.after_tick = list(after_tick)
        self.record = record
        self.first_navdata_timeout = first_navdata_timeout
        self.land_timeout = land_timeout
        self.land_resend_s = land_resend_s
        self._stop_reason: str | None = None
        # decided once: a runtime-checkable Protocol isinstance test is too slow for every tick
        self._stepped = isinstance(services.drone, SteppedDrone)
        # The ground station is told UNSUPPORTED for commands this tree never reads.
        tell = getattr(services.telemetry, "set_tree_commands", None)
        if tell is not None:
            tell(ground_command_kinds(root))

    def request_stop(self, why: str) -> None:
        """Ask the loop to stop before its next tick (safe to call from a signal handler)."""
        if self._stop_reason is None:
            self._stop_reason = why

    def leaves_with_exceptions(self) -> list[Leaf]:
        """The leaves of the tree that caught exceptions (`Leaf.exceptions` > 0)."""
        return [n for n in self.root.iterate() if isinstance(n, Leaf) and n.exceptions]

    def _link(self, t: float) -> None:
        """Step the drone to ``t`` and drain its navdata."""
        drone = self.services.drone
        if self._stepped:
            drone.step_to(t)
        if self.services.navdata is not None and drone is not None:
            self.services.navdata.drain(drone, t)

    def _tick(self, t: float, *, linked: bool = False) -> None:
        if not linked:
            self._link(t)
        for hook in self.before_tick:
            hook(t)
        self.root.tick_once()

    def _wait_for_navdata(self, t0: float) -> tuple[int, str]:
        """Before the first tick: slots on the tick grid until a navdata sample arrived.

        Returns the slot of the first tick (whose drone step and drain are already done when a
        sample arrived) and "" or the reason to end the run.
        """
        navdata, drone = self.services.navdata, self.services.drone
        timeout = self.first_navdata_timeout
        if timeout is None or navdata is None or drone is None or navdata.latest is not None:
            return -1, ""
        slot = 0
        while True:
            t = t0 + slot * self.period
            self.clock.sleep_until(t)
            if self._stop_reason is not None:
                return slot, f"stopped: {self._stop_reason}"
            self._link(t)
            if navdata.latest is not None:
                if self.record is not None and slot:
                    self.record.event(t, "navdata", waited_s=t - t0)
                return slot, ""
            if t - t0 >= timeout - 1e-9:
                return slot + 1, (f"no navdata: the drone link ({type(drone).__name__}) delivered no navdata "
                                  f"sample within {timeout:.1f} s; check that the drone is on and its navdata "
                                  "stream reaches this machine (AR.Drone: Wi-Fi, UDP port 5554)")
            slot += 1

    def run(self) -> RunResult:
        """Tick until a stop condition; always ends with the failsafe shutdown."""
        t0 = self.clock.now()
        ticks = 0  # ticks run
        overruns = 0
        t = t0
        if self.record is not None:
            self.record.event(t0, "start", rate_hz=1.0 / self.period, max_time=self.max_time)
        linked_slot, reason = self._wait_for_navdata(t0)
        slot = max(linked_slot, 0)  # index of the next scheduled tick time t0 + slot * period
        while not reason:
            t_next = t0 + slot * self.period
            self.clock.sleep_until(t_next)
            now = self.clock.now()
            if now - t_next > self.period:  # late by more than a tick: skip the missed slots, do not burst
                overruns += 1
                slot = int((now - t0) / self.period)
                t_next = t0 + slot * self.period
            linked = slot == linked_slot
            slot += 1
            if self._stop_reason is not None:
                reason = f"stopped: {self._stop_reason}"
                break
            if self.max_time is not None and t_next - t0 > self.max_time + 1e-9:
                reason = "max_time"
                break
            t = t_next
            try:
                self._tick(t, linked=linked)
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
            if is_skipped(self.root):  # BT.CPP's tickWhileRunning returns SKIPPED too
                reason = "skipped"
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
        faulty = self.leaves_with_exceptions()
        n_exceptions = sum(leaf.exceptions for leaf in faulty)
        if faulty and self.record is not None:
            self.record.event(t, "leaf_exceptions", count=n_exceptions, leaves=[
                {"node": leaf.name, "count": leaf.exceptions, "last": leaf.last_exception,
                 "traceback": leaf.last_traceback} for leaf in faulty])
        landed = False
        confirmed: bool | None = None
        t_done = t
        drone = self.services.drone
        if drone is not None:
            latest = self.services.navdata.latest if self.services.navdata is not None else None
            # No navdata after ticking: the tree may have commanded a take-off we never saw.
            airborne = (ticks > 0 and latest is None) or (latest is not None and latest.control_state.airborne)
            if airborne:
                landing = latest is not None and latest.control_state == ControlState.LANDING
                try:
                    if not landing:
                        drone.land()
                    landed = True
                except Exception as exc:  # noqa: BLE001 - report it; an emergency cut-out would drop the drone
                    reason = f"{reason}; failsafe land() failed: {type(exc).__name__}: {exc}"
                if self.record is not None:
                    self.record.event(t, "failsafe", action="land", reason=reason, ok=landed)
                if landed:
                    confirmed, t_done, note = self._confirm_landing(max(t, self.clock.now()))
                    if not confirmed:
                        reason = f"{reason}; {note}"
        if self.record is not None:
            self.record.event(t_done, "stop", reason=reason, status=status.name, ticks=ticks, overruns=overruns)
        return RunResult(status, reason, ticks, t, landed, overruns, n_exceptions, confirmed, t_done)

    def _confirm_landing(self, t_request: float) -> tuple[bool, float, str]:
        """After the failsafe ``land()`` at ``t_request``: keep stepping/draining on the tick grid
        and re-sending ``land()`` every ``land_resend_s`` until a sample received after the request
        says the drone is down; after ``land_timeout`` cut the motors. (confirmed, time, note)."""
        drone, navdata = self.services.drone, self.services.navdata
        if navdata is None:
            return False, t_request, "landing not confirmed: no navdata service"
        t_sent = t_request
        sends = 1
        k = 1
        t = t_request
        while True:
            t = t_request + k * self.period
            k += 1
            self.clock.sleep_until(t)
            t = max(t, self.clock.now())
            try:
                self._link(t)
            except Exception as exc:  # noqa: BLE001 - the link may be failing: keep the timeout running
                _LOG.warning("failsafe landing: reading the drone link failed: %s", exc)
            latest = navdata.latest
            if latest is not None and latest.t_received > t_request and sample_down(latest):
                if self.record is not None:
                    self.record.event(t, "landed", after_s=t - t_request, land_requests=sends)
                return True, t, ""
            if t - t_request >= self.land_timeout - 1e-9:
                break
            still_landing = latest is not None and latest.t_received > t_request and \
                latest.control_state == ControlState.LANDING
            if not still_landing and t - t_sent >= self.land_resend_s - 1e-9:
                try:
                    drone.land()
                except Exception as exc:  # noqa: BLE001 - keep trying until the timeout
                    _LOG.warning("failsafe landing: land() failed: %s", exc)
                t_sent = t
                sends += 1
        state = "no navdata" if latest is None else latest.control_state.name
        note = (f"landing not confirmed {self.land_timeout:.1f} s after the failsafe land ({sends} requests, "
                f"last state {state}): EMERGENCY MOTOR CUT")
        _LOG.warning("!!! %s !!!", note)
        try:
            drone.emergency()
            ok = True
        except Exception as exc:  # noqa: BLE001 - nothing more can be done from here
            note = f"{note} failed: {type(exc).__name__}: {exc}"
            ok = False
        if self.record is not None:
            self.record.event(t, "failsafe", action="emergency", reason=note, ok=ok)
        return False, t, note
