"""Leaves of the map-less inspection: the real AR.Drone 2.0 has no world (SLAM) source.

With a map source (the simulator's PTAM-like sensor model) stage 1 is the scale manoeuvre
(`InitialiseLocalisation`) and the world source carries the pose between landmarks. Without one
the world frame is anchored by the landing pad, whose centre is the world origin by the lab's
convention and on which the drone starts:

- `HasMapSource` lets one tree choose between the two (``IfThenElse``);
- `PadFix` replaces the scale manoeuvre: hover above the take-off point, bottom camera, until the
  pad's homography (metric: the pad's physical size) has corrected the EKF for ``confirm`` frames
  in a row, then the front camera;
- between landmark fixes the EKF runs on navdata alone (velocities, yaw, ultrasound);
  `DeadReckoningBounded` is the guard that allows it for a bounded time since the last fix;
- `PlaceInstrument` places the instrument from the dead-reckoned pose and keeps the lab's prior
  pose as the landmark when the measurement agrees with it within the odometry's expected drift
  (the instrument's homography then re-anchors the pose in the lab frame for the way home), the
  measured one when it does not (the instrument was moved);
- `LeaveInstrument` backs away from the instrument with its homography still localising, to a
  viewing distance from which the way home crosses floor the firmware's optical flow can see
  (the default lab's floor is plain under the stand-off point: the navdata velocities there are
  inertial dead reckoning the filter must ignore, and the position uncertainty grows ~0.6 m/s).
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from labdrone.autopilot import Setpoint, fronto_parallel_camera_to_object, landmark_setpoint
from labdrone.bt.ports import PortSpec
from labdrone.drone.types import CameraId
from labdrone.geometry import rotation_angle

from .inspection import LocaliseInstrument, average_transform
from .mission_leaf import FlightLeaf, MissionLeaf, new_results

__all__ = ["HasMapSource", "DeadReckoningBounded", "PadFix", "PlaceInstrument", "LeaveInstrument"]

PAD = "pad"


class HasMapSource(MissionLeaf):
    """SUCCESS when a world (map) source can localise the drone between landmarks."""

    NODE_ID = "HasMapSource"
    KIND = "Condition"
    DESCRIPTION = "SUCCESS if a world (SLAM map) source exists; FAILURE on the real drone (navdata odometry only)"

    def update(self) -> Status:
        has = bool(self.mission.has_map_source)
        self.feedback_message = "map source" if has else "no map source: odometry between landmark fixes"
        return Status.SUCCESS if has else Status.FAILURE


class DeadReckoningBounded(MissionLeaf):
    """FAILURE once the filter has run on navdata odometry alone for more than ``max_s`` seconds
    since the last landmark fix (before the first fix: since the drone left the pad)."""

    NODE_ID = "DeadReckoningBounded"
    KIND = "Condition"
    PORTS = (PortSpec("max_s", "duration", default="0",
                      description="longest odometry-only time since the last landmark fix (s); "
                                  "0: the lab's [mission] max_dead_reckoning_s"),)
    DESCRIPTION = "FAILURE when no landmark has corrected the EKF for max_s s (navdata odometry only)"

    def update(self) -> Status:
        m = self.mission
        limit = self.ports.get("max_s") or m.max_dead_reckoning_s
        flown = m.dead_reckoning_s(m.now())
        self.feedback_message = f"odometry for {flown:.1f} s (max {limit:.1f} s)" if flown else "landmark fix"
        return Status.SUCCESS if flown <= limit else Status.FAILURE


class PadFix(FlightLeaf):
    """Climb to ``altitude`` above the take-off point (the pad), bottom camera on, until the pad's
    homography has corrected the EKF in ``confirm`` consecutive frames; then the front camera.
    FAILURE at once when the lab's home is not on the pad (the odometry starts from home).

    The drone's pose before the fix is navdata odometry from the start on the pad; the fix makes
    it metric in the pad's (the world's) frame.
    """

    NODE_ID = "PadFix"
    PORTS = (
        PortSpec("altitude", "float", default="1.3", minimum=0.5, maximum=3.0, description="height above the pad (m)"),
        PortSpec("confirm", "int", default="10", minimum=1, maximum=120,
                 description="consecutive frames whose pad pose corrected the EKF"),
        PortSpec("timeout", "duration", default="15", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Hover over the pad, bottom camera, until the pad homography has fixed the EKF; then the front camera"

    def initialise(self) -> None:
        m, p = self.mission, self.ports
        self.confirm, self.timeout = p.get("confirm"), p.get("timeout")
        self.t0 = m.now()
        self.streak = 0
        pad = m.landmarks[PAD]
        home = m.lab.home
        # the odometry before the fix starts from the lab's home; it must be on the pad for the
        # pad to be under the camera after take-off
        self.off_pad = math.hypot(home.position_m[0] - pad[0, 3], home.position_m[1] - pad[1, 3])
        self.setpoint = None
        if self.off_pad > 0.5 * m.lab.pad.size_m:
            return
        self.setpoint = Setpoint(float(pad[0, 3]), float(pad[1, 3]), float(pad[2, 3]) + p.get("altitude"),
                                 math.radians(home.yaw_deg))
        m.request_perception(PAD, CameraId.BOTTOM)
        m.set_target(self.setpoint, force_new=True)

    def update(self) -> Status:
        m = self.mission
        if self.setpoint is None:
            self.feedback_message = (f"the lab's home is {self.off_pad:.2f} m from the pad centre: without a map "
                                     f"source the drone must start on the pad (within {0.5 * m.lab.pad.size_m:.2f} m)")
            return Status.FAILURE
        view = new_results(self, PAD)
        if view is not None:
            fused = view.result.found and m.switch.feeds(PAD) and m.estimator.active_source == PAD
            self.streak = self.streak + 1 if fused else 0
        if self.streak >= self.confirm:
            x = m.state().x
            self.feedback_message = f"pad fix: {self.streak} frames, at ({x[0]:+.2f}, {x[1]:+.2f}, {x[2]:.2f}) m"
            m.note("pad_fix", frames=self.streak, position=[float(v) for v in x[0:3]])
            m.stop_perception()
            m.drone.select_camera(CameraId.FRONT)
            return Status.SUCCESS
        if m.now() - self.t0 > self.timeout:
            self.feedback_message = f"no pad fix within {self.timeout:.0f} s ({self.streak} frames in a row)"
            return Status.FAILURE
        self.feedback_message = f"pad fix: {self.streak}/{self.confirm} frames"
        return Status.RUNNING


class PlaceInstrument(LocaliseInstrument):
    """Hold position while ``samples`` frames place the instrument in the world from the
    dead-reckoned pose (at each image's capture time) and the homography; then store as its
    landmark the lab's prior pose if the mean placement is within ``max_offset`` m and
    ``max_angle`` deg of it (the difference is the odometry's drift since the last fix, which the
    instrument's homography then removes), else the mean placement (the instrument was moved)."""

    NODE_ID = "PlaceInstrument"
    PORTS = LocaliseInstrument.PORTS[:3] + (
        PortSpec("max_offset", "float", default="0.6", minimum=0.0, maximum=5.0,
                 description="largest distance of the placement from the prior kept as odometry drift (m)"),
        PortSpec("max_angle", "float", default="10", minimum=0.0, maximum=90.0,
                 description="largest angle of the placement from the prior kept as odometry drift (deg)"),
    ) + LocaliseInstrument.PORTS[3:]
    DESCRIPTION = "Place the instrument by odometry; the lab prior is its landmark when they agree, else the placement"

    def initialise(self) -> None:
        super().initialise()
        self.max_offset, self.max_angle = self.ports.get("max_offset"), math.radians(self.ports.get("max_angle"))
        self.prior = self.mission.lab.instrument(self.instrument).plane_to_world(0.0)

    def _placeable(self) -> bool:
        return True  # dead reckoning: no pose source is expected here

    def _landmark(self, placements: list[np.ndarray], spread: float) -> tuple[np.ndarray, dict, str]:
        measured = average_transform(placements)
        offset = float(np.linalg.norm(measured[:3, 3] - self.prior[:3, 3]))
        angle = rotation_angle(self.prior[:3, :3].T @ measured[:3, :3])
        drift = offset <= self.max_offset and angle <= self.max_angle
        kept = "the lab's prior (odometry drift)" if drift else "the placement (moved from the prior)"
        return (self.prior if drift else measured,
                {"source": "prior" if drift else "measured", "offset": offset, "angle_deg": math.degrees(angle)},
                f"{self.instrument} {offset:.2f} m, {math.degrees(angle):.1f} deg off: {kept}")


class LeaveInstrument(FlightLeaf):
    """Back away to the view of the instrument's landmark at ``distance`` m, keeping it tracked
    (its homography localises the drone on the way); SUCCESS once there, or at once when the
    instrument has no landmark or is not in view (nothing to localise the way by)."""

    NODE_ID = "LeaveInstrument"
    PORTS = (
        PortSpec("instrument", "str", description="lab instrument name"),
        PortSpec("distance", "float", default="2.6", minimum=0.5, maximum=4.5, description="camera distance (m)"),
        PortSpec("timeout", "duration", default="20", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Back away from the instrument to a viewing distance, localised by its homography"

    def initialise(self) -> None:
        m = self.mission
        self.instrument = self.ports.get("instrument")
        self.timeout = self.ports.get("timeout")
        self.t0 = m.now()
        landmark = m.landmarks.get(self.instrument)
        self.setpoint = None
        if landmark is None or m.fresh_track(self.instrument, 0.5) is None:
            return
        view = fronto_parallel_camera_to_object(self.ports.get("distance"))
        self.setpoint = landmark_setpoint(landmark, view, m.camera_to_body[CameraId.FRONT]).setpoint
        m.request_perception(self.instrument, CameraId.FRONT)
        m.set_target(self.setpoint, force_new=True)

    def update(self) -> Status:
        m = self.mission
        if self.setpoint is None:
            self.feedback_message = f"{self.instrument} not in view: nothing to back away from"
            return Status.SUCCESS
        now = m.now()
        if m.autopilot.reached(now):
            self.feedback_message = f"at {self.ports.get('distance'):.1f} m from {self.instrument}"
            return Status.SUCCESS
        if now - self.t0 > self.timeout:
            self.feedback_message = f"viewing distance not reached within {self.timeout:.0f} s"
            return Status.FAILURE
        self.feedback_message = f"{m.autopilot.status.distance:.2f} m to the viewing distance"
        return Status.RUNNING
