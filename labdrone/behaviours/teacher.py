"""Teacher-call and intervention leaves: conditions on the student's state and the call, and the
call's flight (fly to the teacher's area, find the face, servo on it and hold).

Thesis §4.7: "the drone must be able to detect the presence of a teacher and estimate its
position with respect to his face in order to yield a centered view of the face of the teacher
[...] we use the same control loop to control the drone and keep it at a certain distance from
the face of the teacher. The visual pose is fused as before with inertial measurement in the
Kalman filter explained in chapter 3 in order to make the visual servoing more robust to
temporary face tracking failure." (§4.7.2), and Fig. 4.21: the subject moves in the room and
turns the head; the drone keeps the face centred.

The leaves act through the mission context (``mission``) and its ``teacher`` service
(`labdrone.executive.teacher.TeacherService`: the call's state, the face tracker, the policy).
The face is a landmark like the instrument: `FindTeacherFace` places it in the world from the
drone's pose at each image's capture time and the head pose (the mean of ``samples`` frames),
then every face pose is a landmark-relative observation of the drone in the EKF. The stand-off
view is taken in front of the *levelled* face frame (`level_face_frame`): a hovering drone cannot
look up or down at a tilted head, and the head pose's pitch carries the 3D model's bias for the
person (18 deg for the astronaut's photograph); the head's turn (yaw) and position are what the
drone follows.

A call leaf that ends with FAILURE, or is halted while it runs (the call released, a failsafe),
ends the call (`TeacherService.end_call`): the requests come off the blackboard and the mission
resumes where it was pre-empted; `HoldOnTeacher` ends it when its time is held.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from labdrone.autopilot import Setpoint, fronto_parallel_camera_to_object, landmark_setpoint
from labdrone.bt.ports import PortSpec
from labdrone.drone.types import CameraId
from labdrone.geometry import Mat4, make_transform
from labdrone.perception import object_to_world_from_drone

from .inspection import average_transform
from .mission_leaf import MissionLeaf

__all__ = ["TEACHER", "FACE", "CALL_STAGES", "level_face_frame", "teacher_view_setpoint", "StudentNeedsHelp",
           "InterventionRequested", "TeacherCallAllowed", "StartTeacherCall", "FlyToTeacher",
           "FindTeacherFace", "HoldOnTeacher"]

TEACHER = "teacher"
"""Name of the face landmark in ``MissionContext.landmarks``."""
FACE = "face"
"""Source label of the face poses (estimator, source switch, flight record)."""
CALL_STAGES: tuple[str, ...] = ("DETECT", "INSPECT", "GO_HOME", "FIND_PAD", "TEACHER_CALL")
"""Stages a call may pre-empt: not the take-off and its localisation, not the landing."""
_KINDS = ("hint", "easier", "call_teacher")


def level_face_frame(head_to_world: Mat4) -> Mat4:
    """(4, 4) the head frame turned level: same origin, z (into the head) horizontal along the
    head's heading, y straight down, x = y × z (to the subject's left).

    Raises ValueError for a head looking straight up or down (no heading)."""
    z = np.asarray(head_to_world, dtype=float)[:3, 2]
    h = math.hypot(z[0], z[1])
    if h < 1e-6:
        raise ValueError(f"level_face_frame: the head's z axis is vertical ({z.tolist()}); no heading")
    zl = np.array([z[0] / h, z[1] / h, 0.0])
    yl = np.array([0.0, 0.0, -1.0])
    return make_transform(np.column_stack([np.cross(yl, zl), yl, zl]), np.asarray(head_to_world)[:3, 3])


def teacher_view_setpoint(mission, head_to_world: Mat4, distance: float) -> Setpoint:
    """The body setpoint that puts the front camera ``distance`` m in front of the levelled face,
    looking at it square on, face centred (`level_face_frame`, `landmark_setpoint`)."""
    view = fronto_parallel_camera_to_object(distance)
    return landmark_setpoint(level_face_frame(head_to_world), view, mission.camera_to_body[CameraId.FRONT]).setpoint


def _service(leaf: MissionLeaf):
    teacher = getattr(leaf.mission, "teacher", None)
    if teacher is None:
        raise RuntimeError(f"{leaf.name}: this run has no teacher service (MissionContext.teacher)")
    return teacher


class StudentNeedsHelp(MissionLeaf):
    """SUCCESS while the intervention policy sees an episode of confusion or frustration (root
    blackboard ``student_needs_help``)."""

    NODE_ID = "StudentNeedsHelp"
    KIND = "Condition"
    DESCRIPTION = "SUCCESS while the student is in a confusion or frustration episode (thesis §4.7)"

    def update(self) -> Status:
        root = self.ports.blackboard.root
        helped = root.contains("student_needs_help") and bool(root.get("student_needs_help"))
        self.feedback_message = "the student needs help" if helped else "no episode"
        return Status.SUCCESS if helped else Status.FAILURE


class InterventionRequested(MissionLeaf):
    """SUCCESS if the intervention policy asked for ``kind`` (root blackboard
    ``intervention_<kind>``, its time). With ``consume`` the request comes off when reported; a
    call request stays until the call ends (`TeacherService.end_call` takes it off)."""

    NODE_ID = "InterventionRequested"
    KIND = "Condition"
    PORTS = (PortSpec("kind", "enum", choices=_KINDS, description="hint, easier or call_teacher"),
             PortSpec("consume", "bool", default="false", description="take the request off when reported"))
    DESCRIPTION = "SUCCESS if the intervention policy asked for this kind (blackboard intervention_<kind>)"

    def update(self) -> Status:
        kind = self.ports.get("kind")
        root = self.ports.blackboard.root
        key = f"intervention_{kind}"
        if root.contains(key):
            value = root.get(key)  # the policy writes its time; `run --set` may write anything
            when = f"at {value:.2f} s" if isinstance(value, (int, float)) else f"({value!r})"
            self.feedback_message = f"{kind} asked {when}"
            if self.ports.get("consume"):
                root.unset(key)
            return Status.SUCCESS
        self.feedback_message = f"no {kind} asked"
        return Status.FAILURE


class TeacherCallAllowed(MissionLeaf):
    """SUCCESS when the mission's stage may be pre-empted by a call (`CALL_STAGES`); otherwise a
    request waits (during the take-off and the scale manoeuvre, the landing)."""

    NODE_ID = "TeacherCallAllowed"
    KIND = "Condition"
    DESCRIPTION = "SUCCESS if the current stage may be pre-empted by a teacher call"

    def update(self) -> Status:
        stage = self.mission.stage
        ok = stage in CALL_STAGES
        self.feedback_message = f"{stage}: {'a call may start' if ok else 'the call waits'}"
        return Status.SUCCESS if ok else Status.FAILURE


class _CallLeaf(MissionLeaf):
    """A leaf of the call: ends the call when it fails or is halted while running; releases the
    autopilot target when it ends. A flying one gives its target with `_fly` and keeps it:
    the stage it pre-empts releases the autopilot when it is halted, after this leaf started."""

    FLIES = True
    _target: tuple[Setpoint, bool] | None = None

    def _fly(self, setpoint: Setpoint, *, precise: bool = False, force_new: bool = True) -> None:
        self._target = (setpoint, precise)
        self.mission.set_target(setpoint, force_new=force_new, precise=precise)

    def _keep_target(self) -> None:
        if self._target is not None and self.mission.autopilot.target is None:
            setpoint, precise = self._target
            self.mission.set_target(setpoint, force_new=True, precise=precise)

    def terminate(self, new_status: Status) -> None:
        running = self.status == Status.RUNNING
        if self.FLIES and (running or new_status != Status.INVALID):
            self._target = None
            self.mission.release_control()
        teacher = getattr(self.mission, "teacher", None)
        if teacher is None:
            return
        if new_status == Status.FAILURE:
            teacher.end_call(self.mission.now(), f"{self.name}: {self.feedback_message}")
        elif new_status == Status.INVALID and running:
            why = "released" if teacher.released() else "pre-empted"
            teacher.end_call(self.mission.now(), why)


class StartTeacherCall(_CallLeaf):
    """Enter the call: stage TEACHER_CALL, the call remembered (who asked, the stage pre-empted);
    FAILURE if there is no teacher in the lab."""

    NODE_ID = "StartTeacherCall"
    FLIES = False
    DESCRIPTION = "Begin a teacher call (stage TEACHER_CALL); FAILURE if no teacher is in the lab"

    def update(self) -> Status:
        teacher = _service(self)
        m = self.mission
        teacher.begin_call(m.now())
        if not teacher.present:
            self.feedback_message = "no teacher in the lab"
            return Status.FAILURE
        m.set_stage("TEACHER_CALL")
        self.feedback_message = f"call from {teacher.call.source}"
        return Status.SUCCESS


class FlyToTeacher(_CallLeaf):
    """Fly (travel gains) to the view of the teacher's face from the lab description, ``distance``
    m in front of it at its height, the face tracker already running; SUCCESS once reached."""

    NODE_ID = "FlyToTeacher"
    PORTS = (
        PortSpec("distance", "float", default="1.5", minimum=0.8, maximum=2.5, description="viewing distance (m)"),
        PortSpec("timeout", "duration", default="40", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Fly to the view of the teacher's area from the lab description; SUCCESS when reached"

    def initialise(self) -> None:
        m = self.mission
        teacher = _service(self)
        self.timeout = self.ports.get("timeout")
        self.t0 = m.now()
        teacher.phase = "fly"
        teacher.start_face()
        prior = m.lab.teacher.face_to_world(0.0)
        self.setpoint = teacher_view_setpoint(m, prior, self.ports.get("distance"))
        self._fly(self.setpoint)

    def update(self) -> Status:
        m = self.mission
        now = m.now()
        self._keep_target()
        if m.autopilot.reached(now):
            self.feedback_message = f"at the teacher's area ({m.autopilot.status.distance:.2f} m)"
            return Status.SUCCESS
        if now - self.t0 > self.timeout:
            self.feedback_message = f"teacher's area not reached within {self.timeout:.0f} s"
            return Status.FAILURE
        self.feedback_message = f"{m.autopilot.status.distance:.2f} m to the teacher's area"
        return Status.RUNNING


def _new_fix(leaf, teacher):
    """The newest face view if it is newer than the last one ``leaf`` saw, else None."""
    view = teacher.view
    if view is None or view.t_capture <= getattr(leaf, "_seen_t", -1e18):
        return None
    leaf._seen_t = view.t_capture
    return view


class FindTeacherFace(_CallLeaf):
    """Look for the face: hold the heading while the detector looks, else sweep the heading by
    ``step_deg`` up to ``sweep_deg`` each way; once the face is seen in ``confirm`` consecutive
    frames with the drone steady, place it in the world from ``samples`` frames (the drone's
    pose at each capture time and the head pose) as the landmark `TEACHER`; SUCCESS then."""

    NODE_ID = "FindTeacherFace"
    PORTS = (
        PortSpec("sweep_deg", "float", default="40", minimum=0, maximum=180, description="largest heading offset (deg)"),
        PortSpec("step_deg", "float", default="20", minimum=5, maximum=90, description="heading step (deg)"),
        PortSpec("dwell", "duration", default="1.5", description="look this long at each heading (s)"),
        PortSpec("confirm", "int", default="3", minimum=1, maximum=30, description="consecutive detections needed"),
        PortSpec("samples", "int", default="10", minimum=1, maximum=100, description="frames placing the face"),
        PortSpec("max_spread", "float", default="0.10", minimum=0.0, description="largest placement spread (m)"),
        PortSpec("timeout", "duration", default="30", description="FAILURE after this long (s)"),
    )
    DESCRIPTION = "Yaw sweep and face detection on the front camera; place the face as a landmark"

    def initialise(self) -> None:
        m = self.mission
        teacher = _service(self)
        p = self.ports
        self.t0 = m.now()
        self.dwell, self.confirm, self.n = p.get("dwell"), p.get("confirm"), p.get("samples")
        self.max_spread, self.timeout = p.get("max_spread"), p.get("timeout")
        step = math.radians(p.get("step_deg"))
        k = int(math.floor(math.radians(p.get("sweep_deg")) / step + 1e-9))
        self.offsets = [0.0] + [s * i * step for i in range(1, k + 1) for s in (1.0, -1.0)]
        x = m.state().x
        self.hold = (float(x[0]), float(x[1]), float(x[2]), float(x[8]))
        self.sweep_index = 0
        self.t_heading = math.nan
        self.streak = 0
        self.placements: list[np.ndarray] = []
        teacher.phase = "find"
        teacher.start_face()
        self._heading(0)

    def _heading(self, k: int) -> None:
        x, y, z, yaw = self.hold
        self._fly(Setpoint(x, y, z, yaw + self.offsets[k]))
        self.t_heading = math.nan

    def _placeable(self) -> bool:
        m = self.mission
        return m.estimator.active_source != "none" or (not m.has_map_source and m.dead_reckoning_ok(m.now()))

    def update(self) -> Status:
        m = self.mission
        teacher = _service(self)
        now = m.now()
        self._keep_target()
        view = _new_fix(self, teacher)
        x = m.state().x
        steady = math.hypot(x[3], x[4]) < 0.1 and abs(x[9]) < math.radians(5.0)
        if view is not None:
            self.streak = self.streak + 1 if view.fix.found else 0
            if not view.fix.found:
                self.placements = []
            elif self.streak >= self.confirm and steady and self._placeable():
                self.placements.append(object_to_world_from_drone(
                    view.fix.head_to_camera, m.camera_to_body[CameraId.FRONT], m.body_to_world_at(view.t_capture)))
        if len(self.placements) >= self.n:
            centres = np.array([t[:3, 3] for t in self.placements])
            spread = float(np.sqrt(np.mean(np.sum((centres - centres.mean(axis=0)) ** 2, axis=1))))
            if spread > self.max_spread:
                self.placements = self.placements[len(self.placements) // 2:]
            else:
                landmark = average_transform(self.placements)
                m.landmarks[TEACHER] = landmark
                m.note("landmark", name=TEACHER, position=landmark[:3, 3].tolist(), spread=spread)
                self.feedback_message = f"face at {np.round(landmark[:3, 3], 2).tolist()} (spread {spread:.3f} m)"
                return Status.SUCCESS
        if now - self.t0 > self.timeout:
            self.feedback_message = f"no face found within {self.timeout:.0f} s"
            return Status.FAILURE
        if self.streak > 0:
            self.feedback_message = f"face seen: {len(self.placements)}/{self.n} placements"
            return Status.RUNNING
        st = m.autopilot.status
        if math.isnan(self.t_heading) and st.mode == "active" and abs(st.yaw_error) < math.radians(5.0):
            self.t_heading = now  # turned to this heading: the dwell starts
        if not math.isnan(self.t_heading) and now - self.t_heading > self.dwell:
            if self.sweep_index + 1 >= len(self.offsets):
                self.feedback_message = "no face over the whole sweep"
                return Status.FAILURE
            self.sweep_index += 1
            self._heading(self.sweep_index)
        self.feedback_message = f"looking for the face: heading offset {math.degrees(self.offsets[self.sweep_index]):+.0f} deg"
        return Status.RUNNING


class HoldOnTeacher(_CallLeaf):
    """Servo on the face: hold the front camera ``standoff`` m in front of the face landmark,
    square on, face centred, localised by the face poses in the EKF (it follows the teacher who
    walks or turns the head: the face-relative pose moves the estimate, the autopilot answers).
    The hold's clock starts once the estimate is within ``tolerance`` of the stand-off (or after
    ``approach_s``); SUCCESS after ``duration`` s of hold (the call then ends).

    The face lost: the drone holds its set-point on the other sources (the world source, or
    navdata odometry) for ``lost_hold`` s, then sweeps its heading by up to ``search_deg`` each
    way where it is (it never flies towards where the face was); FAILURE when the face has been
    lost for ``lost_timeout`` s (the call ends and the mission resumes)."""

    NODE_ID = "HoldOnTeacher"
    PORTS = (
        PortSpec("standoff", "float", default="1.2", minimum=0.5, maximum=3.0, description="camera to face (m)"),
        PortSpec("duration", "duration", default="30", description="hold this long (s)"),
        PortSpec("tolerance", "float", default="0.08", minimum=0.01, maximum=0.5,
                 description="stand-off error that starts the hold's clock (m)"),
        PortSpec("approach_s", "duration", default="15", description="the hold's clock starts at the latest after this (s)"),
        PortSpec("lost_hold", "duration", default="1.5", description="face lost: hold this long before searching (s)"),
        PortSpec("search_deg", "float", default="25", minimum=0, maximum=90, description="heading search each way (deg)"),
        PortSpec("lost_timeout", "duration", default="10", description="face lost this long: FAILURE (s)"),
    )
    DESCRIPTION = "Servo at the stand-off in front of the teacher's face, following it; SUCCESS after duration"

    def initialise(self) -> None:
        m = self.mission
        teacher = _service(self)
        p = self.ports
        self.standoff, self.duration = p.get("standoff"), p.get("duration")
        self.tolerance, self.approach_s = p.get("tolerance"), p.get("approach_s")
        self.lost_hold, self.lost_timeout = p.get("lost_hold"), p.get("lost_timeout")
        self.search = math.radians(p.get("search_deg"))
        self.t0 = m.now()
        self.t_seen = self.t0
        self.t_hold = math.nan
        self.searching = False
        teacher.start_face()
        teacher.phase = "approach"
        landmark = m.landmarks.get(TEACHER)
        self.setpoint = None if landmark is None else teacher_view_setpoint(m, landmark, self.standoff)
        if self.setpoint is not None:
            self._fly(self.setpoint, precise=True)

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.SUCCESS:
            teacher = getattr(self.mission, "teacher", None)
            if teacher is not None:
                teacher.end_call(self.mission.now(), f"held {self.duration:.0f} s", held=True)
        super().terminate(new_status)

    def update(self) -> Status:
        m = self.mission
        teacher = _service(self)
        if self.setpoint is None:
            self.feedback_message = "the face has no landmark (FindTeacherFace first)"
            return Status.FAILURE
        now = m.now()
        self._keep_target()
        fix = teacher.fresh_fix(0.5)
        if fix is not None:
            self.t_seen = now
            if self.searching:
                self.searching = False
                self._fly(self.setpoint, precise=True)
        lost_s = now - self.t_seen
        if lost_s > self.lost_timeout:
            self.feedback_message = f"face lost for {lost_s:.1f} s"
            return Status.FAILURE
        if math.isnan(self.t_hold) and (now - self.t0 > self.approach_s or (fix is not None and self._at_standoff())):
            self.t_hold = now
            teacher.hold_started(now)
        if lost_s > self.lost_hold:
            teacher.phase = "search"
            self._search(now - self.t_seen - self.lost_hold)
            self.feedback_message = f"face lost {lost_s:.1f} s: searching"
            return Status.RUNNING
        if lost_s > 0.5:
            teacher.phase = "lost"
            self.feedback_message = f"face lost {lost_s:.1f} s: holding"
            return Status.RUNNING
        teacher.phase = "hold" if not math.isnan(self.t_hold) else "approach"
        if not math.isnan(self.t_hold) and now - self.t_hold >= self.duration:
            self.feedback_message = f"held in front of the teacher {now - self.t_hold:.1f} s"
            return Status.SUCCESS
        held = 0.0 if math.isnan(self.t_hold) else now - self.t_hold
        self.feedback_message = f"with the teacher {held:.1f}/{self.duration:.0f} s ({fix.distance:.2f} m)" \
            if fix is not None else f"with the teacher {held:.1f}/{self.duration:.0f} s"
        return Status.RUNNING

    def _at_standoff(self) -> bool:
        """The estimate is within ``tolerance`` of the stand-off set-point and 5 deg of its heading."""
        x = self.mission.state().x
        sp = self.setpoint
        off = math.dist((float(x[0]), float(x[1]), float(x[2])), (sp.x, sp.y, sp.z))
        return off <= self.tolerance and abs(math.remainder(float(x[8]) - sp.yaw, 2.0 * math.pi)) <= math.radians(5.0)

    def _search(self, t_search: float) -> None:
        """The heading swings slowly (a triangle wave of ``search_deg`` amplitude, 8 s period)
        about the stand-off heading, at the stand-off point."""
        self.searching = True
        period = 8.0
        phase = (t_search / period) % 1.0
        tri = 4.0 * phase if phase < 0.25 else (2.0 - 4.0 * phase if phase < 0.75 else 4.0 * phase - 4.0)
        sp = self.setpoint
        self._fly(Setpoint(sp.x, sp.y, sp.z, sp.yaw + self.search * tri), precise=True, force_new=False)
