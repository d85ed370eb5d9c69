"""Navigation leaves: fly to a world pose, go home at a higher altitude, hold a pose.

They give the autopilot a world `Setpoint` and judge arrival by its reached rule
(`Autopilot.reached`: within the entry region, then held for the stay time); the pose is the
estimator's, whatever source corrects it.
"""

from __future__ import annotations

import math

from py_trees.common import Status

from labdrone.autopilot import Setpoint
from labdrone.bt.ports import PortSpec

from .mission_leaf import FlightLeaf

__all__ = ["FlyTo", "GoHome"]


class FlyTo(FlightLeaf):
    """Fly to (x, y, z, yaw) in the world; SUCCESS once reached, FAILURE on timeout."""

    NODE_ID = "FlyTo"
    PORTS = (
        PortSpec("x", "float", description="m, world"),
        PortSpec("y", "float", description="m, world"),
        PortSpec("z", "float", minimum=0.2, maximum=3.0, description="m, world (above the start floor)"),
        PortSpec("yaw_deg", "float", default="0", description="heading (deg, positive = left)"),
        PortSpec("timeout", "duration", default="30", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Autopilot to a world pose; SUCCESS when reached (held for the stay time)"

    def initialise(self) -> None:
        p = self.ports
        self.setpoint = Setpoint(p.get("x"), p.get("y"), p.get("z"), math.radians(p.get("yaw_deg")))
        self.timeout = p.get("timeout")
        self.t0 = self.mission.now()
        self.mission.set_target(self.setpoint, force_new=True)

    def update(self) -> Status:
        m = self.mission
        now = m.now()
        if m.autopilot.reached(now):
            self.feedback_message = f"reached ({m.autopilot.status.distance:.2f} m)"
            return Status.SUCCESS
        if now - self.t0 > self.timeout:
            self.feedback_message = f"not reached within {self.timeout:.0f} s ({m.autopilot.status.reason})"
            return Status.FAILURE
        self.feedback_message = f"{m.autopilot.status.distance:.2f} m to go ({m.autopilot.status.mode})"
        return Status.RUNNING


class GoHome(FlightLeaf):
    """Climb to ``altitude`` where the drone is, then fly above the lab's home at that altitude."""

    NODE_ID = "GoHome"
    PORTS = (
        PortSpec("altitude", "float", default="1.8", minimum=0.5, maximum=3.0, description="return height (m)"),
        PortSpec("timeout", "duration", default="45", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Climb, then fly above home at the return altitude; SUCCESS when reached"

    def initialise(self) -> None:
        m = self.mission
        self.altitude = self.ports.get("altitude")
        self.timeout = self.ports.get("timeout")
        self.t0 = m.now()
        m.stop_perception()
        x = m.state().x
        home = m.lab.home
        self.home = Setpoint(home.position_m[0], home.position_m[1], self.altitude, math.radians(home.yaw_deg))
        self.climbing = float(x[2]) < self.altitude - 0.25
        if self.climbing:
            m.set_target(Setpoint(float(x[0]), float(x[1]), self.altitude, float(x[8])), force_new=True)
        else:
            m.set_target(self.home, force_new=True)

    def update(self) -> Status:
        m = self.mission
        now = m.now()
        if now - self.t0 > self.timeout:
            self.feedback_message = f"home not reached within {self.timeout:.0f} s ({m.autopilot.status.reason})"
            return Status.FAILURE
        if self.climbing:
            if float(m.state().x[2]) > self.altitude - 0.15:
                self.climbing = False
                m.set_target(self.home, force_new=True)
            self.feedback_message = f"climbing to {self.altitude:.1f} m"
            return Status.RUNNING
        if m.autopilot.reached(now):
            self.feedback_message = "above home"
            return Status.SUCCESS
        self.feedback_message = f"{m.autopilot.status.distance:.2f} m from home"
        return Status.RUNNING
