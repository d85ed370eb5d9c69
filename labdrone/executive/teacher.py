"""The teacher call and the interventions beside the mission (thesis §4.7): the ``teacher`` service.

`TeacherService` is built once per run from the lab description (`attach_teacher`) and hung on
the mission context (``MissionContext.teacher``), where the teacher leaves
(`labdrone.behaviours.teacher`) find it. It owns

- the intervention policy (`labdrone.estimation.intervention.InterventionPolicy`, thresholds from
  ``[interventions]``), fed each tick with the student's decided state (the root blackboard's
  ``student_state``, written by `labdrone.executive.student.StudentFeed`). Each action goes to the
  root blackboard (``intervention_<kind>`` = its time, read by ``InterventionRequested``;
  ``student_needs_help`` while a confusion or frustration episode is on, read by
  ``StudentNeedsHelp``), to the ground station (STATUSTEXT), to the lab server (a JSON line,
  `labdrone.executive.lab_server`) and to the flight record (``intervention`` events);
- the call: who asked (the ground's ``ground_call_teacher`` from MAV_CMD_USER_2 param1 = 1, the
  policy's ``intervention_call_teacher``, or the same entry for the student's request,
  `student_asks`), when it started,
  when the hold began, how it ended; ending it takes every request off the blackboard (so the
  tree's call branch goes quiet and the mission resumes), announces it and writes it out;
- the face perception of the call: `TeacherFaceTracker` on the front camera's frames with the
  front camera's `CameraModel`, while a call leaf asks for it (`start_face`); the mission's
  pipeline then hands it each frame (`perceive`) instead of running an instrument tracker. Once
  the face is placed as the world landmark `TEACHER` (``MissionContext.landmarks``, by
  ``FindTeacherFace``), every face pose is a landmark-relative observation of the drone, fed to
  the EKF as the source `FACE` at the image's capture time (the estimator's delay compensation),
  when the source switch hands over to it: near (< ``SourceSwitch.near_m``) with a map source, at
  any distance without one -- the instrument's homography rule;
- the per-tick rows of the call for the flight record (`TeacherLog`): what the face servo saw.

The mission context calls `before_tick` at the end of its own before-tick work (after the ground
commands reached the blackboard) and `after_tick` after its flight-record row; the leaves call the
rest.

Ground truth is never read here (`labdrone.executive.teacher_record` does, for the record).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labdrone.behaviours.teacher import CALL_STAGES, FACE, TEACHER
from labdrone.drone.types import CameraId, Frame
from labdrone.estimation.intervention import Intervention, InterventionKind, InterventionPolicy
from labdrone.perception.faces.teacher_face import FaceFix, TeacherFaceTracker

from .lab_server import LabServerSink, open_lab_server

__all__ = ["TEACHER", "FACE", "CALL_STAGES", "REQUEST_KEYS", "RELEASE_KEY", "FaceView", "TeacherCall",
           "TeacherLog", "TeacherService", "attach_teacher"]

REQUEST_KEYS: tuple[str, ...] = ("ground_call_teacher", "intervention_call_teacher")
RELEASE_KEY = "ground_release_teacher"


@dataclass(frozen=True, eq=False)
class FaceView:
    """The newest face answer: the image's capture time (s) and the `FaceFix`."""

    t_capture: float
    fix: FaceFix


@dataclass
class TeacherCall:
    """One call: who asked, when it began and started holding (s), how it ended."""

    source: str
    t_start: float
    stage_before: str
    t_hold: float = math.nan
    t_end: float = math.nan
    reason: str = ""
    held: bool = False


@dataclass
class TeacherLog:
    """Per-tick rows of the face servo while a call runs, and the calls (append-only).

    ``rows`` columns: see `TeacherLog.COLUMNS` (distances in m, angles in deg; nan without a
    face in the newest image): the estimated camera-face distance, the offset of the face from
    the optical axis and its components (camera x right, y down), the angle of the camera from
    square on the face (horizontal), the face's yaw relative to the line of sight, whether the
    hold has begun, and the phase of the call.
    """

    COLUMNS = ("t", "face_found", "est_distance", "est_offset", "est_face_x", "est_face_y", "est_square_deg",
               "est_face_yaw_deg", "holding", "phase")
    rows: list[tuple] = field(default_factory=list)
    calls: list[TeacherCall] = field(default_factory=list)


class TeacherService:
    """The ``teacher`` service (module docstring).

    Parameters (keyword-only)
    ----------
    context : MissionContext
        The mission (estimator, switch, landmarks, blackboard, bridge, camera models).
    policy : InterventionPolicy or None
        None: no automatic intervention (``[interventions] enabled = false``).
    present : bool
        A teacher is in the lab (``[teacher] present``).
    server : LabServerSink or None
        The lab server.
    call_on_request : bool
        The student's own request calls the teacher.
    """

    def __init__(self, *, context: Any, policy: InterventionPolicy | None, present: bool,
                 server: LabServerSink | None = None, call_on_request: bool = True) -> None:
        self.context = context
        self.policy = policy
        self.present = bool(present)
        self.server = server
        self.call_on_request = call_on_request
        self.call: TeacherCall | None = None
        self.log = TeacherLog()
        self.view: FaceView | None = None
        self.perceiving = False
        self.phase = ""
        self.face_losses = 0
        self._tracker: TeacherFaceTracker | None = None
        self._needs_help = False
        self._server_error_noted = 0
        self._call_source = "policy"

    # ------------------------------------------------------------------ the policy
    def before_tick(self, t: float) -> None:
        """The student's decided state (blackboard ``student_state``) into the policy; its actions
        out (module docstring). Called at the end of ``MissionContext.before_tick``, before the
        student feed's hook: the policy acts on the state decided up to the previous tick (33 ms
        at 30 Hz; the thresholds are seconds)."""
        bb = self.context.blackboard
        if bb is None or self.policy is None:
            return
        state = bb.get("student_state") if bb.contains("student_state") else None
        for action in self.policy.update(t, state):
            self._act(action)
        if self.policy.needs_help != self._needs_help or not bb.contains("student_needs_help"):
            self._needs_help = self.policy.needs_help
            bb.set("student_needs_help", self._needs_help)

    def student_asks(self, t: float) -> None:
        """The student asked for the teacher (the lab server, the student's page)."""
        if self.policy is not None:
            for action in self.policy.student_asks(t):
                self._act(action)
        elif self.call_on_request:
            self._act(Intervention(t, InterventionKind.CALL_TEACHER, "request", 0.0,
                                   "the student asked for the teacher"))

    def _act(self, action: Intervention) -> None:
        ctx = self.context
        call = action.kind is InterventionKind.CALL_TEACHER
        if call and not self.present:
            ctx.note("intervention_refused", kind=action.kind.value, why="no teacher in the lab")
            self._status(f"Intervention: no teacher in the lab ({action.reason})")
            return
        ctx.note("intervention", **action.as_dict())
        if ctx.blackboard is not None:
            ctx.blackboard.set(f"intervention_{action.kind.value}", action.t)
        if call:
            self._call_source = "student" if action.state == "request" else "policy"
        self._status(f"Intervention {action.kind.value}: {action.reason}")
        self._to_server(action.t, "intervention", action.as_dict())

    # ------------------------------------------------------------------ the call
    def requested_by(self) -> str:
        """Who asks for a call now ("ground", "policy", "student"), or ""."""
        bb = self.context.blackboard
        if bb is None:
            return ""
        if bb.contains("ground_call_teacher"):
            return "ground"
        return self._call_source if bb.contains("intervention_call_teacher") else ""

    def begin_call(self, t: float) -> TeacherCall:
        """A call starts now (the tree entered it): remembered, announced."""
        ctx = self.context
        self.call = TeacherCall(source=self.requested_by() or "tree", t_start=t, stage_before=ctx.stage)
        self.log.calls.append(self.call)
        ctx.note("teacher_call_start", source=self.call.source, pre_empted=self.call.stage_before)
        self._status(f"Teacher call: started ({self.call.source}), {self.call.stage_before} pre-empted")
        self._to_server(t, "teacher_call", {"event": "start", "source": self.call.source,
                                             "pre_empted": self.call.stage_before})
        return self.call

    def hold_started(self, t: float) -> None:
        """The drone is at the stand-off in front of the face: the call's hold begins."""
        if self.call is not None and math.isnan(self.call.t_hold):
            self.call.t_hold = t
            self.context.note("teacher_call_hold", t_hold=t)
            self._status("Teacher call: holding in front of the teacher")
            self._to_server(t, "teacher_call", {"event": "hold"})

    def end_call(self, t: float, reason: str, *, held: bool = False) -> None:
        """The call is over (held its time, released, failed or pre-empted): every request comes
        off the blackboard, the face perception stops, the end is announced."""
        bb = self.context.blackboard
        if bb is not None:
            for key in REQUEST_KEYS + (RELEASE_KEY,):
                if bb.contains(key):
                    bb.unset(key)
        self.stop_face(t)
        call = self.call
        if call is None:
            return
        self.call = None
        call.t_end, call.reason, call.held = t, reason, held
        held_s = 0.0 if math.isnan(call.t_hold) else t - call.t_hold
        self.context.note("teacher_call_end", reason=reason, held=held, held_s=held_s, source=call.source)
        self._status(f"Teacher call: ended ({reason})")
        self._to_server(t, "teacher_call", {"event": "end", "reason": reason, "held_s": round(held_s, 2)})

    def released(self) -> bool:
        """The ground released the call (USER_2 param1 = 0)."""
        bb = self.context.blackboard
        return bb is not None and bb.contains(RELEASE_KEY)

    # ------------------------------------------------------------------ the face
    @property
    def tracker(self) -> TeacherFaceTracker:
        """The face tracker of the front camera, built on first use (dlib's detector and landmark
        model load in about a second; `attach_teacher` builds it before a real flight)."""
        if self._tracker is None:
            self._tracker = TeacherFaceTracker(self.context.camera_model(CameraId.FRONT))
        return self._tracker

    def start_face(self) -> None:
        """Run the face tracker on the front camera's frames from the next tick on (no instrument
        tracker meanwhile)."""
        ctx = self.context
        ctx.stop_perception()
        if not self.perceiving:
            self.tracker.reset()
            self.view = None
        self.perceiving = True
        if ctx.drone.camera != CameraId.FRONT:
            ctx.drone.select_camera(CameraId.FRONT)

    def stop_face(self, t: float) -> None:
        """No face tracking from the next tick on; the world source takes over localisation."""
        if self.perceiving:
            self.perceiving = False
            self.context.switch.update(t, None, None)  # face tracking stopped: back to the world source

    def fresh_fix(self, max_age: float) -> FaceFix | None:
        """The newest fix if it found the face in an image at most ``max_age`` s old."""
        view = self.view
        if view is None or not view.fix.found or self.context.now() - view.t_capture > max_age:
            return None
        return view.fix

    def perceive(self, t: float, frame: Frame | None) -> None:
        """The pipeline's perception step while the face is tracked (called by
        ``MissionContext.before_tick`` in place of the instrument trackers): the face in the
        newest front frame, and its pose to the EKF when the switch feeds the face source."""
        ctx = self.context
        landmark = ctx.landmarks.get(TEACHER)
        if frame is None or frame.camera != CameraId.FRONT:
            ctx.switch.update(t, FACE if landmark is not None else None, None)
            return
        was_tracking = self.view is not None and self.view.fix.found
        fix = self.tracker.process(frame.image)
        self.view = FaceView(frame.t_capture, fix)
        if was_tracking and not fix.found:
            self.face_losses += 1
            ctx.note("face_lost", reason=fix.reason)
        if landmark is None:
            ctx.switch.update(t, None, None)
            return
        ctx.switch.update(t, FACE, fix.distance if fix.found else None, always_near=not ctx.has_map_source)
        if fix.found and ctx.switch.feeds(FACE):
            ctx.estimator.add_object_pose(frame.t_capture, fix.camera_to_head, landmark, fix.covariance,
                                          camera=CameraId.FRONT.value, source=FACE)

    # ------------------------------------------------------------------ the record
    def after_tick(self, t: float) -> None:
        """A row of `TeacherLog` while a call runs."""
        if self.call is None:
            return
        fix = self.fresh_fix(0.2)
        if fix is None:
            row = (t, 0.0) + (math.nan,) * 6
        else:
            p = fix.head_to_camera[:3, 3]
            z_head = fix.head_to_camera[:3, 2]  # into the head, camera frame
            square = math.degrees(abs(math.atan2(z_head[0], z_head[2])))
            row = (t, 1.0, float(np.linalg.norm(p)), float(math.hypot(p[0], p[1])), float(p[0]), float(p[1]), square,
                   math.degrees(fix.pose.yaw) if fix.pose is not None else math.nan)
        self.log.rows.append(row + (0.0 if math.isnan(self.call.t_hold) else 1.0, self.phase))

    def close(self) -> None:
        if self.server is not None:
            self.server.close()

    # ------------------------------------------------------------------ outputs
    def _status(self, text: str) -> None:
        bridge = self.context.bridge
        if bridge is not None:
            from labdrone.telemetry import Severity

            bridge.status_text(Severity.INFO, text)

    def _to_server(self, t: float, kind: str, fields: dict[str, Any]) -> None:
        if self.server is None:
            return
        self.server.send(t, kind, fields)
        if self.server.errors > self._server_error_noted:
            self._server_error_noted = self.server.errors
            self.context.note("lab_server_error", why=self.server.last_error, errors=self.server.errors)


def attach_teacher(context: Any) -> TeacherService:
    """Build the run's `TeacherService` from the lab description and hang it on ``context``."""
    lab = context.lab
    cfg = lab.interventions
    policy = InterventionPolicy(cfg) if cfg.enabled else None
    service = TeacherService(context=context, policy=policy, present=lab.teacher.present,
                             server=open_lab_server(cfg.server), call_on_request=cfg.call_on_request)
    context.teacher = service
    if service.present and not context.options.simulated:
        service.tracker  # dlib's models load in about a second: before take-off, not in a tick in flight
    return service
