"""The student's state beside the mission: webcam frames -> face cues -> affect (thesis ch. 4).

Three kinds of source give frames with their capture times (`StudentFrame`):

- a video file (`VideoFileSource`, decoded by PyAV; time = the frame's presentation time);
- a webcam (`CameraSource`, OpenCV's ``VideoCapture``; time = the caller's clock at the grab);
- a synthetic-student script (`SyntheticSource`, `labdrone.drone.sim.SyntheticStudent`; time =
  the script's, with the ground truth of every frame).

`StudentStateEstimator` runs one frame through the face pipeline
(`labdrone.perception.faces.FacePipeline`: detection near the last face, 68 landmarks, head pose,
AU4 and smile against the neutral baseline) and the affect estimator
(`labdrone.estimation.AffectEstimator`: the evidence models eq. 4.12-4.20, Yager fusion, the
decision eq. 4.21), and hands back a `StudentStep`.

`StudentService` runs it beside a mission and never blocks a tick. With a wall clock (a real
webcam, a real drone) a worker thread reads the source at its own rate and leaves the newest
step in a slot the tick reads; frames that arrive while one is being analysed wait in the
camera's own buffer and the oldest are dropped. With a simulated clock (a synthetic student
beside a simulated mission) the frames are analysed in lockstep, in the before-tick hook, once
the mission clock has passed their capture time: the run stays deterministic, and a simulated
tick has no wall-clock deadline. Each tick the newest decision and masses go to the blackboard
(``student_state``, ``student_masses``), to MAVLink (NAMED_VALUE_FLOAT ``st_*``; a change of
decision as STATUSTEXT) and to the flight record (``student_state`` events).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from labdrone.estimation import AffectEstimator, AffectResult, CueSample
from labdrone.estimation.affect_models import AFFECT_FRAME
from labdrone.perception.camera import CameraModel
from labdrone.perception.faces import FaceCues, FacePipeline

__all__ = [
    "StudentSourceError",
    "StudentFrame",
    "StudentSource",
    "VideoFileSource",
    "CameraSource",
    "SyntheticSource",
    "open_student_source",
    "cue_sample",
    "StudentStep",
    "StudentStateEstimator",
    "StudentService",
    "NAMED_VALUES",
    "named_values",
    "StudentFeed",
]

NAMED_VALUES: dict[str, str] = {"flow": "st_flow", "bored": "st_bored", "frustrated": "st_frust",
                                "confused": "st_conf", "delighted": "st_delight"}
"""NAMED_VALUE_FLOAT name (<= 10 characters) of each state's pignistic probability; ``st_omega``
is m(Ω) and ``st_state`` the decided state's index in the frame (-1: no decision)."""


class StudentSourceError(ValueError):
    """A student source that cannot be read; the message names it and what was expected."""


@dataclass(frozen=True, eq=False)
class StudentFrame:
    """One webcam frame: ``image`` uint8 (H, W) or (H, W, 3) BGR, capture time ``t`` (s, the source's
    clock), and the synthetic student's ground truth (`StudentTruth`) when there is one."""

    image: NDArray[np.uint8]
    t: float
    truth: Any = None


class StudentSource(Protocol):
    """Frames in capture order; ``frame_count`` is known for files and scripts (None for a webcam)."""

    name: str
    frame_count: int | None

    def __iter__(self) -> Iterator[StudentFrame]:
        ...

    def close(self) -> None:
        ...


class VideoFileSource:
    """The frames of a video file, decoded by PyAV; time = presentation time (s from the start).

    A file PyAV cannot open is a `StudentSourceError`. A stream that breaks off (a truncated file)
    ends the iteration; ``decode_error`` then says where and why, also when FFmpeg ends it quietly
    more than a frame and a half before the duration the container declares.
    """

    def __init__(self, path: str | Path) -> None:
        import av

        self.path = Path(path)
        self.name = str(self.path)
        self.decode_error = ""
        try:
            self._container = av.open(str(self.path))
        except (OSError, av.error.FFmpegError) as exc:
            raise StudentSourceError(f"{self.path}: cannot be read as a video ({exc})") from None
        streams = self._container.streams.video
        if not streams:
            self._container.close()
            raise StudentSourceError(f"{self.path}: has no video stream")
        self._stream = streams[0]
        self.frame_count = int(self._stream.frames) or None

    def __iter__(self) -> Iterator[StudentFrame]:
        import av

        t0: float | None = None
        t = 0.0
        n = 0
        try:
            for frame in self._container.decode(self._stream):
                t = float(frame.time) if frame.time is not None else n / float(self._stream.average_rate or 15)
                t0 = t if t0 is None else t0
                n += 1
                yield StudentFrame(frame.to_ndarray(format="bgr24"), t - t0)
        except (av.error.FFmpegError, EOFError, ValueError) as exc:
            self.decode_error = f"{self.path}: decoding stopped after {n} frames ({exc})"
            return
        # FFmpeg ends a cut stream quietly at its last whole frame; the container's header still
        # says how long it was (Matroska writes it, an MP4 cut before its index does not open)
        duration_s = self._container.duration / 1e6 if self._container.duration else math.nan
        period_s = 1.0 / float(self._stream.average_rate or 15)
        elapsed_s = t - (t0 or 0.0)
        if n and elapsed_s + 1.5 * period_s < duration_s:
            self.decode_error = (f"{self.path}: the video ends after {n} frames at {elapsed_s:.2f} s of "
                                 f"its {duration_s:.2f} s: the file is truncated or damaged")

    def close(self) -> None:
        self._container.close()


class CameraSource:
    """A webcam through OpenCV (``cv2.VideoCapture(index)``); time = ``clock.now()`` at the grab."""

    def __init__(self, index: int, *, clock: Any, width: int, height: int) -> None:
        import cv2

        self.name = f"camera {index}"
        self.frame_count = None
        self._clock = clock
        self._cap = cv2.VideoCapture(int(index))
        if not self._cap.isOpened():
            raise StudentSourceError(f"camera {index}: cannot be opened (no such device, or it is in use)")
        self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)

    def __iter__(self) -> Iterator[StudentFrame]:
        while True:
            ok, image = self._cap.read()
            if not ok:
                return
            yield StudentFrame(image, float(self._clock.now()))

    def close(self) -> None:
        self._cap.release()


class SyntheticSource:
    """The frames of a synthetic-student script (`labdrone.drone.sim.SyntheticStudent`), with truth."""

    def __init__(self, path: str | Path) -> None:
        from labdrone.config_reader import LabConfigError
        from labdrone.drone.sim.student import SyntheticStudent

        self.name = str(path)
        try:
            self.student = SyntheticStudent.from_script(path)
        except (OSError, LabConfigError) as exc:
            raise StudentSourceError(str(exc)) from None
        self.frame_count = int(self.student.n_frames)

    def __iter__(self) -> Iterator[StudentFrame]:
        for image, truth in self.student.iter_frames():
            yield StudentFrame(image, float(truth.t), truth)

    def close(self) -> None:
        pass


def open_student_source(spec: str, *, clock: Any = None, width: int = 640, height: int = 480) -> StudentSource:
    """The source named by ``spec``: ``camera:N`` (a webcam), a ``.toml`` script, or a video file."""
    if spec.startswith("camera:"):
        try:
            index = int(spec.split(":", 1)[1])
        except ValueError:
            raise StudentSourceError(f"{spec!r}: expected camera:N with N a device number") from None
        if clock is None:
            raise StudentSourceError(f"{spec}: a webcam needs a clock to stamp its frames")
        return CameraSource(index, clock=clock, width=width, height=height)
    path = Path(spec)
    if not path.is_file():
        raise StudentSourceError(f"{spec}: no such file; expected a video file, a synthetic-student "
                                 "script (.toml) or camera:N")
    if path.suffix == ".toml":
        return SyntheticSource(path)
    return VideoFileSource(path)


def _finite_or_zero(v: float) -> float:
    return float(v) if math.isfinite(v) else 0.0


def cue_sample(cues: FaceCues) -> CueSample:
    """The affect estimator's input from one frame's face cues.

    A face without a plausible pose counts as no face (the pose evidences need the angles); a head
    speed not yet known (the first frames of a track) counts as still.
    """
    if not cues.face_found or cues.pose is None:
        return CueSample(t=cues.t, face_found=False)
    p = cues.pose
    return CueSample(t=cues.t, face_found=True, yaw=p.yaw, pitch=p.pitch, roll=p.roll,
                     translation_speed=_finite_or_zero(cues.translation_speed),
                     rotation_speed=_finite_or_zero(cues.rotation_speed),
                     au4=bool(cues.au4), smile=bool(cues.smile))


@dataclass(frozen=True, eq=False)
class StudentStep:
    """One analysed frame: its time (s, the source's), the face cues, the affect estimate, the truth."""

    t: float
    cues: FaceCues
    result: AffectResult
    truth: Any = None

    @property
    def pignistic(self) -> dict[str, float]:
        """BetP of each state of the fused mass (what the ground station plots)."""
        return dict(zip(AFFECT_FRAME.names, (float(v) for v in self.result.fused.pignistic())))

    def masses(self) -> dict[str, float]:
        """The fused mass by focal set, ``"flow"``, ``"flow|bored"``, ``"Ω"`` (for JSON)."""
        out = {}
        for mask, mass in self.result.fused.focal_sets():
            names = AFFECT_FRAME.names_of(mask)
            out["Ω" if len(names) == AFFECT_FRAME.n else "|".join(names)] = mass
        return out


class StudentStateEstimator:
    """The face pipeline and the affect estimator of one student, from the lab description."""

    def __init__(self, lab: Any) -> None:
        from labdrone.perception.faces import FacePipelineParams

        self.lab = lab
        camera = CameraModel.from_config(lab.student.webcam)
        params = FacePipelineParams(baseline_s=lab.student.neutral_s)
        self.pipeline = FacePipeline(camera, params=params)
        self.affect = AffectEstimator(lab.affect)

    def step(self, frame: StudentFrame) -> StudentStep:
        """Analyse one frame."""
        cues = self.pipeline.process(frame.image, frame.t)
        result = self.affect.update(cue_sample(cues))
        return StudentStep(t=frame.t, cues=cues, result=result, truth=frame.truth)


class StudentService:
    """The student estimator beside a mission (module docstring: threaded or in lockstep).

    Parameters
    ----------
    source : StudentSource
    estimator : StudentStateEstimator
    clock : Clock
        The mission clock. Source time 0 is the mission time of the first `before_tick`.
    threaded : bool
        True: a worker thread reads and analyses (wall clock); False: lockstep in `before_tick`.
    on_step : callable, optional
        Called with every `StudentStep` (in the worker thread when threaded): a recorder.
    """

    def __init__(self, source: StudentSource, estimator: StudentStateEstimator, *, clock: Any,
                 threaded: bool, on_step: Callable[[StudentStep], None] | None = None) -> None:
        self.source = source
        self.estimator = estimator
        self.clock = clock
        self.threaded = threaded
        self.on_step = on_step
        self.steps = 0
        self.error = ""
        self._frames = iter(source)
        self._pending: StudentFrame | None = None
        self._t0: float | None = None
        self._latest: StudentStep | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.finished = False

    # -- the newest estimate ---------------------------------------------------------------
    def latest(self) -> StudentStep | None:
        """The newest analysed frame, or None before the first."""
        with self._lock:
            return self._latest

    def _publish(self, step: StudentStep) -> None:
        with self._lock:
            self._latest = step
            self.steps += 1
        if self.on_step is not None:
            self.on_step(step)

    # -- running ---------------------------------------------------------------------------
    def start(self, t: float) -> None:
        """Anchor source time 0 at mission time ``t``; start the worker when threaded."""
        if self._t0 is not None:
            return
        self._t0 = float(t)
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="labdrone-student", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        try:
            for frame in self._frames:
                if self._stop.is_set():
                    return
                self._publish(self.estimator.step(frame))
        except Exception as exc:  # noqa: BLE001  (the student estimator must never take the mission down)
            self.error = f"student estimator stopped: {type(exc).__name__}: {exc}"
        self.finished = True

    def before_tick(self, t: float) -> None:
        """Lockstep: analyse every frame whose capture time the mission clock has passed."""
        self.start(t)
        if self.threaded or self.finished:
            return
        assert self._t0 is not None
        try:
            while True:
                if self._pending is None:
                    self._pending = next(self._frames)
                if self._t0 + self._pending.t > t:
                    return
                frame, self._pending = self._pending, None
                self._publish(self.estimator.step(frame))
        except StopIteration:
            self.finished = True
        except Exception as exc:  # noqa: BLE001
            self.error = f"student estimator stopped: {type(exc).__name__}: {exc}"
            self.finished = True

    def close(self) -> None:
        """Stop the worker (if any) and release the source."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.source.close()


def named_values(step: StudentStep | None) -> dict[str, float]:
    """The NAMED_VALUE_FLOAT values of a step (`NAMED_VALUES`, ``st_omega``, ``st_state``)."""
    if step is None:
        return {}
    out = {NAMED_VALUES[k]: v for k, v in step.pignistic.items()}
    fused = step.result.fused
    out["st_omega"] = float(fused[AFFECT_FRAME.omega])
    decision = step.result.decision
    out["st_state"] = float(AFFECT_FRAME.names.index(decision)) if decision is not None else -1.0
    return out


class StudentFeed:
    """Before-tick hook: runs the `StudentService` and publishes its newest step to the mission.

    Each new step: ``student_state`` (the decision, or ``"none"``) and ``student_masses`` (the
    fused mass by focal set, `StudentStep.masses`) on the root blackboard, the ``st_*`` named
    values (`named_values`) in the mission's telemetry. A change of decision is a
    ``student_state`` event in the flight record and a STATUSTEXT to the ground station.
    """

    def __init__(self, service: StudentService, context: Any) -> None:
        self.service = service
        self.context = context
        self.decision: str | None = None
        self._seen: StudentStep | None = None
        self._reported_error = False

    def __call__(self, t: float) -> None:
        self.service.before_tick(t)
        step = self.service.latest()
        ctx = self.context
        if self.service.error and not self._reported_error:
            self._reported_error = True
            ctx.note("student_error", why=self.service.error)
        if step is None or step is self._seen:
            return
        self._seen = step
        decision = step.result.decision
        if ctx.blackboard is not None:
            ctx.blackboard.set("student_state", decision or "none")
            ctx.blackboard.set("student_masses", step.masses())
        ctx.named_values.update(named_values(step))
        if decision != self.decision:
            self.decision = decision
            ctx.note("student_state", state=decision or "none", t_source=step.t,
                     masses={k: round(v, 4) for k, v in step.masses().items()})
            if ctx.bridge is not None:
                from labdrone.telemetry import Severity

                ctx.bridge.status_text(Severity.INFO, f"Student: {decision or 'no decision'}")
