"""Flight actions against the Drone interface: take off, land, hover in place.

They act through `Drone` calls and judge progress from the navdata the runner drained
(`NavdataCache`), using only samples received after their own request, so a stale "LANDED"
sample from before a take-off is never read as the answer to it.
"""

from __future__ import annotations

from py_trees.common import Status

from labdrone.drone.interface import Drone
from labdrone.drone.types import Command, ControlState

from .base import Leaf, SupportsNow
from .navdata import NavdataCache
from .ports import PortSpec, PortValues

__all__ = ["TakeOff", "Land", "Hover"]

_HOVERING_STATES = (ControlState.HOVERING, ControlState.FLYING)


class TakeOff(Leaf):
    """Ask for a take-off and succeed once the firmware reports hovering or flying."""

    NODE_ID = "TakeOff"
    PORTS = (
        PortSpec("timeout", "duration", default="8", description="give up after this long (s)"),
    )
    SERVICES = ("drone", "clock", "navdata")
    DESCRIPTION = "Take off (AT*REF); SUCCESS when navdata reports HOVERING/FLYING, FAILURE on emergency or timeout"

    def __init__(self, name: str, *, ports: PortValues, drone: Drone, clock: SupportsNow,
                 navdata: NavdataCache):
        super().__init__(name, ports=ports)
        self.drone = drone
        self.clock = clock
        self.navdata = navdata
        self.t_request = 0.0
        self.timeout = 0.0

    def initialise(self) -> None:
        self.timeout = self.ports.get("timeout")
        self.t_request = self.clock.now()
        latest = self.navdata.latest
        if latest is not None and latest.control_state in _HOVERING_STATES and not latest.emergency:
            return  # already airborne: nothing to ask
        self.drone.takeoff()

    def update(self) -> Status:
        now = self.clock.now()
        sample = self.navdata.latest
        if sample is not None and (sample.t_received > self.t_request or sample.control_state in _HOVERING_STATES):
            if sample.emergency:
                self.feedback_message = "emergency state reported during take-off"
                return Status.FAILURE
            if sample.control_state in _HOVERING_STATES:
                self.feedback_message = f"airborne at {sample.altitude:.2f} m"
                return Status.SUCCESS
            self.feedback_message = f"taking off ({sample.control_state.name}, {sample.altitude:.2f} m)"
        else:
            self.feedback_message = "take-off requested, waiting for navdata"
        if now - self.t_request >= self.timeout:
            self.feedback_message = f"no hovering state {self.timeout:.1f} s after the take-off request"
            return Status.FAILURE
        return Status.RUNNING


class Land(Leaf):
    """Ask for a landing and succeed once the firmware reports LANDED."""

    NODE_ID = "Land"
    PORTS = (
        PortSpec("timeout", "duration", default="10", description="give up after this long (s)"),
    )
    SERVICES = ("drone", "clock", "navdata")
    DESCRIPTION = "Land (AT*REF); SUCCESS when navdata reports LANDED, FAILURE on timeout"

    def __init__(self, name: str, *, ports: PortValues, drone: Drone, clock: SupportsNow,
                 navdata: NavdataCache):
        super().__init__(name, ports=ports)
        self.drone = drone
        self.clock = clock
        self.navdata = navdata
        self.t_request = 0.0
        self.timeout = 0.0

    def initialise(self) -> None:
        self.timeout = self.ports.get("timeout")
        self.t_request = self.clock.now()
        self.drone.land()

    def update(self) -> Status:
        now = self.clock.now()
        sample = self.navdata.latest
        if sample is not None and sample.t_received > self.t_request:
            if sample.control_state == ControlState.LANDED and not sample.flying:
                self.feedback_message = "landed"
                return Status.SUCCESS
            if sample.emergency and not sample.control_state.airborne:
                self.feedback_message = "down after an emergency cut-out"
                return Status.SUCCESS
            self.feedback_message = f"landing ({sample.control_state.name}, {sample.altitude:.2f} m)"
        else:
            self.feedback_message = "landing requested, waiting for navdata"
        if now - self.t_request >= self.timeout:
            self.feedback_message = f"not landed {self.timeout:.1f} s after the landing request"
            return Status.FAILURE
        return Status.RUNNING


class Hover(Leaf):
    """Hold position with the firmware's hover mode for a while; fail if the drone is not airborne."""

    NODE_ID = "Hover"
    PORTS = (
        PortSpec("duration", "duration", default="3", description="how long to hover (s)"),
    )
    SERVICES = ("drone", "clock", "navdata")
    DESCRIPTION = "Send the hover command for `duration`; FAILURE if navdata shows the drone not airborne"

    def __init__(self, name: str, *, ports: PortValues, drone: Drone, clock: SupportsNow,
                 navdata: NavdataCache):
        super().__init__(name, ports=ports)
        self.drone = drone
        self.clock = clock
        self.navdata = navdata
        self.t_start = 0.0
        self.duration = 0.0

    def initialise(self) -> None:
        self.duration = self.ports.get("duration")
        self.t_start = self.clock.now()

    def update(self) -> Status:
        sample = self.navdata.latest
        if sample is None or not sample.control_state.airborne or sample.control_state == ControlState.LANDING:
            state = "no navdata" if sample is None else sample.control_state.name
            self.feedback_message = f"cannot hover: drone not airborne ({state})"
            return Status.FAILURE
        self.drone.send(Command.hover_command())
        elapsed = self.clock.now() - self.t_start
        if elapsed >= self.duration:
            self.feedback_message = f"hovered {elapsed:.2f} s"
            return Status.SUCCESS
        self.feedback_message = f"hovering {elapsed:.1f}/{self.duration:.1f} s"
        return Status.RUNNING
