"""Conditions on the drained navdata: battery, link freshness, airborne state.

Conditions answer at once (SUCCESS or FAILURE, never RUNNING), from `NavdataCache`; with no
navdata at all they fail, which is the safe answer for every one of them.
"""

from __future__ import annotations

from py_trees.common import Status

from labdrone.bt.base import Leaf, SupportsNow
from labdrone.bt.ports import PortSpec, PortValues
from labdrone.drone.types import ControlState

from .navdata import NavdataCache

__all__ = ["BatteryAbove", "NavdataAlive", "IsFlying"]


class BatteryAbove(Leaf):
    """SUCCESS while the newest navdata's battery fraction is above ``threshold``."""

    NODE_ID = "BatteryAbove"
    KIND = "Condition"
    PORTS = (
        PortSpec("threshold", "float", default="0.2", minimum=0.0, maximum=1.0,
                 description="battery fraction in [0, 1]"),
    )
    SERVICES = ("navdata",)
    DESCRIPTION = "SUCCESS if the battery fraction in the newest navdata is above threshold"

    def __init__(self, name: str, *, ports: PortValues, navdata: NavdataCache):
        super().__init__(name, ports=ports)
        self.navdata = navdata

    def update(self) -> Status:
        threshold = self.ports.get("threshold")
        sample = self.navdata.latest
        if sample is None:
            self.feedback_message = "no navdata yet"
            return Status.FAILURE
        self.feedback_message = f"battery {sample.battery:.0%} (threshold {threshold:.0%})"
        return Status.SUCCESS if sample.battery > threshold else Status.FAILURE


class NavdataAlive(Leaf):
    """SUCCESS while the newest navdata sample is at most ``max_age`` old."""

    NODE_ID = "NavdataAlive"
    KIND = "Condition"
    PORTS = (
        PortSpec("max_age", "duration", default="0.5",
                 description="largest accepted time since the newest sample arrived (s)"),
    )
    SERVICES = ("navdata", "clock")
    DESCRIPTION = "SUCCESS if navdata arrived within max_age"

    def __init__(self, name: str, *, ports: PortValues, navdata: NavdataCache, clock: SupportsNow):
        super().__init__(name, ports=ports)
        self.navdata = navdata
        self.clock = clock

    def update(self) -> Status:
        max_age = self.ports.get("max_age")
        age = self.navdata.age(self.clock.now())
        self.feedback_message = f"newest navdata {age:.2f} s old (max {max_age:.2f} s)"
        return Status.SUCCESS if age <= max_age else Status.FAILURE


class IsFlying(Leaf):
    """SUCCESS while the firmware reports an airborne control state other than LANDING."""

    NODE_ID = "IsFlying"
    KIND = "Condition"
    SERVICES = ("navdata",)
    DESCRIPTION = "SUCCESS if the newest navdata reports HOVERING, FLYING, TAKING_OFF, GOTO_FIX or LOOPING"

    def __init__(self, name: str, *, ports: PortValues, navdata: NavdataCache):
        super().__init__(name, ports=ports)
        self.navdata = navdata

    def update(self) -> Status:
        sample = self.navdata.latest
        if sample is None:
            self.feedback_message = "no navdata yet"
            return Status.FAILURE
        state = sample.control_state
        self.feedback_message = state.name
        return Status.SUCCESS if state.airborne and state != ControlState.LANDING else Status.FAILURE
