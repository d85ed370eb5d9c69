"""Instrument leaves: search (fly to a view of the lab's prior, yaw sweep), localise (store the
instrument as a world landmark), approach to the stand-off, inspect (hold it centred), and the
tracking condition.

Thesis §3.7.2: "given the homography transform and the pose of the drone ... the position of the
instrument in the map ... can serve as a localization landmark". The instrument's pose in the lab
description is only a prior where to look (it may have been moved); the landmark the mission flies
by is the one `LocaliseInstrument` measures from the drone's estimated pose and the homography.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from labdrone.autopilot import Setpoint, fronto_parallel_camera_to_object, landmark_setpoint
from labdrone.bt.ports import PortSpec
from labdrone.drone.types import CameraId
from labdrone.geometry import rotation_angle
from labdrone.perception import object_to_world_from_drone

from .mission_leaf import FlightLeaf, MissionLeaf, new_results

__all__ = ["SearchInstrument", "LocaliseInstrument", "ApproachInstrument", "InspectInstrument", "TrackingGood",
           "average_transform"]

_INSTRUMENT = PortSpec("instrument", "str", description="lab instrument name")


def _standoff_setpoint(mission, object_to_world, distance: float) -> Setpoint:
    view = fronto_parallel_camera_to_object(distance)
    return landmark_setpoint(object_to_world, view, mission.camera_to_body[CameraId.FRONT]).setpoint


def average_transform(transforms: list[np.ndarray]) -> np.ndarray:
    """Mean of rigid transforms (4, 4): mean translation, rotation = the orthonormal matrix nearest
    the mean rotation matrix (SVD; the chordal L2 mean)."""
    stack = np.asarray(transforms, dtype=float)
    u, _, vt = np.linalg.svd(stack[:, :3, :3].mean(axis=0))
    r = u @ vt
    if np.linalg.det(r) < 0.0:
        u[:, -1] *= -1.0
        r = u @ vt
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = stack[:, :3, 3].mean(axis=0)
    return out


class SearchInstrument(FlightLeaf):
    """Fly to a view of the instrument's prior pose while looking for it; if it is not found there,
    sweep the heading; SUCCESS once it is detected in ``confirm`` consecutive frames while the drone
    is steady (< 0.1 m/s, < 5 deg/s: the placement that follows needs a still camera)."""

    NODE_ID = "SearchInstrument"
    PORTS = (
        _INSTRUMENT,
        PortSpec("distance", "float", default="2.8", minimum=0.8, maximum=4.5, description="viewing distance (m)"),
        PortSpec("sweep_deg", "float", default="60", minimum=0, maximum=180,
                 description="largest heading offset (deg)"),
        PortSpec("step_deg", "float", default="20", minimum=5, maximum=90, description="heading step (deg)"),
        PortSpec("dwell", "duration", default="1.5", description="look this long at each heading (s)"),
        PortSpec("confirm", "int", default="3", minimum=1, maximum=30, description="consecutive detections needed"),
        PortSpec("timeout", "duration", default="60", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Fly to a view of the lab's prior, yaw sweep if unseen; SUCCESS when detected"

    def initialise(self) -> None:
        m, p = self.mission, self.ports
        self.instrument = p.get("instrument")
        prior = m.lab.instrument(self.instrument).plane_to_world(0.0)
        self.view = _standoff_setpoint(m, prior, p.get("distance"))
        step = math.radians(p.get("step_deg"))
        n = int(math.floor(math.radians(p.get("sweep_deg")) / step + 1e-9))
        self.offsets = [0.0] + [s * k * step for k in range(1, n + 1) for s in (1.0, -1.0)]
        self.dwell, self.confirm, self.timeout = p.get("dwell"), p.get("confirm"), p.get("timeout")
        self.t0 = m.now()
        self.phase = "approach"
        self.sweep_index = 0
        self.t_heading = math.nan
        self.streak = 0
        m.request_perception(self.instrument, CameraId.FRONT)
        m.set_target(self.view, force_new=True)

    def _heading(self, k: int) -> None:
        v = self.view
        self.mission.set_target(Setpoint(v.x, v.y, v.z, v.yaw + self.offsets[k]), force_new=True)
        self.t_heading = math.nan

    def update(self) -> Status:
        m = self.mission
        now = m.now()
        view = new_results(self, self.instrument)
        if view is not None:
            self.streak = self.streak + 1 if view.result.found else 0
        x = m.state().x
        steady = math.hypot(x[3], x[4]) < 0.1 and abs(x[9]) < math.radians(5.0)
        if self.streak >= self.confirm and steady:
            self.feedback_message = f"{self.instrument} detected ({m.track.result.method.value}, " \
                                    f"{m.track.result.distance:.2f} m)"
            m.note("instrument_detected", instrument=self.instrument, phase=self.phase)
            return Status.SUCCESS
        if now - self.t0 > self.timeout:
            self.feedback_message = f"{self.instrument} not found within {self.timeout:.0f} s"
            return Status.FAILURE
        if self.phase == "approach":
            if m.autopilot.reached(now):
                self.phase = "sweep"
                self.t_heading = now
            self.feedback_message = f"flying to the view of {self.instrument}"
            return Status.RUNNING
        st = m.autopilot.status
        if math.isnan(self.t_heading) and st.mode == "active" and abs(st.yaw_error) < math.radians(5.0):
            self.t_heading = now
        if not math.isnan(self.t_heading) and now - self.t_heading > self.dwell:
            self.sweep_index += 1
            if self.sweep_index >= len(self.offsets):
                self.feedback_message = f"{self.instrument} not seen over the whole sweep"
                return Status.FAILURE
            self._heading(self.sweep_index)
        self.feedback_message = f"sweeping: heading offset {math.degrees(self.offsets[self.sweep_index]):+.0f} deg"
        return Status.RUNNING


class LocaliseInstrument(FlightLeaf):
    """Hold position while ``samples`` frames place the instrument in the world (the drone pose
    estimated at each image's capture time and the homography), then store the mean as the
    instrument's landmark."""

    NODE_ID = "LocaliseInstrument"
    PORTS = (
        _INSTRUMENT,
        PortSpec("samples", "int", default="15", minimum=1, maximum=300, description="frames averaged"),
        PortSpec("max_spread", "float", default="0.15", minimum=0.0, description="largest sample std (m)"),
        PortSpec("timeout", "duration", default="10", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Place the tracked instrument in the world from several frames; store it as a landmark"

    def initialise(self) -> None:
        m = self.mission
        self.instrument = self.ports.get("instrument")
        self.n = self.ports.get("samples")
        self.max_spread = self.ports.get("max_spread")
        self.timeout = self.ports.get("timeout")
        self.t0 = m.now()
        self.placements: list[np.ndarray] = []
        x = m.state().x
        m.request_perception(self.instrument, CameraId.FRONT)
        m.set_target(Setpoint(float(x[0]), float(x[1]), float(x[2]), float(x[8])), force_new=True)

    def _placeable(self) -> bool:
        """Whether the drone's pose is localised enough to place the instrument from (a pose
        source corrects the filter)."""
        return self.mission.estimator.active_source != "none"

    def _landmark(self, placements: list[np.ndarray], spread: float) -> tuple[np.ndarray, dict, str]:
        """(landmark object_to_world, extra details for the "landmark" event, feedback) from the
        placements (at least ``samples``, spread within ``max_spread``): their mean."""
        landmark = average_transform(placements)
        where = np.round(landmark[:3, 3], 2).tolist()
        return landmark, {}, f"{self.instrument} at {where} (spread {spread:.3f} m)"

    def update(self) -> Status:
        m = self.mission
        view = new_results(self, self.instrument)
        if view is not None and view.result.found and self._placeable():
            self.placements.append(object_to_world_from_drone(
                view.result.object_to_camera, m.camera_to_body[CameraId.FRONT], m.body_to_world_at(view.t_capture)))
        if len(self.placements) >= self.n:
            centres = np.array([t[:3, 3] for t in self.placements])
            spread = float(np.sqrt(np.mean(np.sum((centres - centres.mean(axis=0)) ** 2, axis=1))))
            if spread > self.max_spread:
                self.placements = self.placements[len(self.placements) // 2:]  # drop the older half, measure on
                self.feedback_message = f"placements spread {spread:.2f} m > {self.max_spread:.2f} m"
                return Status.RUNNING
            landmark, detail, self.feedback_message = self._landmark(self.placements, spread)
            m.landmarks[self.instrument] = landmark
            m.note("landmark", name=self.instrument, position=landmark[:3, 3].tolist(), spread=spread, **detail)
            return Status.SUCCESS
        if m.now() - self.t0 > self.timeout:
            self.feedback_message = f"only {len(self.placements)}/{self.n} placements of {self.instrument}"
            return Status.FAILURE
        self.feedback_message = f"{len(self.placements)}/{self.n} placements"
        return Status.RUNNING


class ApproachInstrument(FlightLeaf):
    """Fly to the stand-off in front of the instrument's landmark (the homography takes over the
    localisation on the way, see `labdrone.executive.source_switch`); SUCCESS once the estimate
    has stayed within ``tolerance`` m and 3 deg of the stand-off view for ``hold`` s."""

    NODE_ID = "ApproachInstrument"
    PORTS = (
        _INSTRUMENT,
        PortSpec("standoff", "float", default="1.5", minimum=0.5, maximum=4.0, description="camera distance (m)"),
        PortSpec("tolerance", "float", default="0.04", minimum=0.01, maximum=0.5, description="position error (m)"),
        PortSpec("hold", "duration", default="1.0", description="time within tolerance (s)"),
        PortSpec("timeout", "duration", default="30", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Autopilot to the stand-off view of the instrument landmark; SUCCESS when held there"

    def initialise(self) -> None:
        m = self.mission
        self.instrument = self.ports.get("instrument")
        self.timeout = self.ports.get("timeout")
        self.tolerance, self.hold = self.ports.get("tolerance"), self.ports.get("hold")
        self.t0 = m.now()
        self.t_in = math.nan
        landmark = m.landmarks.get(self.instrument)
        self.setpoint = None if landmark is None else _standoff_setpoint(m, landmark, self.ports.get("standoff"))
        m.request_perception(self.instrument, CameraId.FRONT)
        if self.setpoint is not None:
            m.set_target(self.setpoint, force_new=True, precise=True)

    def update(self) -> Status:
        m = self.mission
        if self.setpoint is None:
            self.feedback_message = f"{self.instrument} has no landmark (LocaliseInstrument first)"
            return Status.FAILURE
        now = m.now()
        st = m.autopilot.status
        inside = (st.mode == "active" and st.distance <= self.tolerance and abs(st.yaw_error) <= math.radians(3.0)
                  and m.fresh_track(self.instrument, 0.5) is not None)
        if not inside:
            self.t_in = math.nan
        elif math.isnan(self.t_in):
            self.t_in = now
        elif now - self.t_in >= self.hold:
            self.feedback_message = f"at the stand-off ({st.distance:.3f} m)"
            return Status.SUCCESS
        if now - self.t0 > self.timeout:
            self.feedback_message = f"stand-off not reached within {self.timeout:.0f} s ({st.distance:.2f} m off)"
            return Status.FAILURE
        self.feedback_message = f"{st.distance:.2f} m to the stand-off (source {m.switch.mode})"
        return Status.RUNNING


class InspectInstrument(FlightLeaf):
    """Hold the stand-off view of the instrument until it has been *seen centred* for ``duration``
    seconds in all (the video streams meanwhile): only the ticks whose newest image shows the
    instrument within ``tolerance`` m of the optical axis and ``max_angle`` of square on count,
    judged from the tracker's own pose (what the student sees), not from the filter. FAILURE if
    it is out of the tracker's sight for ``lost_timeout`` s, or not done after ``timeout`` s.

    Halted while it runs (a teacher call pre-empts the mission, trees/teacher_call.xml), it keeps
    the centred time seen so far on the root blackboard (``inspect_centred_s_<instrument>``); the
    next inspection of that instrument starts from it, so a resumed inspection only adds what is
    missing. Ending (SUCCESS or FAILURE) forgets it.
    """

    NODE_ID = "InspectInstrument"
    PORTS = (
        _INSTRUMENT,
        PortSpec("standoff", "float", default="1.5", minimum=0.5, maximum=4.0, description="camera distance (m)"),
        PortSpec("duration", "duration", default="20", description="time to be seen centred (s)"),
        PortSpec("tolerance", "float", default="0.05", minimum=0.005, maximum=0.5,
                 description="largest offset of the instrument centre from the optical axis (m)"),
        PortSpec("max_angle", "float", default="5", minimum=0.5, maximum=45.0,
                 description="largest angle of the view from square on (deg)"),
        PortSpec("lost_timeout", "duration", default="8", description="FAILURE when untracked this long (s)"),
        PortSpec("timeout", "duration", default="0",
                 description="FAILURE when not done after this long (s); 0: 2 x duration + 30 s"),
    )
    DESCRIPTION = "Hold the instrument centred at the stand-off until seen centred for duration; SUCCESS then"
    FRESH_S = 0.1
    """How much older than the link's video latency plus the last tick period (s) an image may be
    for its pose to count a tick as centred: three frames at 30 fps. The latency is measured
    (`MissionContext.video_latency_s`: ~0.1 s in the simulator, more on a loaded machine or a
    real link) and the tick period added because a tick without a new frame checks the previous
    tick's pose, so a late but steady video still counts and a stalled one does not."""
    MAX_AGE_S = 0.5
    """Oldest image (s) that counts whatever the latency: the age at which the inspection calls
    the instrument untracked."""

    def initialise(self) -> None:
        m = self.mission
        p = self.ports
        self.instrument = p.get("instrument")
        self.duration = p.get("duration")
        self.tolerance = p.get("tolerance")
        self.max_angle = math.radians(p.get("max_angle"))
        self.lost_timeout = p.get("lost_timeout")
        self.timeout = p.get("timeout") or 2.0 * self.duration + 30.0
        self.t0 = m.now()
        self.t_seen = self.t_last = self.t0
        root = self.ports.blackboard.root
        key = self._progress_key()
        self.centred_s = 0.0
        if root.contains(key):  # an inspection of it was pre-empted: resume it
            self.centred_s = float(root.get(key))
            root.unset(key)
            m.note("inspect_resume", instrument=self.instrument, centred_s=self.centred_s)
        self.view = fronto_parallel_camera_to_object(p.get("standoff"))
        landmark = m.landmarks.get(self.instrument)
        self.setpoint = None if landmark is None else _standoff_setpoint(m, landmark, p.get("standoff"))
        m.request_perception(self.instrument, CameraId.FRONT)
        if self.setpoint is not None:
            m.set_target(self.setpoint, precise=True)
            m.note("inspect_start", instrument=self.instrument, standoff=p.get("standoff"))

    def _progress_key(self) -> str:
        return f"inspect_centred_s_{self.instrument}"

    def terminate(self, new_status: Status) -> None:
        if getattr(self, "setpoint", None) is not None:
            self.mission.note("inspect_end", instrument=self.instrument, status=new_status.name,
                              centred_s=self.centred_s)
            self.setpoint = None  # py_trees may stop a finished node again when its parent halts
            if new_status == Status.INVALID and self.status == Status.RUNNING:
                self.ports.blackboard.root.set(self._progress_key(), self.centred_s)  # pre-empted: resume later
        super().terminate(new_status)

    def centring(self, camera_to_object: np.ndarray) -> tuple[float, float]:
        """(offset of the camera from the instrument's axis (m), angle from square on (rad)) of a
        tracked pose, against the stand-off view."""
        offset = camera_to_object[:3, 3] - self.view[:3, 3]
        return math.hypot(offset[0], offset[1]), rotation_angle(self.view[:3, :3].T @ camera_to_object[:3, :3])

    def update(self) -> Status:
        m = self.mission
        if self.setpoint is None:
            self.feedback_message = f"{self.instrument} has no landmark"
            return Status.FAILURE
        now = m.now()
        dt, self.t_last = now - self.t_last, now
        if m.fresh_track(self.instrument, self.MAX_AGE_S) is not None:
            self.t_seen = now
        elif now - self.t_seen > self.lost_timeout:
            self.feedback_message = f"{self.instrument} untracked for {now - self.t_seen:.1f} s"
            return Status.FAILURE
        seen = m.fresh_track(self.instrument, min(self.MAX_AGE_S, m.video_latency_s() + dt + self.FRESH_S))
        if seen is not None:
            offset, angle = self.centring(seen.camera_to_object)
            if offset <= self.tolerance and angle <= self.max_angle:
                self.centred_s += dt
        if self.centred_s >= self.duration:
            self.feedback_message = f"seen centred {self.centred_s:.1f} s in {now - self.t0:.1f} s"
            return Status.SUCCESS
        if now - self.t0 > self.timeout:
            self.feedback_message = (f"seen centred only {self.centred_s:.1f} of {self.duration:.0f} s "
                                     f"in {self.timeout:.0f} s")
            return Status.FAILURE
        self.feedback_message = f"inspecting: seen centred {self.centred_s:.1f}/{self.duration:.0f} s"
        return Status.RUNNING


class TrackingGood(MissionLeaf):
    """SUCCESS while the tracker found ``target`` in an image at most ``max_age`` old."""

    NODE_ID = "TrackingGood"
    KIND = "Condition"
    PORTS = (
        PortSpec("target", "str", description="instrument name or 'pad'"),
        PortSpec("max_age", "duration", default="0.5", description="oldest accepted image (s)"),
    )
    DESCRIPTION = "SUCCESS if the target was found in a recent frame"

    def update(self) -> Status:
        result = self.mission.fresh_track(self.ports.get("target"), self.ports.get("max_age"))
        self.feedback_message = "tracked" if result is not None else "not tracked"
        return Status.SUCCESS if result is not None else Status.FAILURE
