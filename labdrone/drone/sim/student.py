"""`SyntheticStudent`: a scripted student in front of the lab webcam, rendered with ground truth.

The test input of the student-state pipeline (thesis ch. 4: head pose, AU4 brow lowering, smile,
fused in §4.5-4.6): a real face photograph (`face_mesh.astronaut_face`) posed in 3D by a scripted
timeline, expressions applied to its 3D landmarks, projected by a pinhole webcam and warped so the
photo's landmarks land on the projections; then webcam effects (blur, lighting, noise).

Frames and conventions (those of ``labdrone.perception.faces``, whose test input this is)
---------------------------------------------------------------------------------------
- Webcam C: OpenCV axes (x right, y down, z along the optical axis), pinhole
  ``K = [[f, 0, W/2], [0, f, H/2], [0, 0, 1]]``, no distortion; pixel centres at integers.
- Head H: the axes of ``face_model_68.txt`` (x to the subject's left, i.e. the image right of a
  face looking at the camera; y down; z into the head), metres, origin at the midpoint of the outer
  eye corners (dlib 36, 45). ``position`` is H's origin in C.
- Angles: the head's attitude relative to *facing the camera* from where it is:
  ``head_to_camera = L(position) @ A @ euler_to_matrix(roll, pitch, yaw) @ A.T`` with
  `labdrone.geometry.euler_to_matrix` (the project's z-y'-x'' angles) of the head's
  forward-left-up axes, ``A = HEAD_FLU_TO_H`` (those axes in H) and ``L`` the line-of-sight
  rotation (`facing_rotation`: its z axis from the camera centre to the head origin, its x axis
  horizontal in C). A student looking into the webcam has yaw = pitch = roll = 0 wherever the
  head is. yaw > 0 turns the face towards the student's left (the nose moves to the image
  right), pitch > 0 is nose down, roll > 0 tilts the head towards the student's right shoulder
  (the image-left eye goes lower).

Script (TOML; angles in degrees and distances in metres at this edge, radians inside)::

    duration_s = 10.0           # clip length
    fps = 15.0
    seed = 1                    # noise, sway
    expression_interpolation = "linear"   # or "step": au4 and smile hold until their next key
    [camera]                    # all optional
    width_px = 640              # even (H.264)
    height_px = 480
    focal_px = 600.0
    noise_sigma_dn = 2.0        # Gaussian sensor noise, grey levels
    blur_sigma_px = 0.0         # fixed (defocus) Gaussian blur
    motion_blur = true          # head-speed blur over the exposure
    exposure_s = 0.02
    [sway]                      # optional: smooth seeded head motion added to the keyframes (RMS)
    yaw_deg = 1.0
    pitch_deg = 0.5
    roll_deg = 0.3
    position_m = 0.003
    period_s = 3.0
    [[keyframe]]                # at least one; t_s strictly increasing
    t_s = 0.0                   # keyframe[0] must set every channel but gain and offset_dn
    yaw_deg = 0.0               # [-60, 60]; pitch_deg, roll_deg [-45, 45]
    pitch_deg = 0.0
    roll_deg = 0.0
    x_m = 0.0                   # head origin in the webcam frame
    y_m = 0.0
    z_m = 0.6                   # [0.25, 3]
    au4 = 0.0                   # [0, 1]
    smile = 0.0                 # [0, 1]
    gain = 1.0                  # optional lighting: image = gain * image + offset_dn
    offset_dn = 0.0
    [[keyframe]]
    t_s = 20.0
    au4 = 1.0                   # later keyframes set only the channels that get a key here

Each channel is a track of its own keys: a keyframe that omits a channel puts no key on it (the
channel keeps interpolating between the keys it has). Channels are linear between their keys and
held before the first and after the last; the expressions are steps (a key's value holds until
the channel's next key) with ``expression_interpolation = "step"``. Every bad value is a
`LabConfigError` naming the file, the keyframe (``keyframe[3].yaw_deg``), what was expected and
what came.

Truth file (`SyntheticStudent.write`, CSV with a header, one row per frame): ``frame``, ``t_s``,
``visible`` (0/1), ``yaw_rad``, ``pitch_rad``, ``roll_rad``, ``x_m``, ``y_m``, ``z_m``,
``r00`` ... ``r22`` (head_to_camera, row-major), ``au4``, ``smile``, ``angular_speed_rad_s``, then
``u0, v0, ..., u67, v67`` (the 68 projected landmarks, px). `read_truth` reads it back.

Limits of the approximation: the photo is planar, warped piecewise-affinely; out-of-plane rotation
moves its pixels where the 3D landmarks project but cannot show what the photo does not (the far
cheek and ear, the side of the nose): good to about ±20° yaw, usable to ±30°, distorted beyond
(allowed to 60° for "looking away", where a real detector also fails). The nose covers the cheek
by painter's order, not true occlusion. The hair, neck and collar inside the head ring move
rigidly with the head; the band between the ring and the frame border stretches (no torso).
Expression changes move landmark-mesh triangles only (no wrinkles, no teeth appearing: the
neutral face is the photo's smile with the lips pressed together). Motion blur is one linear kernel
per frame along the landmarks' principal motion, applied to the head region.
"""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.config_reader import LabConfigError, TableReader
from labdrone.geometry import euler_to_matrix, matrix_to_euler, rotation_angle

from .face_mesh import FaceModel, MeshWarper, astronaut_face, fit_similarity

__all__ = [
    "HEAD_FLU_TO_H",
    "ScriptedState",
    "CHANNELS",
    "WebcamSettings",
    "SwaySettings",
    "StudentScript",
    "StudentTruth",
    "SyntheticStudent",
    "facing_rotation",
    "head_to_camera_rotation",
    "head_angles",
    "load_student_script",
    "parse_student_script",
    "read_truth",
]

# columns: the head's forward-left-up axes in H (forward = out of the face = -z_H); the same
# matrix as labdrone.perception.faces.head_pose.HEAD_FLU_TO_H
HEAD_FLU_TO_H = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def facing_rotation(position: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) head_to_camera of a head at ``position`` (3,) m in C that looks into the camera: z
    along the line of sight away from the camera, x horizontal in C (perpendicular to y_C);
    identity on the optical axis. (Same rule as `labdrone.perception.faces.head_pose`.)"""
    t = np.asarray(position, dtype=float)
    z = t / np.linalg.norm(t)
    x = np.cross([0.0, 1.0, 0.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    return np.column_stack([x, np.cross(z, x), z])


def head_to_camera_rotation(yaw: float, pitch: float, roll: float,
                            position: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) rotation H -> C of a head at ``position`` (3,) m in C with angles (rad) relative to
    facing the camera (module docstring)."""
    return facing_rotation(position) @ HEAD_FLU_TO_H @ euler_to_matrix(roll, pitch, yaw) @ HEAD_FLU_TO_H.T


def head_angles(head_to_camera: NDArray[np.float64],
                position: NDArray[np.float64]) -> tuple[float, float, float]:
    """(yaw, pitch, roll) rad of a (3, 3) rotation H -> C at ``position`` (3,) m; inverse of
    `head_to_camera_rotation`."""
    facing = facing_rotation(position).T @ head_to_camera
    roll, pitch, yaw = matrix_to_euler(HEAD_FLU_TO_H.T @ facing @ HEAD_FLU_TO_H)
    return yaw, pitch, roll


@dataclass(frozen=True)
class ScriptedState:
    """The script at time ``t`` (s): head angles (rad), head origin in C (m), expressions in
    [0, 1], lighting gain and offset (grey levels)."""

    t: float
    yaw: float
    pitch: float
    roll: float
    position: tuple[float, float, float]
    au4: float
    smile: float
    gain: float
    offset_dn: float


# channel: (TOML key, scale to SI, (lo, hi) at the edge, required in keyframe[0], default)
CHANNELS: dict[str, tuple[str, float, tuple[float, float], bool, float]] = {
    "yaw": ("yaw_deg", math.pi / 180.0, (-60.0, 60.0), True, 0.0),
    "pitch": ("pitch_deg", math.pi / 180.0, (-45.0, 45.0), True, 0.0),
    "roll": ("roll_deg", math.pi / 180.0, (-45.0, 45.0), True, 0.0),
    "x": ("x_m", 1.0, (-1.0, 1.0), True, 0.0),
    "y": ("y_m", 1.0, (-1.0, 1.0), True, 0.0),
    "z": ("z_m", 1.0, (0.25, 3.0), True, 0.0),
    "au4": ("au4", 1.0, (0.0, 1.0), True, 0.0),
    "smile": ("smile", 1.0, (0.0, 1.0), True, 0.0),
    "gain": ("gain", 1.0, (0.0, 4.0), False, 1.0),
    "offset_dn": ("offset_dn", 1.0, (-128.0, 128.0), False, 0.0),
}
EXPRESSION_CHANNELS = ("au4", "smile")


@dataclass(frozen=True)
class WebcamSettings:
    """The webcam: image size (px), focal length (px), noise (grey levels), blur, exposure (s)."""

    width_px: int = 640
    height_px: int = 480
    focal_px: float = 600.0
    noise_sigma_dn: float = 2.0
    blur_sigma_px: float = 0.0
    motion_blur: bool = True
    exposure_s: float = 0.02

    @property
    def K(self) -> NDArray[np.float64]:
        """(3, 3) camera matrix, principal point at the image centre."""
        f = self.focal_px
        return np.array([[f, 0.0, self.width_px / 2.0], [0.0, f, self.height_px / 2.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SwaySettings:
    """Smooth seeded head motion added to the keyframes: RMS angles (rad) and position (m)."""

    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    position_m: float = 0.0
    period_s: float = 3.0


@dataclass(frozen=True, eq=False)
class StudentScript:
    """A validated student script (see the module docstring for the TOML).

    ``keys[name]`` is the channel's (times (n,) s, values (n,) SI) from the keyframes that set it.
    """

    file: Path
    duration_s: float
    fps: float
    seed: int
    expression_step: bool
    camera: WebcamSettings
    sway: SwaySettings
    keys: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]

    @property
    def n_frames(self) -> int:
        """Frames in the clip, at ``t = k / fps`` for k = 0 .. n_frames - 1."""
        return max(1, round(self.duration_s * self.fps))

    def channel(self, name: str, t: float) -> float:
        """Channel ``name`` at ``t`` (s): linear between its keys (or a step for the expressions
        with ``expression_interpolation = "step"``), held before the first and after the last."""
        times, values = self.keys[name]
        if self.expression_step and name in EXPRESSION_CHANNELS:
            return float(values[max(int(np.searchsorted(times, t, side="right")) - 1, 0)])
        return float(np.interp(t, times, values))

    def sample(self, t: float) -> ScriptedState:
        """The script at ``t`` (s), without sway."""
        v = {name: self.channel(name, t) for name in CHANNELS}
        return ScriptedState(t=t, yaw=v["yaw"], pitch=v["pitch"], roll=v["roll"],
                             position=(v["x"], v["y"], v["z"]), au4=v["au4"], smile=v["smile"],
                             gain=v["gain"], offset_dn=v["offset_dn"])


def load_student_script(path: str | Path) -> StudentScript:
    """Read and validate a student script (TOML); `LabConfigError` names file, key and keyframe."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            table = tomllib.load(fh)
    except OSError as exc:
        raise LabConfigError(f"{path}: cannot read the student script ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise LabConfigError(f"{path}: not valid TOML ({exc})") from None
    return parse_student_script(table, file=path)


def parse_student_script(table: dict, *, file: Path) -> StudentScript:
    """Validate a parsed TOML table as a student script (see `load_student_script`)."""
    r = TableReader(table, file=file)
    duration = r.float("duration_s", lo=0.0, hi=3600.0, lo_open=True)
    fps = r.float("fps", lo=1.0, hi=120.0)
    seed = r.int("seed", lo=0)
    step = r.str("expression_interpolation", "linear", choices=("linear", "step")) == "step"

    c = r.table("camera", required=False)
    d = WebcamSettings()
    camera = WebcamSettings(
        width_px=_even(c, "width_px", d.width_px), height_px=_even(c, "height_px", d.height_px),
        focal_px=c.float("focal_px", d.focal_px, lo=50.0, hi=5000.0),
        noise_sigma_dn=c.float("noise_sigma_dn", d.noise_sigma_dn, lo=0.0, hi=50.0),
        blur_sigma_px=c.float("blur_sigma_px", d.blur_sigma_px, lo=0.0, hi=20.0),
        motion_blur=c.bool("motion_blur", d.motion_blur),
        exposure_s=c.float("exposure_s", d.exposure_s, lo=0.0, hi=0.2),
    )
    c.finish()

    s = r.table("sway", required=False)
    sway = SwaySettings(
        yaw=math.radians(s.float("yaw_deg", 0.0, lo=0.0, hi=10.0)),
        pitch=math.radians(s.float("pitch_deg", 0.0, lo=0.0, hi=10.0)),
        roll=math.radians(s.float("roll_deg", 0.0, lo=0.0, hi=10.0)),
        position_m=s.float("position_m", 0.0, lo=0.0, hi=0.05),
        period_s=s.float("period_s", 3.0, lo=0.1, hi=60.0),
    )
    s.finish()

    times: dict[str, list[float]] = {name: [] for name in CHANNELS}
    values: dict[str, list[float]] = {name: [] for name in CHANNELS}
    previous_t = -math.inf
    for i, k in enumerate(r.tables("keyframe", min_count=1)):
        t = k.float("t_s", lo=0.0, hi=duration)
        if t <= previous_t:
            raise LabConfigError(f"{file}: {k.key('t_s')}: expected a time after keyframe[{i - 1}].t_s = "
                                 f"{previous_t} (times must increase); got {t}")
        previous_t = t
        for name, (key, scale, (lo, hi), required, _default) in CHANNELS.items():
            if i == 0 and required and not k.has(key):
                raise LabConfigError(f"{file}: {k.key(key)}: missing; the first keyframe sets every "
                                     f"channel: expected a number in [{lo:g}, {hi:g}]")
            if k.has(key):
                times[name].append(t)
                values[name].append(scale * k.float(key, lo=lo, hi=hi, lo_open=name == "gain"))
        k.finish()
    r.finish()
    keys = {name: (np.array(times[name] or [0.0]), np.array(values[name] or [CHANNELS[name][4]]))
            for name in CHANNELS}
    return StudentScript(file=file, duration_s=duration, fps=fps, seed=seed, expression_step=step,
                         camera=camera, sway=sway, keys=keys)


def _even(r: TableReader, name: str, default: int) -> int:
    v = r.int(name, default, lo=64, hi=4096)
    if v % 2:
        raise r.error(name, "an even integer in [64, 4096] (H.264 needs even sizes)", v)
    return v


@dataclass(frozen=True, eq=False)
class StudentTruth:
    """What the webcam frame at ``t`` really shows.

    Attributes
    ----------
    t : s. yaw, pitch, roll : rad, the head angles relative to facing the camera (module
        docstring), sway included.
    position : (3,) m, the head frame's origin in the webcam frame C.
    head_to_camera : (3, 3) rotation H -> C.
    au4, smile : intensities in [0, 1].
    landmarks_px : (68, 2) px, the 68 landmarks (dlib order) projected into the image.
    visible : all 68 landmarks in front of the camera and inside the image.
    angular_speed : rad/s, the head's rotation rate (central difference over 2 ms).
    """

    t: float
    yaw: float
    pitch: float
    roll: float
    position: NDArray[np.float64]
    head_to_camera: NDArray[np.float64]
    au4: float
    smile: float
    landmarks_px: NDArray[np.float64]
    visible: bool
    angular_speed: float


_TRUTH_HEAD = (["frame", "t_s", "visible", "yaw_rad", "pitch_rad", "roll_rad", "x_m", "y_m", "z_m"]
               + [f"r{i}{j}" for i in range(3) for j in range(3)]
               + ["au4", "smile", "angular_speed_rad_s"] + [f"{a}{i}" for i in range(68) for a in "uv"])


class SyntheticStudent:
    """A scripted student rendered by the webcam; deterministic in (script, t).

    Parameters
    ----------
    script : the validated `StudentScript`.
    face : the face to pose (default: `astronaut_face`).

    ``frame(t)`` renders one frame, ``iter_frames()`` the clip, ``write`` a video and its truth;
    ``truth(t)`` gives the truth alone (~0.2 ms). Rendering a 640x480 frame costs ~8 ms of CPU
    (warp ~6, noise ~1, motion blur when the head moves); writing adds the encoder's share.
    """

    def __init__(self, script: StudentScript, *, face: FaceModel | None = None) -> None:
        self.script = script
        self.face = face if face is not None else astronaut_face()
        cam = script.camera
        self.K = cam.K
        w, h = cam.width_px, cam.height_px
        # the background: the photo placed by the similarity that puts the face where the first
        # keyframe's position (looking into the camera, as photographed) projects it
        start = np.array(script.sample(0.0).position)
        ref_px, _ = self._project(self.face.vertices_head(0.0, 1.0), facing_rotation(start), start)
        photo_to_image = fit_similarity(self.face.vertices_px, ref_px)
        image_to_photo = cv2.invertAffineTransform(photo_to_image)
        xs, ys = np.linspace(-0.5, w - 0.5, 5), np.linspace(-0.5, h - 0.5, 4)
        self._border_px = np.array([(x, y) for y in (-0.5, h - 0.5) for x in xs]
                                   + [(x, y) for x in (-0.5, w - 0.5) for y in ys[1:-1]])
        border_photo = self._border_px @ image_to_photo[:, :2].T + image_to_photo[:, 2]
        n_head = len(self.face.vertices_px)
        self._warper = MeshWarper(np.vstack([self.face.vertices_px, border_photo]),
                                  size=(w, h), head_vertices=np.arange(n_head + len(border_photo)) < n_head)
        rng = np.random.default_rng([script.seed, 0])
        # sensor noise: 4 unit-normal fields, a random one and a random shift per frame
        self._noise = rng.standard_normal((4, h + 32, w + 32, 3), dtype=np.float32)
        # sway: 3 sinusoids per channel (yaw, pitch, roll, x, y, z), unit RMS
        p = script.sway.period_s
        self._sway_f = rng.uniform(0.5, 1.6, (6, 3)) / p
        self._sway_phase = rng.uniform(0.0, 2.0 * math.pi, (6, 3))
        amp = rng.uniform(0.5, 1.0, (6, 3))
        self._sway_amp = amp / np.sqrt((amp**2).sum(1, keepdims=True) / 2.0)

    @classmethod
    def from_script(cls, path: str | Path, *, face: FaceModel | None = None) -> SyntheticStudent:
        """The student of the script file ``path`` (see `load_student_script`)."""
        return cls(load_student_script(path), face=face)

    @property
    def n_frames(self) -> int:
        return self.script.n_frames

    # --- geometry -------------------------------------------------------------------------------

    def _project(self, p_head: NDArray[np.float64], head_to_camera: NDArray[np.float64],
                 position: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pinhole projection of (N, 3) points in H: (N, 2) px and (N,) depth (m)."""
        p_cam = p_head @ head_to_camera.T + position
        uv = p_cam[:, :2] / p_cam[:, 2:3] * self.K[0, 0] + self.K[:2, 2]
        return uv, p_cam[:, 2]

    def pose(self, t: float) -> tuple[ScriptedState, NDArray[np.float64]]:
        """The scripted state at ``t`` (s) with sway, and its (3, 3) head_to_camera rotation."""
        k = self.script.sample(t)
        s = self.script.sway
        wave = (self._sway_amp * np.sin(2.0 * math.pi * self._sway_f * t + self._sway_phase)).sum(1)
        k = ScriptedState(t=t, yaw=k.yaw + s.yaw * wave[0], pitch=k.pitch + s.pitch * wave[1],
                          roll=k.roll + s.roll * wave[2],
                          position=tuple(float(v) for v in np.array(k.position) + s.position_m * wave[3:6]),
                          au4=k.au4, smile=k.smile, gain=k.gain, offset_dn=k.offset_dn)
        return k, head_to_camera_rotation(k.yaw, k.pitch, k.roll, np.array(k.position))

    def landmarks_head(self, au4: float, smile: float) -> NDArray[np.float64]:
        """The 68 landmarks (68, 3) m in H with the expressions applied (the truth's 3D points)."""
        return self.face.landmarks_head(au4, smile)

    def truth(self, t: float) -> StudentTruth:
        """The ground truth of the frame at ``t`` (s), without rendering it."""
        k, rot = self.pose(t)
        position = np.array(k.position)
        uv, z = self._project(self.landmarks_head(k.au4, k.smile), rot, position)
        w, h = self.script.camera.width_px, self.script.camera.height_px
        visible = bool((z > 0).all() and (uv >= -0.5).all() and (uv[:, 0] <= w - 0.5).all()
                       and (uv[:, 1] <= h - 0.5).all())
        dt = 1e-3
        r_before, r_after = self.pose(max(t - dt, 0.0))[1], self.pose(t + dt)[1]
        speed = rotation_angle(r_after @ r_before.T) / (t + dt - max(t - dt, 0.0))
        return StudentTruth(t=t, yaw=float(k.yaw), pitch=float(k.pitch), roll=float(k.roll),
                            position=position, head_to_camera=rot, au4=k.au4, smile=k.smile, landmarks_px=uv,
                            visible=visible, angular_speed=float(speed))

    # --- rendering ------------------------------------------------------------------------------

    def _mesh_points(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64], ScriptedState]:
        k, rot = self.pose(t)
        pts = self.face.vertices_head(k.au4, k.smile)
        uv, z = self._project(pts, rot, np.array(k.position))
        return uv, z, k

    def frame(self, t: float) -> tuple[NDArray[np.uint8], StudentTruth]:
        """The webcam image at ``t`` (s): (H, W, 3) uint8 BGR, and its `StudentTruth`."""
        if not (math.isfinite(t) and t >= 0.0):
            raise ValueError(f"SyntheticStudent.frame: t must be a finite time >= 0 s; got {t!r}")
        cam = self.script.camera
        uv, z, k = self._mesh_points(t)
        dst = np.vstack([uv, self._border_px])
        depth = np.concatenate([z, np.full(len(self._border_px), 1e3)])  # the border is farthest
        image, ids = self._warper.warp(self.face.photo, dst, depth)
        if cam.motion_blur and cam.exposure_s > 0.0:
            image = self._motion_blur(image, ids, t)
        if cam.blur_sigma_px > 0.0:
            image = cv2.GaussianBlur(image, (0, 0), cam.blur_sigma_px)
        image = self._expose(image, t, k.gain, k.offset_dn)
        return image, self.truth(t)

    def _motion_blur(self, image: NDArray[np.uint8], ids: NDArray[np.uint8], t: float) -> NDArray[np.uint8]:
        """Blur the head over the exposure [t - e/2, t + e/2] along its principal image motion."""
        e = self.script.camera.exposure_s
        before = self._mesh_points(max(t - e / 2.0, 0.0))[0][:68]
        after = self._mesh_points(t + e / 2.0)[0][:68]
        d = after - before  # (68, 2) px
        evals, evecs = np.linalg.eigh(d.T @ d / len(d))
        length = math.sqrt(max(evals[-1], 0.0))  # RMS displacement along the principal direction
        if length < 0.5:
            return image
        direction = evecs[:, -1]
        size = 2 * math.ceil(length / 2.0) + 1
        kernel = np.zeros((size * 8, size * 8), np.float32)  # drawn at 8x, then averaged down
        c = np.array([size * 4.0, size * 4.0]) - 0.5
        a, b = c - direction * length * 4.0, c + direction * length * 4.0
        cv2.line(kernel, (round(a[0] * 16), round(a[1] * 16)),
                 (round(b[0] * 16), round(b[1] * 16)), 1.0, 8, cv2.LINE_AA, 4)
        kernel = cv2.resize(kernel, (size, size), interpolation=cv2.INTER_AREA)
        kernel /= kernel.sum()
        mask = self._warper.head_mask(ids)
        ys, xs = np.nonzero(mask)
        if len(ys) == 0:
            return image
        pad = size
        y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, image.shape[0])
        x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, image.shape[1])
        roi = image[y0:y1, x0:x1]
        blurred = cv2.filter2D(roi, -1, kernel, borderType=cv2.BORDER_REPLICATE)
        alpha = cv2.filter2D(mask[y0:y1, x0:x1].astype(np.float32), -1, kernel)[..., None]
        out = image.copy()
        out[y0:y1, x0:x1] = (alpha * blurred + (1.0 - alpha) * roi + 0.5).astype(np.uint8)
        return out

    def _expose(self, image: NDArray[np.uint8], t: float, gain: float, offset_dn: float) -> NDArray[np.uint8]:
        """gain * image + offset + noise, saturated to uint8; the noise is seeded by (seed, t)."""
        cam = self.script.camera
        if cam.noise_sigma_dn <= 0.0:
            if (gain, offset_dn) == (1.0, 0.0):
                return image
            return cv2.convertScaleAbs(image, alpha=gain, beta=offset_dn)
        rng = np.random.default_rng([self.script.seed, 1, round(t * 1e6)])
        field, dy, dx = rng.integers(0, 4), rng.integers(0, 33), rng.integers(0, 33)
        noise = self._noise[field, dy:dy + cam.height_px, dx:dx + cam.width_px]
        return cv2.addWeighted(image, gain, noise, cam.noise_sigma_dn, offset_dn, dtype=cv2.CV_8U)

    def iter_frames(self) -> Iterator[tuple[NDArray[np.uint8], StudentTruth]]:
        """The clip: ``frame(k / fps)`` for k = 0 .. n_frames - 1."""
        for i in range(self.n_frames):
            yield self.frame(i / self.script.fps)

    # --- output ---------------------------------------------------------------------------------

    def write(self, video_path: str | Path, truth_path: str | Path, *, codec: str | None = None,
              threads: int = 1) -> int:
        """Render the clip into an MP4 and its truth CSV (module docstring); returns the frame count.

        Parameters
        ----------
        video_path : the .mp4 to write. truth_path : the .csv to write.
        codec : PyAV encoder name; default libx264 (CRF 18) when available, else mpeg4.
        threads : encoder threads (1: leave the other cores to the rest of the machine).
        """
        import av

        video_path, truth_path = Path(video_path), Path(truth_path)
        cam = self.script.camera
        if codec is None:
            codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        with av.open(str(video_path), "w") as container, open(truth_path, "w", newline="") as fh:
            stream = container.add_stream(codec, rate=Fraction(self.script.fps).limit_denominator(1001))
            stream.width, stream.height, stream.pix_fmt = cam.width_px, cam.height_px, "yuv420p"
            stream.codec_context.thread_count = threads
            if codec == "libx264":
                stream.options = {"crf": "18", "preset": "veryfast"}
            else:
                stream.codec_context.bit_rate = 8_000_000
            out = csv.writer(fh)
            out.writerow(_TRUTH_HEAD)
            count = 0
            for i, (image, truth) in enumerate(self.iter_frames()):
                vf = av.VideoFrame.from_ndarray(image, format="bgr24")
                vf.pts = i
                for packet in stream.encode(vf):
                    container.mux(packet)
                out.writerow(_truth_row(i, truth))
                count += 1
            for packet in stream.encode():
                container.mux(packet)
        return count


def _truth_row(i: int, tr: StudentTruth) -> list:
    return ([i, f"{tr.t:.6f}", int(tr.visible)] + [repr(float(v)) for v in (tr.yaw, tr.pitch, tr.roll)]
            + [repr(float(v)) for v in tr.position] + [repr(float(v)) for v in tr.head_to_camera.ravel()]
            + [repr(tr.au4), repr(tr.smile), repr(tr.angular_speed)]
            + [f"{v:.4f}" for v in tr.landmarks_px.ravel()])


def read_truth(path: str | Path) -> list[StudentTruth]:
    """The `StudentTruth` rows of a truth CSV written by `SyntheticStudent.write`."""
    path = Path(path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0] != _TRUTH_HEAD:
        got = rows[0][:4] if rows else "an empty file"
        raise ValueError(f"{path}: not a synthetic-student truth file (expected the header "
                         f"{', '.join(_TRUTH_HEAD[:4])}, ...; got {got})")
    out = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(_TRUTH_HEAD):
            raise ValueError(f"{path}: line {n}: expected {len(_TRUTH_HEAD)} columns; got {len(row)}")
        v = np.array(row[3:], float)
        out.append(StudentTruth(t=float(row[1]), yaw=float(v[0]), pitch=float(v[1]), roll=float(v[2]),
                                position=v[3:6], head_to_camera=v[6:15].reshape(3, 3), au4=float(v[15]),
                                smile=float(v[16]), landmarks_px=v[18:].reshape(68, 2),
                                visible=row[2] == "1", angular_speed=float(v[17])))
    return out
