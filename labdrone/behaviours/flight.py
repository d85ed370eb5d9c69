"""Flight actions against the Drone interface: take off, land, hover in place.

They act through `Drone` calls and judge progress from the navdata the runner drained
(`NavdataCache`), using only samples received after their own request, so a stale "LANDED"
(or "HOVERING") sample from before a take-off (or landing) is never read as the answer to it.
`TakeOff` decides "already airborne, nothing to ask" only from a fresh sample (at most
`FRESH_S` old when it starts).

The three share `_FlightAction` (services, the start time, "a sample newer than the start");
`TakeOff` and `Land` also share `_Request` (ask once, wait for navdata to show the result, give up
after ``timeout``).
"""

from __future__ import annotations

from py_trees.common import Status

from labdrone.bt.base import Leaf, SupportsNow
from labdrone.bt.ports import PortSpec, PortValues
from labdrone.drone.interface import Drone
from labdrone.drone.types import Command, ControlState, NavdataSample

from .navdata import NavdataCache

__all__ = ["TakeOff", "Land", "Hover", "FRESH_S"]

_HOVERING_STATES = (ControlState.HOVERING, ControlState.FLYING)
FRESH_S = 0.5  # s: newest sample age up to which it describes "now" (NavdataAlive's default max_age)


class _FlightAction(Leaf):
    """A leaf with the drone, the clock and the navdata cache, started at ``t_start``."""

    SERVICES = ("drone", "clock", "navdata")

    def __init__(self, name: str, *, ports: PortValues, drone: Drone, clock: SupportsNow,
                 navdata: NavdataCache):
        super().__init__(name, ports=ports)
        self.drone = drone
        self.clock = clock
        self.navdata = navdata
        self.t_start = 0.0

    def initialise(self) -> None:
        self.t_start = self.clock.now()

    def elapsed(self) -> float:
        """Time since the node started (s)."""
        return self.clock.now() - self.t_start

    def sample_since_start(self) -> NavdataSample | None:
        """The newest sample if it was received after the node started, else None."""
        sample = self.navdata.latest
        if sample is not None and sample.t_received > self.t_start:
            return sample
        return None


class _Request(_FlightAction):
    """Ask the firmware once for a manoeuvre, then watch navdata received after the request.

    Subclasses give `request` (the ``Drone`` call; return False when nothing needs asking),
    `judge` (a status from a sample received after the request, or None to keep waiting) and
    the texts of the waiting and timeout feedback.
    """

    PORTS = (PortSpec("timeout", "duration", default="8", description="give up after this long (s)"),)
    WAITING = "requested, waiting for navdata"
    TIMED_OUT = "not done {timeout:.1f} s after the request"

    def __init__(self, name: str, *, ports: PortValues, drone: Drone, clock: SupportsNow,
                 navdata: NavdataCache):
        super().__init__(name, ports=ports, drone=drone, clock=clock, navdata=navdata)
        self.timeout = 0.0
        self.requested = False

    @property
    def t_request(self) -> float:
        """Clock time of the request (s): the node's start."""
        return self.t_start

    def initialise(self) -> None:
        super().initialise()
        self.timeout = self.ports.get("timeout")
        self.requested = self.request()

    def request(self) -> bool:  # pragma: no cover - every subclass overrides it
        raise NotImplementedError

    def judge(self, sample: NavdataSample) -> Status | None:  # pragma: no cover - overridden
        raise NotImplementedError

    def update(self) -> Status:
        sample = self.sample_since_start()
        if sample is not None:
            status = self.judge(sample)
            if status is not None:
                return status
        else:
            self.feedback_message = self.WAITING
        if self.elapsed() >= self.timeout:
            self.feedback_message = self.TIMED_OUT.format(timeout=self.timeout)
            return Status.FAILURE
        return Status.RUNNING


class TakeOff(_Request):
    """Ask for a take-off and succeed once navdata received after the request reports hovering
    or flying."""

    NODE_ID = "TakeOff"
    PORTS = (PortSpec("timeout", "duration", default="8", description="give up after this long (s)"),)
    DESCRIPTION = "Take off (AT*REF); SUCCESS when navdata reports HOVERING/FLYING, FAILURE on emergency or timeout"
    WAITING = "take-off requested, waiting for navdata"
    TIMED_OUT = "no hovering state {timeout:.1f} s after the take-off request"

    def request(self) -> bool:
        latest = self.navdata.latest
        fresh = latest is not None and self.t_start - latest.t_received <= FRESH_S
        if fresh and latest.control_state in _HOVERING_STATES and not latest.emergency:
            return False  # already airborne (a fresh sample says so): nothing to ask
        self.drone.takeoff()
        return True

    def judge(self, sample: NavdataSample) -> Status | None:
        if sample.emergency:
            self.feedback_message = "emergency state reported during take-off"
            return Status.FAILURE
        if sample.control_state in _HOVERING_STATES:
            self.feedback_message = f"airborne at {sample.altitude:.2f} m"
            return Status.SUCCESS
        self.feedback_message = f"taking off ({sample.control_state.name}, {sample.altitude:.2f} m)"
        return None


class Land(_Request):
    """Ask for a landing and succeed once navdata received after the request reports LANDED."""

    NODE_ID = "Land"
    PORTS = (PortSpec("timeout", "duration", default="10", description="give up after this long (s)"),)
    DESCRIPTION = "Land (AT*REF); SUCCESS when navdata reports LANDED, FAILURE on timeout"
    WAITING = "landing requested, waiting for navdata"
    TIMED_OUT = "not landed {timeout:.1f} s after the landing request"

    def request(self) -> bool:
        self.drone.land()
        return True

    def judge(self, sample: NavdataSample) -> Status | None:
        if sample.control_state == ControlState.LANDED and not sample.flying:
            self.feedback_message = "landed"
            return Status.SUCCESS
        if sample.emergency and not sample.control_state.airborne:
            self.feedback_message = "down after an emergency cut-out"
            return Status.SUCCESS
        self.feedback_message = f"landing ({sample.control_state.name}, {sample.altitude:.2f} m)"
        return None


class Hover(_FlightAction):
    """Hold position with the firmware's hover mode for a while; fail if the drone is not airborne."""

    NODE_ID = "Hover"
    PORTS = (
        PortSpec("duration", "duration", default="3", description="how long to hover (s)"),
    )
    DESCRIPTION = "Send the hover command for `duration`; FAILURE if navdata shows the drone not airborne"

    def __init__(self, name: str, *, ports: PortValues, drone: Drone, clock: SupportsNow,
                 navdata: NavdataCache):
        super().__init__(name, ports=ports, drone=drone, clock=clock, navdata=navdata)
        self.duration = 0.0

    def initialise(self) -> None:
        super().initialise()
        self.duration = self.ports.get("duration")

    def update(self) -> Status:
        sample = self.navdata.latest
        if sample is None or not sample.control_state.airborne or sample.control_state == ControlState.LANDING:
            state = "no navdata" if sample is None else sample.control_state.name
            self.feedback_message = f"cannot hover: drone not airborne ({state})"
            return Status.FAILURE
        self.drone.send(Command.hover_command())
        elapsed = self.elapsed()
        if elapsed >= self.duration:
            self.feedback_message = f"hovered {elapsed:.2f} s"
            return Status.SUCCESS
        self.feedback_message = f"hovering {elapsed:.1f}/{self.duration:.1f} s"
        return Status.RUNNING
