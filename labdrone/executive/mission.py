"""The mission's services and per-tick pipeline: estimator, autopilot, trackers, telemetry.

`MissionContext` is built once per run from the lab description (`MissionContext.build`) and handed
to the mission leaves as the ``mission`` service. It owns

- the `Estimator` (navdata, SLAM poses, object poses) and the `Autopilot`;
- one `PlanarTracker` per target (each instrument on the front camera, the pad on the bottom one),
  built on first use, and the *perception request* a behaviour makes (which target, which camera):
  only the asked-for tracker runs, on the newest frame of that camera;
- the landmarks (``name -> object_to_world``): the pad from the lab description (the world origin
  is its centre by convention), instruments once localised by the mission;
- the `SourceSwitch` (world far, homography near) and the stage log, ground commands, failsafe;
- the localisation mode: with a map source the world source carries the pose between landmarks;
  without one (the real AR.Drone 2.0 in a lab without marker boards, or ``[sim.slam] enabled =
  false``) the EKF flies on navdata odometry alone between landmark fixes (the pad, the
  instrument), for at most ``[mission] max_dead_reckoning_s`` (`MissionContext.dead_reckoning_s`).
  The map source is the lab's marker boards when it has any (``[[markers]]``: the
  `MarkerWorldSource` reads every frame the mission takes, metric poses in the world frame fed as
  the "world" source at their capture time; the SLAM sensor's poses, if any, are then drained
  unused: one world source at a time), else the simulator's SLAM sensor model;
- the per-tick rows of the flight record (`MissionLog`).

The runner calls `MissionContext.before_tick` (after it drained the navdata, before the tree
ticks) and `MissionContext.after_tick` (after the tree ticked): see each for the order of work.
Ground truth is never read here: it belongs to `labdrone.executive.mission_record`.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from labdrone.autopilot import Autopilot, Setpoint, precision_gains
from labdrone.drone.types import CameraId, Command, ControlState, Frame
from labdrone.estimation import Estimator, StateEstimate
from labdrone.estimation.history import PoseHistory
from labdrone.estimation.params import PredictionParams
from labdrone.estimation.scale import MapScaleEstimator
from labdrone.geometry import matrix_to_euler, pose_to_transform
from labdrone.perception import (CameraModel, PlanarTracker, TrackerParams, TrackResult, TrackStatus,
                                 template_from_config)
from labdrone.perception.markers_source import MarkerWorldSource

from .source_switch import WORLD, SourceSwitch

__all__ = ["PAD", "precision_gains", "MetricMapScale", "MissionOptions", "PerceptionRequest", "TrackView", "MissionLog", "MissionContext"]

PAD = "pad"
_IDENTITY = np.eye(4)
_IDENTITY.setflags(write=False)
_FLYING = (ControlState.HOVERING, ControlState.FLYING)
_STAGE_IDS = {"IDLE": 0, "INITIALISE": 1, "DETECT": 2, "INSPECT": 3, "GO_HOME": 4, "FIND_PAD": 5, "LAND": 6,
              "TEACHER_CALL": 7, "FAILSAFE": 8, "EMERGENCY": 9}
STAGES: tuple[str, ...] = tuple(_STAGE_IDS)


class MetricMapScale(MapScaleEstimator):
    """The map scale of a metric world source (the marker boards, surveyed in the world frame):
    one map unit per metre by construction, good from the start, so the scale manoeuvre of stage 1
    (``InitialiseLocalisation``) ends as soon as the source first corrects the filter. The
    estimator is built with ``known_map_scale=1.0`` besides: nothing feeds this estimator."""

    def reset(self) -> None:
        super().reset()
        self.accuracy = 0.0

    @property
    def good(self) -> bool:
        return True


@dataclass(frozen=True)
class MissionOptions:
    """What the run asks of the mission (CLI, lab description or ground command).

    Attributes
    ----------
    instrument : str
        Name of the lab instrument to inspect.
    inspect_s : float
        How long to hold it centred (s).
    simulated : bool
        The images come from the simulator: each camera's ``render_distortion`` then says
        whether its images are distorted. Otherwise (a real camera) they carry the calibrated
        distortion.
    progress : TextIO or None
        Where the progress line goes (None: silent).
    progress_period_s : float
        Clock time between two progress lines (s).
    """

    instrument: str
    inspect_s: float
    simulated: bool = False
    progress: TextIO | None = None
    progress_period_s: float = 2.0


@dataclass(frozen=True)
class PerceptionRequest:
    """Track ``target`` (an instrument name or `PAD`) in ``camera``'s images."""

    target: str
    camera: CameraId


@dataclass(frozen=True, eq=False)
class TrackView:
    """The newest tracker answer: image capture time (s), target, camera, result."""

    t_capture: float
    target: str
    camera: CameraId
    result: TrackResult


@dataclass
class MissionLog:
    """Per-tick rows of the flight record and the mission's events (append-only).

    ``rows`` columns: see `MissionLog.COLUMNS`; ``events``: (t, kind, detail dict).
    """

    COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "yaw_rate",
               "sx", "sy", "sz", "syaw", "source", "switch", "stage", "track", "track_method", "track_score",
               "cmd_roll", "cmd_pitch", "cmd_gaz", "cmd_yaw", "cmd_hover",
               "tgt_x", "tgt_y", "tgt_z", "tgt_yaw", "battery")
    rows: list[tuple] = field(default_factory=list)
    events: list[tuple[float, str, dict]] = field(default_factory=list)
    snapshots: list[tuple[float, str, NDArray[np.uint8], NDArray[np.float64] | None]] = field(default_factory=list)


class MissionContext:
    """The ``mission`` service: see the module docstring.

    Parameters (keyword-only)
    ----------
    lab : LabConfig
    drone : Drone
        The drone flown (a `SimDrone` also gives ``poll_visual_poses``: the world source, unless
        its ``has_world_source`` says the SLAM sensor is off).
    clock : Clock
    navdata : NavdataCache
        Drained by the runner before `before_tick`.
    options : MissionOptions
    estimator, autopilot : optional
        Defaults built from the lab (camera extrinsics).
    bridge : MavlinkBridge or None
        Telemetry; None: no MAVLink.
    snapshot_every_s : float
        Clock time between two camera snapshots with the tracked outline (s).
    """

    LOST_HOVER_S = 0.5
    """Once no pose source has corrected the filter for this long (s), the control hook sends the
    hover command instead of the autopilot's: chasing a target from a position nobody measures
    flies the drone away; the firmware's own hover holds it on its optical flow."""

    def __init__(self, *, lab: Any, drone: Any, clock: Any, navdata: Any, options: MissionOptions,
                 estimator: Estimator | None = None, autopilot: Autopilot | None = None,
                 bridge: Any = None, snapshot_every_s: float = 8.0) -> None:
        self.lab = lab
        self.drone = drone
        self.clock = clock
        self.navdata = navdata
        self.options = options
        lab.instrument(options.instrument)  # fails early, naming the known ones
        self.instrument = options.instrument  # the one asked for (a ground command may change it)
        self.camera_to_body = {CameraId.FRONT: lab.front_camera.camera_to_body,
                               CameraId.BOTTOM: lab.bottom_camera.camera_to_body}
        self.markers = MarkerWorldSource.from_lab(lab, simulated=options.simulated)
        """The marker-board world source (None: the lab has no boards)."""
        metric = {} if self.markers is None else {"known_map_scale": 1.0, "map_scale": MetricMapScale()}
        self.estimator = estimator if estimator is not None else Estimator(
            params=PredictionParams.for_firmware(lab.firmware),
            front_camera_to_body=self.camera_to_body[CameraId.FRONT],
            bottom_camera_to_body=self.camera_to_body[CameraId.BOTTOM], **metric)
        self.autopilot = autopilot if autopilot is not None else Autopilot()
        self.travel_gains = self.autopilot.gains
        # scheduled on the command delay this mission declares (the one its estimator compensates)
        self.precision_gains = precision_gains(self.travel_gains, delay_s=self.estimator.config.control_delay_s)
        self.bridge = bridge
        self.blackboard: Any = None  # the root blackboard, set by the run before the first tick
        self.switch = SourceSwitch()
        self.trackers: dict[str, PlanarTracker] = {}
        self.landmarks: dict[str, NDArray[np.float64]] = {PAD: lab.pad.plane_to_world()}
        self.request: PerceptionRequest | None = None
        self.track: TrackView | None = None
        self.track_losses = 0
        self.stage = "IDLE"
        self.stage_log: list[tuple[float, str]] = [(clock.now(), "IDLE")]
        self.failsafe = ""
        self.last_failure = ""  # "node: why" of the newest mission step that failed
        self.log = MissionLog()
        self.snapshot_every_s = float(snapshot_every_s)
        self._last_snapshot = -math.inf
        self._last_progress = -math.inf
        self._localised = False
        self._lost_since = math.inf
        self._has_world_source = self.markers is not None or (
            callable(getattr(drone, "poll_visual_poses", None)) and bool(getattr(drone, "has_world_source", True)))
        self.max_dead_reckoning_s = float(lab.mission.max_dead_reckoning_s)
        self._fix_t = math.nan  # the last landmark fix, or the last tick on the ground before the first (s)
        self._models: dict[CameraId, CameraModel] = {}
        self.history = PoseHistory(span_s=2.0)
        self.frame_listeners: list[Callable[[Frame, TrackView | None], None]] = []
        """Called with every camera frame taken from the drone and the tracker's answer on it
        (e.g. `labdrone.executive.video_feed.VideoFeed`); frames are taken only while a tracker
        runs or a listener is registered."""
        # NAMED_VALUE_FLOAT values other services publish with the mission's (the student's state)
        self.named_values: dict[str, float] = {}
        self.student: Any = None  # the student-state feed (executive.student.StudentFeed) or None
        self.teacher: Any = None  # the teacher call (executive.teacher.TeacherService) or None
        self._frame_ages: deque[float] = deque(maxlen=31)  # tick time - capture time of the frames tracked
        self._found_pose: dict[str, NDArray[np.float64]] = {}  # target -> body_to_world at its tracker's last fix

    # ------------------------------------------------------------------ what behaviours call
    def now(self) -> float:
        """The executive clock (s)."""
        return self.clock.now()

    def set_stage(self, name: str) -> None:
        """Enter stage ``name`` (one of `STAGES`); logged, announced by telemetry."""
        if name not in _STAGE_IDS:
            raise ValueError(f"MissionContext.set_stage: unknown stage {name!r}; expected one of {STAGES}")
        if name != self.stage:
            self.stage = name
            self.stage_log.append((self.now(), name))
            self._progress(self.now(), force=True)

    def note(self, event: str, **detail: Any) -> None:
        """A mission event for the flight record and the summary (e.g. "inspect_start")."""
        self.log.events.append((self.now(), event, detail))

    def failed(self, node: str, why: str) -> None:
        """A mission step failed (its reason goes to the summary and the exit message)."""
        self.last_failure = f"{node}: {why}"
        self.note("step_failed", node=node, why=why)

    def request_perception(self, target: str, camera: CameraId) -> None:
        """Run the tracker of ``target`` on ``camera``'s frames from the next tick on (selects the camera)."""
        if target != PAD:
            self.lab.instrument(target)
        if self.request != PerceptionRequest(target, camera):
            if self.request is None or self.request.target != target:
                self.tracker_for(target).reset()
            self.request = PerceptionRequest(target, camera)
            self.track = None
        if self.drone.camera != camera:
            self.drone.select_camera(camera)

    def stop_perception(self) -> None:
        """No tracker runs from the next tick on."""
        self.request = None

    def tracker_for(self, target: str) -> PlanarTracker:
        """The tracker of an instrument (front camera) or the pad (bottom camera), built once."""
        tracker = self.trackers.get(target)
        if tracker is None:
            if target == PAD:
                cfg, cam = self.lab.pad, CameraId.BOTTOM
            else:
                cfg, cam = self.lab.instrument(target), CameraId.FRONT
            # the simulator's camera pipeline: its rolling shutter (compensated with the camera
            # rate) and the corner noise its images were calibrated to; a real camera: the lab's
            camera_cfg = self.lab.front_camera if cam == CameraId.FRONT else self.lab.bottom_camera
            params = TrackerParams.for_camera(camera_cfg, video=self.lab.sim.video if self.options.simulated else None)
            tracker = PlanarTracker(template_from_config(cfg), self.camera_model(cam), params=params)
            self.trackers[target] = tracker
        return tracker

    def camera_model(self, camera: CameraId) -> CameraModel:
        model = self._models.get(camera)
        if model is None:
            cfg = self.lab.front_camera if camera == CameraId.FRONT else self.lab.bottom_camera
            model = CameraModel.from_config(cfg, images_are_pinhole=None if self.options.simulated else False)
            self._models[camera] = model
        return model

    def fresh_track(self, target: str, max_age: float) -> TrackResult | None:
        """The newest result for ``target`` if it found it and its image is at most ``max_age`` s old."""
        view = self.track
        if view is None or view.target != target or not view.result.found:
            return None
        if self.now() - view.t_capture > max_age:
            return None
        return view.result

    def video_latency_s(self) -> float:
        """Median age (s) of the last 31 frames the tracker ran on when it ran (the tick time
        minus the capture time): the link's video delay plus the wait for the tick; 0 before any."""
        return float(np.median(self._frame_ages)) if self._frame_ages else 0.0

    def state(self) -> StateEstimate:
        """The estimator's newest state."""
        return self.estimator.state()

    def body_to_world(self) -> NDArray[np.float64]:
        """(4, 4) body pose of the newest estimate."""
        x = self.estimator.state().x
        return pose_to_transform(x[0:3], x[6], x[7], x[8])

    def body_to_world_at(self, t: float) -> NDArray[np.float64]:
        """(4, 4) body pose estimated at ``t`` (s; e.g. an image's capture time, ~100 ms ago) from
        the pose history; the newest estimate when ``t`` is outside the history."""
        pose = self.history.body_to_world(t)
        return pose if pose is not None else self.body_to_world()

    def set_target(self, setpoint: Setpoint, *, force_new: bool = False, precise: bool = False) -> bool:
        """Fly to ``setpoint`` (the control hook sends the autopilot's commands). ``precise``: hold
        it with `precision_gains` (``self.precision_gains``: a landmark-relative hold: the stand-off view, above the pad),
        else the autopilot's travel gains."""
        gains = self.precision_gains if precise else self.travel_gains
        if self.autopilot.gains is not gains:
            self.autopilot.set_gains(gains)
        return self.autopilot.set_target(setpoint, force_new=force_new)

    def release_control(self) -> None:
        """No target: the control hook sends the hover command while airborne."""
        self.autopilot.clear_target()

    @property
    def has_map_source(self) -> bool:
        """Whether a world (map) source can localise the drone between landmarks: the lab's marker
        boards, or the simulator's SLAM sensor model. False on the real AR.Drone 2.0 (no PTAM) in
        a lab without boards and with ``[sim.slam] enabled = false`` and no boards: the mission
        then flies on navdata odometry between landmark fixes."""
        return self._has_world_source

    def dead_reckoning_s(self, t: float) -> float:
        """How long (s) the filter has run on navdata odometry alone at ``t``: since the estimator
        last counted a pose source as tracking (its newest accepted pose younger than its
        ``tracking_timeout_s``), or, before the first fix, since the drone left the ground (it
        starts on the pad, the world origin by the lab's convention: its start pose is known).
        0 before the first navdata."""
        return 0.0 if math.isnan(self._fix_t) else max(0.0, t - self._fix_t)

    def dead_reckoning_ok(self, t: float) -> bool:
        """Whether `dead_reckoning_s` is within ``[mission] max_dead_reckoning_s``."""
        return self.dead_reckoning_s(t) <= self.max_dead_reckoning_s

    def localisation_lost_s(self, t: float) -> float:
        """How long (s) no pose source has corrected the filter, counted only once one first did
        (before the first fix the drone flies on navdata by design); 0 while localised."""
        return 0.0 if not math.isfinite(self._lost_since) else t - self._lost_since

    def instrument_index(self, name: str) -> int:
        return [i.name for i in self.lab.instruments].index(name)

    # ------------------------------------------------------------------ the pipeline
    def before_tick(self, t: float) -> None:
        """1. this tick's navdata into the estimator; 2. the asked-for tracker on the newest frame
        (object poses to the estimator when the switch says so); 3. the world source's poses
        (when the switch says so): the marker boards' fix of that frame, or the SLAM sensor's;
        4. ground commands onto the blackboard."""
        est = self.estimator
        for sample in self.navdata.this_tick:
            est.add_navdata(sample)
        newest = est.state()
        self.history.add(newest.t, newest.x)
        face = self.teacher is not None and self.teacher.perceiving  # the teacher call tracks the face
        wanted = self.request is not None or self.frame_listeners or self.markers is not None or face
        frame = self.drone.latest_frame() if wanted else None
        if face:
            self.teacher.perceive(t, frame)
        else:
            self._perceive(t, frame)
        if frame is not None and self.frame_listeners:
            self._hand_out(frame)
        if self.markers is not None:
            if frame is not None:
                self._localise_on_markers(frame)
            if callable(getattr(self.drone, "poll_visual_poses", None)):
                self.drone.poll_visual_poses()  # one world source at a time: the boards
        elif self._has_world_source:
            world = self.switch.feeds(WORLD)
            for pose in self.drone.poll_visual_poses():
                if world:
                    est.add_visual_pose(pose)
        if est.active_source != "none":
            self._localised, self._lost_since = True, math.inf
            self._fix_t = t
        else:
            if self._localised:
                self._lost_since = min(self._lost_since, t)
            latest = self.navdata.latest
            if not self._localised and latest is not None and not latest.control_state.airborne:
                self._fix_t = t  # standing on the pad: the start pose
        if self.bridge is not None:
            for command in self.bridge.poll_commands():
                self._ground_command(command)
        if self.teacher is not None:
            self.teacher.before_tick(t)  # the interventions (on the student's state of the last tick)

    def _localise_on_markers(self, frame: Frame) -> None:
        """The boards' fix of ``frame`` to the estimator as the metric "world" source at the
        frame's capture time (an object pose whose object is the world: no map alignment, no
        scale), when the switch feeds the world source."""
        fix = self.markers.localise(frame, prior_body_to_world=self.history.body_to_world(frame.t_capture),
                                    body_rate_rad_s=self.history.body_rate(frame.t_capture))
        if fix is not None and fix.found and self.switch.feeds(WORLD):
            self.estimator.add_object_pose(fix.t_capture, fix.camera_to_world, _IDENTITY, fix.covariance,
                                           camera=frame.camera.value, source=WORLD)

    def _hand_out(self, frame: Frame) -> None:
        """``frame`` and the tracker's answer on it (None if no tracker ran on it) to the frame
        listeners; one that raises is reported in the record and dropped: the video is not worth
        a flight."""
        view = self.track if self.track is not None and self.track.t_capture == frame.t_capture else None
        for listener in list(self.frame_listeners):
            try:
                listener(frame, view)
            except Exception as exc:  # noqa: BLE001 - an output's fault must not reach the flight loop
                self.frame_listeners.remove(listener)
                self.note("frame_listener_failed", listener=type(listener).__name__, error=f"{type(exc).__name__}: {exc}")

    def _perceive(self, t: float, frame: Frame | None) -> None:
        req = self.request
        if req is None:
            self.switch.update(t, None, None)
            return
        if frame is None or frame.camera != req.camera:
            label = PAD if req.target == PAD else "object"
            if req.target in self.landmarks:
                self.switch.update(t, label, None)
            return
        tracker = self.tracker_for(req.target)
        self._frame_ages.append(t - frame.t_capture)
        was_tracking = tracker.tracking
        c2b = self.camera_to_body[req.camera]
        at_capture = self.history.body_to_world(frame.t_capture)
        predicted = None
        before = self._found_pose.get(req.target)
        if was_tracking and at_capture is not None and before is not None:
            # the camera's motion since the tracker's last fix, from the estimate (thesis Fig. 3.9:
            # ECC starts from the motion-predicted homography; the jump test compares against it)
            predicted = tracker.predict_homography(np.linalg.inv(at_capture @ c2b) @ before @ c2b)
        rate = self.history.body_rate(frame.t_capture)
        result = tracker.process(frame.image, predicted_homography=predicted,
                                 predicted_distance=self._predicted_distance(req),
                                 camera_rate_rad_s=None if rate is None else c2b[:3, :3].T @ rate)
        self.track = TrackView(frame.t_capture, req.target, req.camera, result)
        if result.found and at_capture is not None:
            self._found_pose[req.target] = at_capture
        else:
            self._found_pose.pop(req.target, None)
        if was_tracking and result.status == TrackStatus.LOST:
            self.track_losses += 1
            self.note("track_lost", target=req.target, reason=result.reason)
        landmark = self.landmarks.get(req.target)
        label = PAD if req.target == PAD else "object"
        if landmark is not None and result.found and not self._heading_agrees(result, landmark, req.camera):
            # A near-symmetric pattern (the pad's H) can lock on the view rotated by 180 deg: a
            # heading that far from the gyro-tracked one is a wrong solution, not a turn.
            self.note("pose_rejected", target=req.target, reason="heading disagrees with the estimate")
            tracker.reset()
            result = TrackResult(TrackStatus.LOST, result.method, 0.0, 0.0, None, None, None, result.elapsed_s,
                                 "heading disagrees with the estimate by more than 30 deg")
            self.track = TrackView(frame.t_capture, req.target, req.camera, result)
        if landmark is not None:
            # without a map source a landmark's homography localises at any distance it is tracked
            # (odometry is the fallback, not a rival frame)
            near = req.target == PAD or not self._has_world_source
            self.switch.update(t, label, result.distance if result.found else None, always_near=near)
            if result.found and self.switch.feeds(label):
                self.estimator.add_object_pose(frame.t_capture, result.camera_to_object, landmark, result.covariance,
                                               camera=req.camera.value, source=label)
        if result.found and t - self._last_snapshot >= self.snapshot_every_s:
            self._last_snapshot = t
            self.log.snapshots.append((t, req.target, frame.image.copy(), result.corners_px))

    def _heading_agrees(self, result: TrackResult, landmark: NDArray[np.float64], camera: CameraId) -> bool:
        """Whether the drone attitude implied by ``result`` agrees with the estimate's: heading
        within 30 deg (a 180 deg turn of a near-symmetric pattern), roll and pitch within 6 deg
        (the planar pose's mirror solution, a tilted plane, that a near, straight-on view allows;
        the navdata attitude is good to 0.5 deg)."""
        b2w = landmark @ result.camera_to_object @ np.linalg.inv(self.camera_to_body[camera])
        roll, pitch, yaw = matrix_to_euler(b2w[:3, :3])
        x = self.estimator.state().x
        return (abs(math.remainder(yaw - float(x[8]), 2.0 * math.pi)) < math.radians(30.0)
                and abs(roll - float(x[6])) < math.radians(6.0) and abs(pitch - float(x[7])) < math.radians(6.0))

    def _predicted_distance(self, req: PerceptionRequest) -> float | None:
        landmark = self.landmarks.get(req.target)
        if landmark is None and req.target != PAD:
            landmark = self.lab.instrument(req.target).plane_to_world(0.0)  # the lab's prior
        if landmark is None:
            return None
        cam = self.body_to_world() @ self.camera_to_body[req.camera]
        return float(np.linalg.norm(landmark[:3, 3] - cam[:3, 3]))

    def _ground_command(self, command: Any) -> None:
        self.note("ground_command", command=command.kind.value, params=dict(command.params))
        if self.blackboard is None:
            return
        self.blackboard.set(f"ground_{command.kind.value}", command.t)
        n = command.params.get("instrument")
        if n is not None and 0 <= int(n) < len(self.lab.instruments):
            # read by the instrument leaves when they start: effective until the search begins
            self.instrument = self.lab.instruments[int(n)].name
            self.blackboard.set("instrument", self.instrument)

    def after_tick(self, t: float) -> None:
        """1. the control command (autopilot towards its target, or hover when there is no target
        or localisation has been lost for `LOST_HOVER_S`) while the firmware flies;
        2. telemetry; 3. the flight-record row; 4. the progress line. Without a map source the
        autopilot keeps flying on odometry while `dead_reckoning_ok`."""
        latest = self.navdata.latest
        command = None
        if latest is not None and latest.control_state in _FLYING and not latest.emergency:
            ap = self.autopilot
            if self._has_world_source:
                localised = self.localisation_lost_s(t) <= self.LOST_HOVER_S
            else:
                localised = self.dead_reckoning_ok(t)
            if ap.target is not None and localised:
                est = self.estimator
                state = est.predict(t + est.config.control_delay_s)
                if self.markers is not None:  # marker boards, homographies: metric
                    command = ap.update(state, t, metric=True)
                elif self._has_world_source and self.switch.feeds(WORLD):  # up to scale: gains follow its accuracy
                    command = ap.update(state, t, scale_error=est.map_scale.accuracy)
                elif self._has_world_source:  # instrument / pad homography poses are metric (template size)
                    command = ap.update(state, t, metric=True)
                else:  # homography or navdata odometry (metric), flown while dead_reckoning_ok
                    command = ap.update(state, t, metric=True, lost=False)
            else:
                command = Command.hover_command()
            self.drone.send(command)
            self.estimator.add_command(t, command)
        if self.bridge is not None:
            self.bridge.publish(self._snapshot(t))
        self._record(t, command)
        if self.teacher is not None:
            self.teacher.after_tick(t)
        self._progress(t)

    def _record(self, t: float, command: Command | None) -> None:
        s = self.estimator.state()
        x, p = s.x, s.P
        view = self.track
        tgt = self.autopilot.target
        c = command
        latest = self.navdata.latest
        self.log.rows.append((
            t, *x.tolist(), math.sqrt(p[0, 0]), math.sqrt(p[1, 1]), math.sqrt(p[2, 2]), math.sqrt(p[8, 8]),
            s.source, self.switch.mode, self.stage,
            "off" if view is None or self.request is None else view.result.status.value,
            "" if view is None else view.result.method.value, 0.0 if view is None else view.result.score,
            *((c.roll, c.pitch, c.gaz, c.yaw, float(c.hover)) if c is not None else (math.nan,) * 5),
            *((tgt.x, tgt.y, tgt.z, tgt.yaw) if tgt is not None else (math.nan,) * 4),
            math.nan if latest is None else latest.battery,
        ))

    def _snapshot(self, t: float) -> Any:
        from labdrone.telemetry import Health, LandedState, Stage, VehicleSnapshot

        latest = self.navdata.latest
        cs = None if latest is None else latest.control_state
        landed = {ControlState.TAKING_OFF: LandedState.TAKEOFF, ControlState.LANDING: LandedState.LANDING}.get(
            cs, LandedState.IN_AIR if cs is not None and cs.airborne else LandedState.ON_GROUND)
        view = self.track
        found = view is not None and view.result.found
        est = self.estimator.state()
        named = {"map_scale": float(self.estimator.map_scale.scale) if math.isfinite(self.estimator.map_scale.scale)
                 else 0.0,
                 "trk_score": float(view.result.score) if found else 0.0,
                 "src": {"none": 0.0, WORLD: 1.0, "object": 2.0, PAD: 3.0}.get(est.source, 4.0)}
        named.update(self.named_values)
        return VehicleSnapshot(
            t=t, estimate=est, stage=Stage(_STAGE_IDS[self.stage], self.stage),
            armed=cs is not None and cs.airborne, landed=landed,
            battery=0.0 if latest is None else min(1.0, max(0.0, latest.battery)),
            battery_low=latest is not None and latest.low_battery,
            health=Health(navdata=self.navdata.age(t) < 0.5, vision=est.source != "none", tracker=found,
                          tracker_enabled=self.request is not None),
            home_world=tuple(float(v) for v in self.landmarks[PAD][:3, 3]),
            instrument=self.instrument_index(self.instrument), failsafe=self.failsafe, named_values=named)

    def _progress(self, t: float, *, force: bool = False) -> None:
        out = self.options.progress
        if out is None or self.stage == "IDLE":
            return
        if not force and t - self._last_progress < self.options.progress_period_s:
            return
        self._last_progress = t
        latest = self.navdata.latest
        battery = "  -" if latest is None else f"{100 * latest.battery:3.0f}"
        view = self.track
        trk = "off" if self.request is None else ("-" if view is None else view.result.status.value)
        s = self.estimator.state()
        t0 = self.stage_log[0][0]
        out.write(f"[{t - t0:6.1f} s] {self.stage:<10} battery {battery} %  source {s.source:<6} "
                  f"tracker {trk:<8} z {s.x[2]:4.2f} m{'  FAILSAFE ' + self.failsafe if self.failsafe else ''}\n")
        out.flush()


def progress_stream(quiet: bool) -> TextIO | None:
    """stdout unless ``quiet``."""
    return None if quiet else sys.stdout
