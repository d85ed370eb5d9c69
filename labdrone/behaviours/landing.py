"""Landing leaves: switch to the bottom camera and find the pad, align above its centre.

Thesis §3.8.2 stages 5-6: over home the drone looks down, detects the landing pad by the same
template/ECC/SIFT pipeline as the instrument, and the pad's homography — the pad's pose is the
world origin by the lab's convention — localises the drone for the final alignment; then `Land`.
"""

from __future__ import annotations

import math

from py_trees.common import Status

from labdrone.autopilot import Setpoint
from labdrone.bt.ports import PortSpec
from labdrone.drone.types import CameraId

from .mission_leaf import FlightLeaf, new_results

__all__ = ["FindPad", "AlignOverPad"]

PAD = "pad"


class FindPad(FlightLeaf):
    """Hold position, bottom camera on, until the pad is detected in ``confirm`` consecutive frames."""

    NODE_ID = "FindPad"
    PORTS = (
        PortSpec("confirm", "int", default="3", minimum=1, maximum=30, description="consecutive detections"),
        PortSpec("timeout", "duration", default="15", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Bottom camera; hold position until the landing pad is detected"

    def initialise(self) -> None:
        m = self.mission
        self.confirm, self.timeout = self.ports.get("confirm"), self.ports.get("timeout")
        self.t0 = m.now()
        self.streak = 0
        target = m.autopilot.target
        if target is None:
            x = m.state().x
            target = Setpoint(float(x[0]), float(x[1]), float(x[2]), float(x[8]))
        m.request_perception(PAD, CameraId.BOTTOM)
        m.set_target(target)

    def update(self) -> Status:
        m = self.mission
        view = new_results(self, PAD)
        if view is not None:
            self.streak = self.streak + 1 if view.result.found else 0
        if self.streak >= self.confirm:
            self.feedback_message = f"pad found ({m.track.result.method.value}, {m.track.result.distance:.2f} m)"
            return Status.SUCCESS
        if m.now() - self.t0 > self.timeout:
            self.feedback_message = f"pad not found within {self.timeout:.0f} s"
            return Status.FAILURE
        self.feedback_message = "looking for the pad"
        return Status.RUNNING


class AlignOverPad(FlightLeaf):
    """Fly above the pad centre at ``altitude`` and hold it within ``tolerance`` for ``hold`` s,
    localised by the pad's homography."""

    NODE_ID = "AlignOverPad"
    PORTS = (
        PortSpec("altitude", "float", default="1.2", minimum=0.5, maximum=3.0, description="height above the pad (m)"),
        PortSpec("tolerance", "float", default="0.05", minimum=0.01, maximum=0.5, description="horizontal error (m)"),
        PortSpec("hold", "duration", default="1.0", description="time within tolerance (s)"),
        PortSpec("max_speed", "float", default="0.1", minimum=0.0, description="largest horizontal speed (m/s)"),
        PortSpec("timeout", "duration", default="25", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Align above the pad centre (pad homography localises); SUCCESS when held within tolerance"

    def initialise(self) -> None:
        m = self.mission
        p = self.ports
        self.tolerance, self.hold, self.timeout = p.get("tolerance"), p.get("hold"), p.get("timeout")
        self.max_speed = p.get("max_speed")
        self.t0 = m.now()
        self.t_in = math.nan
        pad = m.landmarks[PAD]
        self.altitude = p.get("altitude")
        home_yaw = math.radians(m.lab.home.yaw_deg)
        self.setpoint = Setpoint(float(pad[0, 3]), float(pad[1, 3]), float(pad[2, 3]) + self.altitude, home_yaw)
        m.request_perception(PAD, CameraId.BOTTOM)
        m.set_target(self.setpoint, force_new=True, precise=True)

    def update(self) -> Status:
        m = self.mission
        now = m.now()
        x = m.state().x
        err = math.hypot(x[0] - self.setpoint.x, x[1] - self.setpoint.y)
        tracked = m.fresh_track(PAD, 0.5) is not None
        ok = (tracked and err <= self.tolerance and abs(x[2] - self.setpoint.z) < 0.15
              and math.hypot(x[3], x[4]) <= self.max_speed)
        if ok:
            if math.isnan(self.t_in):
                self.t_in = now
            if now - self.t_in >= self.hold:
                self.feedback_message = f"aligned within {err:.3f} m"
                return Status.SUCCESS
        else:
            self.t_in = math.nan
        if now - self.t0 > self.timeout:
            seen = "seen" if tracked else "unseen"
            self.feedback_message = f"not aligned within {self.timeout:.0f} s (error {err:.2f} m, pad {seen})"
            return Status.FAILURE
        self.feedback_message = f"aligning: {err:.3f} m off the pad centre"
        return Status.RUNNING
