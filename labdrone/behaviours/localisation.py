"""Localisation stage leaves: the scale manoeuvre, the stage marker, localisation conditions.

Thesis §3.8.2 stage 1: after take-off the monocular map's scale is unknown; a slow, steady up
and down manoeuvre gives the ultrasound/visual height pairs of eq. 3.9-3.11 until the scale
estimate is good, and only then does the world source correct the EKF.
"""

from __future__ import annotations

from py_trees.common import Status

from labdrone.autopilot import Setpoint
from labdrone.bt.ports import PortSpec

from .mission_leaf import FlightLeaf, MissionLeaf

__all__ = ["SetStage", "InitialiseLocalisation", "MapScaleGood", "LocalisationAlive"]

_STAGES = ("IDLE", "INITIALISE", "DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "LAND", "TEACHER_CALL",
           "FAILSAFE", "EMERGENCY")


class SetStage(MissionLeaf):
    """Enter a mission stage (terminal progress, telemetry custom_mode, flight record)."""

    NODE_ID = "SetStage"
    PORTS = (PortSpec("stage", "enum", choices=_STAGES, description="stage name (MAVLink custom_mode map)"),)
    DESCRIPTION = "Enter a mission stage; always SUCCESS"

    def update(self) -> Status:
        stage = self.ports.get("stage")
        self.mission.set_stage(stage)
        self.feedback_message = stage
        return Status.SUCCESS


class InitialiseLocalisation(FlightLeaf):
    """Fly slowly and steadily up and down at the take-off position until the map scale is good
    and the world source corrects the filter.

    The height set-point moves between ``low`` and ``high`` at ``speed`` (a ramp, not a step):
    the drone climbs and descends at a steady vertical speed, so the ultrasound/visual height
    pairs of eq. 3.9-3.11 are spread evenly over the range and none is taken in the fast part of
    a step response (where the ultrasound and the map's frames are furthest apart in time). A
    leg reverses when the estimate is within 8 cm of its end.
    """

    NODE_ID = "InitialiseLocalisation"
    PORTS = (
        PortSpec("low", "float", default="1.0", minimum=0.4, maximum=3.0, description="lower height (m)"),
        PortSpec("high", "float", default="1.7", minimum=0.5, maximum=3.0, description="upper height (m)"),
        PortSpec("speed", "float", default="0.25", minimum=0.05, maximum=0.7,
                 description="vertical speed of the height set-point (m/s)"),
        PortSpec("timeout", "duration", default="60", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Scale manoeuvre (steady up/down) until the map scale is good and the world source fuses; FAILURE on timeout"

    REVERSE_M = 0.08
    """A leg ends when the height estimate is this close to its end (m)."""

    def initialise(self) -> None:
        self.low, self.high = self.ports.get("low"), self.ports.get("high")
        if not self.high - self.low >= 0.3:
            raise ValueError(f"InitialiseLocalisation: high - low must be >= 0.3 m; got {self.low} .. {self.high}")
        self.speed = self.ports.get("speed")
        self.timeout = self.ports.get("timeout")
        self.t0 = self.mission.now()
        x = self.mission.state().x
        self.hold = (float(x[0]), float(x[1]), float(x[8]))
        self.going_up = True
        self.legs = 0
        self._start_leg(float(x[2]))

    def _start_leg(self, z_from: float) -> None:
        self.leg_t0, self.leg_z0 = self.mission.now(), z_from
        self._set(z_from)

    def _set(self, z: float) -> None:
        self.mission.set_target(Setpoint(self.hold[0], self.hold[1], z, self.hold[2]))

    def update(self) -> Status:
        m = self.mission
        est = m.estimator
        scale = est.map_scale
        if scale.good and est.active_source == "world":
            self.feedback_message = f"map scale {scale.scale:.3f} (+-{100 * scale.accuracy:.1f} %), world source fused"
            m.note("scale_good", scale=float(scale.scale), accuracy=float(scale.accuracy), legs=self.legs)
            return Status.SUCCESS
        now = m.now()
        if now - self.t0 > self.timeout:
            self.feedback_message = (f"map scale not good after {self.timeout:.0f} s ({scale.kept} samples, "
                                     f"accuracy {scale.accuracy:.3f})")
            return Status.FAILURE
        end = self.high if self.going_up else self.low
        z = float(m.state().x[2])
        if abs(z - end) < self.REVERSE_M:
            self.going_up = not self.going_up
            self.legs += 1
            self._start_leg(end)
        else:
            step = self.speed * (now - self.leg_t0)
            ref = min(self.leg_z0 + step, end) if self.going_up else max(self.leg_z0 - step, end)
            self._set(ref)
        self.feedback_message = f"scale manoeuvre leg {self.legs}, {scale.kept} samples"
        return Status.RUNNING


class MapScaleGood(MissionLeaf):
    """SUCCESS while the map-scale estimate is good."""

    NODE_ID = "MapScaleGood"
    KIND = "Condition"
    DESCRIPTION = "SUCCESS if the map scale estimate is good (accuracy within its bound)"

    def update(self) -> Status:
        scale = self.mission.estimator.map_scale
        self.feedback_message = f"scale {scale.scale:.3f}, accuracy {scale.accuracy:.3f}"
        return Status.SUCCESS if scale.good else Status.FAILURE


class LocalisationAlive(MissionLeaf):
    """FAILURE once localisation, after it was first established, has been lost entirely (no pose
    source corrected the filter) for more than ``max_lost`` seconds; SUCCESS otherwise."""

    NODE_ID = "LocalisationAlive"
    KIND = "Condition"
    PORTS = (PortSpec("max_lost", "duration", default="3",
                      description="longest accepted time without any pose source (s)"),)
    DESCRIPTION = "FAILURE when no pose source has corrected the EKF for max_lost s (after the first fix)"

    def update(self) -> Status:
        m = self.mission
        lost = m.localisation_lost_s(m.now())
        limit = self.ports.get("max_lost")
        self.feedback_message = f"no pose source for {lost:.1f} s (max {limit:.1f} s)" if lost else "localised"
        return Status.SUCCESS if lost <= limit else Status.FAILURE
