"""Failsafe and ground-command leaves: ground link, commands requested, failsafe marker, motors off.

Ground commands (MAVLink, `labdrone.telemetry`) reach the tree only through the root blackboard:
the mission pipeline writes ``ground_<kind>`` (the command's time) for each accepted command, and
`CommandRequested` reads it.
"""

from __future__ import annotations

from py_trees.common import Status

from labdrone.bt.ports import PortSpec

from .mission_leaf import MissionLeaf

__all__ = ["GroundLinkAlive", "CommandRequested", "SetFailsafe", "MotorsOff"]

_KINDS = ("mission_start", "return_home", "land", "arm", "disarm", "emergency_stop", "flight_termination",
          "set_stage", "inspect_instrument", "call_teacher", "release_teacher")


class GroundLinkAlive(MissionLeaf):
    """SUCCESS unless the MAVLink ground station, once seen, has been silent past its timeout
    (no telemetry in this run: SUCCESS, there is no link to lose)."""

    NODE_ID = "GroundLinkAlive"
    KIND = "Condition"
    DESCRIPTION = "FAILURE when the ground station's heartbeats stopped (after one was seen)"

    def update(self) -> Status:
        bridge = self.mission.bridge
        if bridge is None:
            self.feedback_message = "no telemetry link"
            return Status.SUCCESS
        lost = bridge.ground_link_lost(self.mission.now())
        self.feedback_message = "ground link lost" if lost else "ground link ok"
        return Status.FAILURE if lost else Status.SUCCESS


class CommandRequested(MissionLeaf):
    """SUCCESS if the ground asked for ``kind``. The abort requests (land, return home, emergency
    stop, termination) stay requested for the rest of the run: the guard that halts the mission
    and the failsafe that then picks the branch read the same request. With ``consume`` the
    request is taken off the blackboard when this node reports it, so each one counts once
    (e.g. a MISSION_START that starts one inspection, after which the next needs a new request).
    """

    NODE_ID = "CommandRequested"
    KIND = "Condition"
    PORTS = (PortSpec("kind", "enum", choices=_KINDS, description="ground command kind"),
             PortSpec("consume", "bool", default="false", description="take the request off when reported"))
    DESCRIPTION = "SUCCESS if a ground command of this kind was received (blackboard ground_<kind>)"

    def update(self) -> Status:
        kind = self.ports.get("kind")
        root = self.ports.blackboard.root
        key = f"ground_{kind}"
        if root.contains(key):
            self.feedback_message = f"{kind} requested at {root.get(key):.2f} s"
            if self.ports.get("consume"):
                root.unset(key)
            return Status.SUCCESS
        self.feedback_message = f"no {kind} request"
        return Status.FAILURE


class SetFailsafe(MissionLeaf):
    """Record the active failsafe (telemetry STATUSTEXT, summary, exit reason) and enter FAILSAFE."""

    NODE_ID = "SetFailsafe"
    PORTS = (PortSpec("reason", "str", description="which failsafe, e.g. low_battery"),)
    DESCRIPTION = "Mark the failsafe in effect; always SUCCESS"

    def update(self) -> Status:
        m = self.mission
        reason = self.ports.get("reason")
        if m.failsafe != reason:
            m.failsafe = reason
            m.note("failsafe", reason=reason)
            m.set_stage("EMERGENCY" if reason == "emergency" else "FAILSAFE")
        self.feedback_message = reason
        return Status.SUCCESS


class MotorsOff(MissionLeaf):
    """Cut the motors now (AT*REF emergency): the last resort, the drone falls."""

    NODE_ID = "MotorsOff"
    DESCRIPTION = "Emergency motor cut-out; SUCCESS once sent"

    def update(self) -> Status:
        self.mission.release_control()
        self.mission.drone.emergency()
        self.feedback_message = "motors cut"
        return Status.SUCCESS
