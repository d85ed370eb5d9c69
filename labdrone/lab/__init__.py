"""The lab description: the room, its instruments, the cameras, the mission figures, the simulator.

A lab is one TOML file (``trees/lab.toml`` ships as the default) read with `tomllib` by `load_lab`.
Every field is validated; a bad file raises `LabConfigError` naming the file, the key as a dotted
path (``instruments[1].width_m``), what was expected and what came. Unknown keys are refused too
(a typo must not silently fall back to a default). The generic validated reader lives in
`labdrone.config_reader` (`TableReader`); this module owns the lab schema.

Dataclass fields keep the TOML key's name and unit (``width_m``, ``facing_deg``, ``rate_hz``); the
properties give the SI/radian values and the transforms the code wants (``plane_to_world``,
``camera_to_body``). Image paths are resolved relative to the TOML file.

Plane frames (instruments, pad, teacher): origin at the centre of the plane, x along the texture's
u axis (image right), y along its v axis (image down), z into the plane (away from a viewer in
front of it) -- the OpenCV object-frame convention, so a camera looking straight at the panel has
``camera_to_plane`` rotation close to identity.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from labdrone.config_reader import (  # re-exported: the lab's errors
    LabConfigError,
    TableReader,
)
from labdrone.drone.types import FirmwareLimits
from labdrone.geometry import (
    BOTTOM_CAMERA_TO_BODY_ROTATION,
    FRONT_CAMERA_TO_BODY_ROTATION,
    euler_to_matrix,
    make_transform,
)
from labdrone.lab.affect import AffectConfig, parse_affect
from labdrone.lab.interventions import InterventionsConfig, parse_interventions
from labdrone.lab.student import StudentConfig, WebcamConfig, parse_student
from labdrone.lab.web import WebConfig, parse_web

if TYPE_CHECKING:
    from labdrone.drone.sim.config import SimConfig

__all__ = [
    "LabConfigError",
    "CameraConfig",
    "PoseKeyframe",
    "InstrumentConfig",
    "PadConfig",
    "TeacherConfig",
    "BenchConfig",
    "RoomConfig",
    "HomeConfig",
    "MissionConfig",
    "FailsafeConfig",
    "MavlinkConfig",
    "LabConfig",
    "AffectConfig",
    "StudentConfig",
    "WebcamConfig",
    "load_lab",
    "parse_lab",
    "default_lab_path",
    "plane_axes_to_world",
]

INSTRUMENT_KINDS = ("oscilloscope", "multimeter", "signal_generator")


# --------------------------------------------------------------------------------------------
# Geometry helpers shared by the config types
# --------------------------------------------------------------------------------------------


def plane_axes_to_world(center: NDArray[np.float64], facing: float, *, tilt: float = 0.0) -> NDArray[np.float64]:
    """``plane_to_world`` (4, 4) of a plane facing the horizontal direction ``facing`` (rad).

    ``facing`` is the yaw of the plane's outward normal in the world (0 = the panel looks along
    +x). ``tilt`` (rad) leans the top of the panel back (positive = the panel faces slightly up).
    The plane frame: x = texture right as seen by a viewer in front, y = texture down, z = -normal.
    """
    n = np.array([math.cos(facing), math.sin(facing), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(-n, up)  # viewer looks along -n with z up
    down = -up
    if tilt != 0.0:
        # rotate normal and down about the right axis: the top leans away from the viewer
        c, s = math.cos(tilt), math.sin(tilt)
        n, down = c * n + s * up, c * down + s * n
    rot = np.column_stack([right, down, -n])
    return make_transform(rot, np.asarray(center, dtype=float))


# --------------------------------------------------------------------------------------------
# Config types
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CameraConfig:
    """One of the two cameras: pinhole intrinsics, plumb-bob distortion and extrinsics.

    ``position_m`` is the camera centre in the body frame (FLU, m); the rotation is the standard
    one of `labdrone.geometry` (front or bottom) followed by a small correction
    ``rpy_correction_deg`` (roll, pitch, yaw about the body axes) for a mounting error.
    ``render_distortion`` says whether the simulator distorts its images (otherwise pinhole).
    """

    name: str
    width: int
    height: int
    rate_hz: float
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]
    position_m: tuple[float, float, float]
    rpy_correction_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    render_distortion: bool = False

    @property
    def K(self) -> NDArray[np.float64]:
        """Intrinsic matrix (3, 3), pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> NDArray[np.float64]:
        """Plumb-bob (k1, k2, p1, p2, k3), shape (5,), OpenCV order."""
        return np.array(self.distortion, dtype=float)

    @property
    def camera_to_body(self) -> NDArray[np.float64]:
        """``camera_to_body`` (4, 4): camera axes (OpenCV) and centre in the body frame (m)."""
        base = FRONT_CAMERA_TO_BODY_ROTATION if self.name == "front" else BOTTOM_CAMERA_TO_BODY_ROTATION
        r, p, y = (math.radians(a) for a in self.rpy_correction_deg)
        return make_transform(euler_to_matrix(r, p, y) @ base, np.array(self.position_m, dtype=float))


@dataclass(frozen=True)
class PoseKeyframe:
    """Where a movable object is at time ``t_s`` (s from the start of the simulation)."""

    t_s: float
    center_m: tuple[float, float, float]
    facing_deg: float


def _interpolate_pose(
    keyframes: tuple[PoseKeyframe, ...], center_m: tuple[float, float, float], facing_deg: float, t: float
) -> tuple[NDArray[np.float64], float]:
    """Centre (3,) m and facing (rad) at ``t``: linear between keyframes, held outside them."""
    if not keyframes:
        return np.array(center_m, dtype=float), math.radians(facing_deg)
    if t <= keyframes[0].t_s:
        k = keyframes[0]
        return np.array(k.center_m, dtype=float), math.radians(k.facing_deg)
    for a, b in zip(keyframes[:-1], keyframes[1:]):
        if t <= b.t_s:
            s = (t - a.t_s) / (b.t_s - a.t_s)
            c = (1.0 - s) * np.array(a.center_m) + s * np.array(b.center_m)
            d = (b.facing_deg - a.facing_deg + 180.0) % 360.0 - 180.0  # shortest way round
            return c, math.radians(a.facing_deg + s * d)
    k = keyframes[-1]
    return np.array(k.center_m, dtype=float), math.radians(k.facing_deg)


@dataclass(frozen=True)
class InstrumentConfig:
    """A measurement instrument whose front panel the drone inspects.

    ``center_m`` is the panel centre in the world (m), ``facing_deg`` the yaw of its outward
    normal. ``path`` (optional) moves it over time: keyframes, linear in between; before the first
    keyframe the first one holds. ``screen_px`` (u0, v0, u1, v1) is the screen rectangle of the
    template (texture pixels) on which the simulator draws a live trace (oscilloscope).
    """

    name: str
    kind: str
    template: Path
    width_m: float
    height_m: float
    center_m: tuple[float, float, float]
    facing_deg: float
    tilt_deg: float = 0.0
    screen_px: tuple[int, int, int, int] | None = None
    path: tuple[PoseKeyframe, ...] = ()

    def plane_to_world(self, t: float = 0.0) -> NDArray[np.float64]:
        """``plane_to_world`` (4, 4) of the panel at time ``t`` (s); see the module docstring."""
        c, facing = _interpolate_pose(self.path, self.center_m, self.facing_deg, t)
        return plane_axes_to_world(c, facing, tilt=math.radians(self.tilt_deg))


@dataclass(frozen=True)
class PadConfig:
    """The landing / recharge pad lying on the floor (world origin is its centre by convention).

    The texture's up (-v) points along the world direction ``yaw_deg`` (0 = +x), so the bottom
    camera of a drone at heading ``yaw_deg`` sees it upright.
    """

    template: Path
    size_m: float
    center_m: tuple[float, float, float]
    yaw_deg: float = 0.0

    def plane_to_world(self) -> NDArray[np.float64]:
        """``plane_to_world`` (4, 4): x = texture right, y = texture down, z = down (into the floor)."""
        yaw = math.radians(self.yaw_deg)
        up_dir = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # texture top
        right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])  # seen from above, heading yaw
        rot = np.column_stack([right, -up_dir, [0.0, 0.0, -1.0]])
        return make_transform(rot, np.array(self.center_m, dtype=float))


@dataclass(frozen=True)
class TeacherConfig:
    """The teacher at a desk: where the teacher's face is (the teacher call's prior, thesis §4.7.2)
    and, for the simulator, a face photograph on a vertical plane (head and shoulders).

    ``center_m``/``facing_deg`` place the picture (the yaw of its outward normal, as the
    instruments'); ``path`` (optional) moves and turns it over time (keyframes, linear in between,
    the first held before it): the teacher walking and turning the head. ``face_px`` (u, v) is the
    head origin of `labdrone.perception.faces.model` (the midpoint of the outer eye corners) in
    the picture's pixels; the planar portrait's head frame is the picture's plane frame moved
    there (x to the subject's left, y down, z into the picture): its "head pose" is the plane's.
    ``present = false``: no teacher in the lab today (a teacher call is refused).
    """

    image: Path
    width_m: float
    height_m: float
    center_m: tuple[float, float, float]
    facing_deg: float
    face_px: tuple[float, float] | None = None
    present: bool = True
    path: tuple[PoseKeyframe, ...] = ()

    def plane_to_world(self, t: float = 0.0) -> NDArray[np.float64]:
        """``plane_to_world`` (4, 4) of the picture at time ``t`` (s); see the module docstring."""
        c, facing = _interpolate_pose(self.path, self.center_m, self.facing_deg, t)
        return plane_axes_to_world(c, facing)

    def face_offset_m(self, image_width_px: int, image_height_px: int) -> NDArray[np.float64]:
        """(3,) the head origin in the plane frame (m) for a picture of that many pixels: the
        ``face_px`` pixel centre on the plane (the plane's centre without ``face_px``)."""
        if self.face_px is None:
            return np.zeros(3)
        u, v = self.face_px
        return np.array([(u + 0.5) * self.width_m / image_width_px - 0.5 * self.width_m,
                         (v + 0.5) * self.height_m / image_height_px - 0.5 * self.height_m, 0.0])

    def face_to_world(self, t: float = 0.0, *, image_size_px: tuple[int, int] | None = None) -> NDArray[np.float64]:
        """``head_to_world`` (4, 4) of the portrait's face at ``t`` (s): the plane frame moved to
        `face_offset_m`; ``image_size_px`` (width, height) of the picture (default: read from
        ``image``)."""
        if image_size_px is None:
            image_size_px = _image_size(self.image)
        p2w = self.plane_to_world(t)
        out = p2w.copy()
        out[:3, 3] = p2w[:3, 3] + p2w[:3, :3] @ self.face_offset_m(*image_size_px)
        return out


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) px of a PNG (from its IHDR chunk; no image library needed here)."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n":
        raise LabConfigError(f"{path}: expected a PNG image (teacher.image)")
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


@dataclass(frozen=True)
class BenchConfig:
    """A box standing on the floor: bench, table, desk or a floor step (ultrasound jumps over it).

    ``center_m`` (x, y) and ``size_m`` (length along its own x, width) in the world, rotated by
    ``yaw_deg``; it spans z in [0, ``height_m``].
    """

    name: str
    center_m: tuple[float, float]
    size_m: tuple[float, float]
    height_m: float
    yaw_deg: float = 0.0

    def corners_xy(self) -> tuple[tuple[float, float], ...]:
        """The four corners (x, y) of the footprint in the world (m), counter-clockwise."""
        yaw = math.radians(self.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        hx, hy = self.size_m[0] / 2.0, self.size_m[1] / 2.0
        return tuple((self.center_m[0] + c * lx - s * ly, self.center_m[1] + s * lx + c * ly)
                     for lx, ly in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)))

    def contains_xy(self, x: float, y: float) -> bool:
        """Whether the world point (x, y) (m) is over the bench top."""
        yaw = math.radians(self.yaw_deg)
        dx, dy = x - self.center_m[0], y - self.center_m[1]
        lx = math.cos(yaw) * dx + math.sin(yaw) * dy
        ly = -math.sin(yaw) * dx + math.cos(yaw) * dy
        return abs(lx) <= self.size_m[0] / 2.0 and abs(ly) <= self.size_m[1] / 2.0


@dataclass(frozen=True)
class RoomConfig:
    """The room: an axis-aligned box in the world, z from the floor (0) to ``height_m``."""

    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    height_m: float
    wall_texture: Path
    floor_texture: Path
    ceiling_texture: Path


@dataclass(frozen=True)
class HomeConfig:
    """Where the mission starts and returns: (x, y) in the world and the heading."""

    position_m: tuple[float, float]
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class MissionConfig:
    """Mission figures: altitudes (m above the floor), stand-off distances (m), durations (s)."""

    takeoff_altitude_m: float
    inspect_altitude_m: float
    return_altitude_m: float
    pad_search_altitude_m: float
    instrument_standoff_m: float
    teacher_standoff_m: float
    inspect_s: float
    teacher_call_s: float
    scale_init_s: float
    pad_hover_s: float
    max_dead_reckoning_s: float = 30.0
    """Without a map source (the real AR.Drone 2.0: no SLAM), the longest time (s) the mission
    flies on navdata odometry alone since the last landmark fix (pad or instrument homography);
    then the localisation is lost and the drone lands in place. Ignored with a map source."""


@dataclass(frozen=True)
class FailsafeConfig:
    """Thresholds of the failsafes (fractions of battery, timeouts in s)."""

    battery_return_fraction: float
    battery_land_fraction: float
    navdata_timeout_s: float
    ground_link_timeout_s: float
    localisation_lost_s: float


@dataclass(frozen=True)
class MavlinkConfig:
    """The MAVLink endpoint (pymavlink connection string) and our identity on it."""

    endpoint: str
    system_id: int = 1
    component_id: int = 1
    stream_rate_hz: float = 10.0


@dataclass(frozen=True, eq=False)
class LabConfig:
    """A whole lab description; ``source`` is the file it came from."""

    name: str
    source: Path
    room: RoomConfig
    benches: tuple[BenchConfig, ...]
    instruments: tuple[InstrumentConfig, ...]
    pad: PadConfig
    teacher: TeacherConfig
    front_camera: CameraConfig
    bottom_camera: CameraConfig
    home: HomeConfig
    mission: MissionConfig
    failsafe: FailsafeConfig
    mavlink: MavlinkConfig
    firmware: FirmwareLimits
    sim: "SimConfig" = field(default=None)  # type: ignore[assignment]  # the [sim] section
    markers: tuple = ()  # the [[markers]] boards: labdrone.lab.markers.MarkerBoardConfig
    affect: AffectConfig = field(default_factory=AffectConfig)  # [affect]: student affect, thesis §4.6
    student: StudentConfig = field(default_factory=StudentConfig)  # [student]: the student's webcam
    interventions: InterventionsConfig = field(default_factory=InterventionsConfig)  # [interventions]: thesis §4.7
    web: WebConfig = field(default_factory=WebConfig)  # [web]: the student's page, access rule (thesis §1.4.4)

    def camera(self, name: str) -> CameraConfig:
        """The camera named "front" or "bottom"."""
        if name == "front":
            return self.front_camera
        if name == "bottom":
            return self.bottom_camera
        raise KeyError(f"LabConfig.camera: expected 'front' or 'bottom'; got {name!r}")

    def instrument(self, name: str) -> InstrumentConfig:
        """The instrument called ``name``."""
        for inst in self.instruments:
            if inst.name == name:
                return inst
        names = ", ".join(i.name for i in self.instruments)
        raise KeyError(f"LabConfig.instrument: no instrument {name!r}; the lab has {names}")

    def floor_height_at(self, x: float, y: float) -> float:
        """Height (m) of whatever is below the world point (x, y): a bench top or the floor (0)."""
        h = 0.0
        for b in self.benches:
            if b.contains_xy(x, y):
                h = max(h, b.height_m)
        return h


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------


def default_lab_path() -> Path:
    """The shipped default lab, ``labdrone/trees/lab.toml``."""
    return Path(__file__).resolve().parent.parent / "trees" / "lab.toml"


def load_lab(path: str | Path) -> LabConfig:
    """Read and validate a lab description.

    Raises
    ------
    LabConfigError
        The file is missing, is not TOML, or a key is missing, unknown or out of range; the
        message names the file, the dotted key, what was expected and what came.
    """
    p = Path(path).resolve()
    try:
        with p.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise LabConfigError(f"{p}: lab description not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise LabConfigError(f"{p}: not valid TOML: {exc}") from None
    return parse_lab(data, file=p)


def parse_lab(data: dict[str, Any], *, file: Path) -> LabConfig:
    """Validate an already-parsed TOML document; ``file`` is used for messages and paths."""
    # imported here: the simulator package imports this module for its types
    from labdrone.drone.sim.config import parse_sim_config
    from labdrone.lab.markers import parse_markers

    top = TableReader(data, file=file)
    name = top.str("name")
    room = _parse_room(top.table("room"))
    benches = tuple(_parse_bench(t) for t in top.tables("benches"))
    _check_unique(top, "benches", [b.name for b in benches])
    instruments = tuple(_parse_instrument(t) for t in top.tables("instruments", min_count=1))
    _check_unique(top, "instruments", [i.name for i in instruments])
    pad = _parse_pad(top.table("pad"))
    teacher = _parse_teacher(top.table("teacher"))
    for i, b in enumerate(benches):
        _check_footprint_inside(file, f"benches[{i}]", b, room)
    for i, inst in enumerate(instruments):
        _check_inside(file, f"instruments[{i}].center_m", inst.center_m, room)
        for j, k in enumerate(inst.path):
            _check_inside(file, f"instruments[{i}].path[{j}].center_m", k.center_m, room)
    _check_inside(file, "pad.center_m", pad.center_m, room)
    if pad.center_m[0] != 0.0 or pad.center_m[1] != 0.0:
        raise LabConfigError(
            f"{file}: pad.center_m: expected x = y = 0 (the world origin is the landing-pad centre, "
            f"DESIGN.md 'Frames and units'; move the room and everything in it instead); got {list(pad.center_m)}"
        )
    _check_inside(file, "teacher.center_m", teacher.center_m, room)
    for j, k in enumerate(teacher.path):
        _check_inside(file, f"teacher.path[{j}].center_m", k.center_m, room)
    cams = top.table("cameras")
    front = _parse_camera(cams.table("front"), "front")
    bottom = _parse_camera(cams.table("bottom"), "bottom")
    cams.finish()
    home = _parse_home(top.table("home"), room)
    mission = _parse_mission(top.table("mission"))
    failsafe = _parse_failsafe(top.table("failsafe"))
    mavlink = _parse_mavlink(top.table("mavlink"))
    firmware = _parse_firmware(top.table("firmware", required=False))
    sim = parse_sim_config(top.table("sim", required=False))
    markers = parse_markers(top.tables("markers"), room=room)
    affect = parse_affect(top.table("affect", required=False))
    student = parse_student(top.table("student", required=False))
    interventions = parse_interventions(top.table("interventions", required=False))
    web = parse_web(top.table("web", required=False))
    top.finish()
    return LabConfig(
        name=name, source=file, room=room, benches=benches, instruments=instruments, pad=pad,
        teacher=teacher, front_camera=front, bottom_camera=bottom, home=home, mission=mission,
        failsafe=failsafe, mavlink=mavlink, firmware=firmware, sim=sim, markers=markers,
        affect=affect, student=student, interventions=interventions, web=web,
    )


def _check_inside(file: Path, key: str, point: tuple[float, ...], room: RoomConfig) -> None:
    x, y, z = point
    (x0, x1), (y0, y1) = room.x_range_m, room.y_range_m
    if not (x0 < x < x1 and y0 < y < y1 and 0.0 <= z < room.height_m):
        raise LabConfigError(
            f"{file}: {key}: expected a point inside the room (x in ({x0}, {x1}), y in ({y0}, {y1}), "
            f"z in [0, {room.height_m})); got {list(point)}"
        )


def _check_footprint_inside(file: Path, key: str, bench: BenchConfig, room: RoomConfig) -> None:
    """All four corners of a bench's footprint inside the room, not only its centre."""
    (x0, x1), (y0, y1) = room.x_range_m, room.y_range_m
    for j, (x, y) in enumerate(bench.corners_xy()):
        if not (x0 < x < x1 and y0 < y < y1):
            raise LabConfigError(
                f"{file}: {key}.size_m: expected the footprint (center_m {list(bench.center_m)}, size_m "
                f"{list(bench.size_m)}, yaw_deg {bench.yaw_deg}) inside the room (x in ({x0}, {x1}), y in "
                f"({y0}, {y1})); got corner {j} at [{x:.3f}, {y:.3f}]"
            )


def _check_unique(r: TableReader, key: str, names: list[str]) -> None:
    seen: set[str] = set()
    for i, n in enumerate(names):
        if n in seen:
            raise LabConfigError(f"{r.file}: {r.key(key)}[{i}].name: expected a unique name; got {n!r} twice")
        seen.add(n)


def _parse_room(r: TableReader) -> RoomConfig:
    xr = r.vec("x_range_m", 2)
    yr = r.vec("y_range_m", 2)
    for key, rng in (("x_range_m", xr), ("y_range_m", yr)):
        if not rng[0] < 0.0 < rng[1]:
            raise r.error(key, "[min, max] with min < 0 < max (the pad, world origin, is inside)", list(rng))
    room = RoomConfig(
        x_range_m=(xr[0], xr[1]), y_range_m=(yr[0], yr[1]), height_m=r.float("height_m", lo=1.5, hi=20.0),
        wall_texture=r.path("wall_texture"), floor_texture=r.path("floor_texture"),
        ceiling_texture=r.path("ceiling_texture"),
    )
    r.finish()
    return room


def _parse_bench(r: TableReader) -> BenchConfig:
    b = BenchConfig(
        name=r.str("name"), center_m=r.vec("center_m", 2), size_m=r.vec("size_m", 2, lo=0.01),  # type: ignore[arg-type]
        height_m=r.float("height_m", lo=0.0, hi=3.0, lo_open=True), yaw_deg=r.float("yaw_deg", 0.0),
    )
    r.finish()
    return b


def _parse_keyframes(r: TableReader) -> tuple[PoseKeyframe, ...]:
    frames = []
    for k in r.tables("path"):
        frames.append(PoseKeyframe(
            t_s=k.float("t_s", lo=0.0), center_m=k.vec("center_m", 3),  # type: ignore[arg-type]
            facing_deg=k.float("facing_deg", lo=-360.0, hi=360.0),
        ))
        k.finish()
    for i in range(1, len(frames)):
        if frames[i].t_s <= frames[i - 1].t_s:
            raise LabConfigError(
                f"{r.file}: {r.key('path')}[{i}].t_s: expected times increasing; got {frames[i].t_s} "
                f"after {frames[i - 1].t_s}"
            )
    return tuple(frames)


def _parse_instrument(r: TableReader) -> InstrumentConfig:
    screen = None
    if r.has("screen_px"):
        s = r.vec("screen_px", 4, lo=0.0)
        if not (s[0] < s[2] and s[1] < s[3]) or any(v != int(v) for v in s):
            raise r.error("screen_px", "integers [u0, v0, u1, v1] with u0 < u1 and v0 < v1", list(s))
        screen = (int(s[0]), int(s[1]), int(s[2]), int(s[3]))
    inst = InstrumentConfig(
        name=r.str("name"), kind=r.str("kind", choices=INSTRUMENT_KINDS), template=r.path("template"),
        width_m=r.float("width_m", lo=0.02, hi=3.0), height_m=r.float("height_m", lo=0.02, hi=3.0),
        center_m=r.vec("center_m", 3),  # type: ignore[arg-type]
        facing_deg=r.float("facing_deg", lo=-360.0, hi=360.0),
        tilt_deg=r.float("tilt_deg", 0.0, lo=-45.0, hi=45.0), screen_px=screen, path=_parse_keyframes(r),
    )
    r.finish()
    return inst


def _parse_pad(r: TableReader) -> PadConfig:
    pad = PadConfig(
        template=r.path("template"), size_m=r.float("size_m", lo=0.1, hi=3.0),
        center_m=r.vec("center_m", 3), yaw_deg=r.float("yaw_deg", 0.0),  # type: ignore[arg-type]
    )
    r.finish()
    return pad


def _parse_teacher(r: TableReader) -> TeacherConfig:
    face = r.vec("face_px", 2, lo=0.0) if r.has("face_px") else None
    t = TeacherConfig(
        image=r.path("image"), width_m=r.float("width_m", lo=0.1, hi=2.0),
        height_m=r.float("height_m", lo=0.1, hi=2.0), center_m=r.vec("center_m", 3),  # type: ignore[arg-type]
        facing_deg=r.float("facing_deg", lo=-360.0, hi=360.0),
        face_px=face, present=r.bool("present", True), path=_parse_keyframes(r),  # type: ignore[arg-type]
    )
    r.finish()
    if face is not None:
        w, h = _image_size(t.image)
        if not (face[0] < w and face[1] < h):
            raise r.error("face_px", f"a pixel inside the {w}x{h} teacher image", list(face))
    return t


def _parse_camera(r: TableReader, name: str) -> CameraConfig:
    width = r.int("width", lo=16, hi=4096)
    height = r.int("height", lo=16, hi=4096)
    cam = CameraConfig(
        name=name, width=width, height=height, rate_hz=r.float("rate_hz", lo=0.0, hi=240.0, lo_open=True),
        fx=r.float("fx", lo=1.0), fy=r.float("fy", lo=1.0),
        cx=r.float("cx", lo=0.0, hi=float(width)), cy=r.float("cy", lo=0.0, hi=float(height)),
        distortion=r.vec("distortion", 5, lo=-5.0, hi=5.0),  # type: ignore[arg-type]
        position_m=r.vec("position_m", 3, lo=-1.0, hi=1.0),  # type: ignore[arg-type]
        rpy_correction_deg=r.vec("rpy_correction_deg", 3, [0.0, 0.0, 0.0], lo=-15.0, hi=15.0),  # type: ignore[arg-type]
        render_distortion=r.bool("render_distortion", False),
    )
    r.finish()
    return cam


def _parse_home(r: TableReader, room: RoomConfig) -> HomeConfig:
    pos = r.vec("position_m", 2)
    if not (room.x_range_m[0] < pos[0] < room.x_range_m[1] and room.y_range_m[0] < pos[1] < room.y_range_m[1]):
        raise r.error("position_m", f"a point inside the room x {room.x_range_m}, y {room.y_range_m}", list(pos))
    home = HomeConfig(position_m=(pos[0], pos[1]), yaw_deg=r.float("yaw_deg", 0.0, lo=-360.0, hi=360.0))
    r.finish()
    return home


def _parse_mission(r: TableReader) -> MissionConfig:
    alt = dict(lo=0.3, hi=6.0)
    m = MissionConfig(
        takeoff_altitude_m=r.float("takeoff_altitude_m", **alt),
        inspect_altitude_m=r.float("inspect_altitude_m", **alt),
        return_altitude_m=r.float("return_altitude_m", **alt),
        pad_search_altitude_m=r.float("pad_search_altitude_m", **alt),
        instrument_standoff_m=r.float("instrument_standoff_m", lo=0.3, hi=5.0),
        teacher_standoff_m=r.float("teacher_standoff_m", lo=0.5, hi=5.0),
        inspect_s=r.float("inspect_s", lo=0.0, hi=3600.0, lo_open=True),
        teacher_call_s=r.float("teacher_call_s", lo=0.0, hi=3600.0, lo_open=True),
        scale_init_s=r.float("scale_init_s", lo=0.0, hi=120.0, lo_open=True),
        pad_hover_s=r.float("pad_hover_s", lo=0.0, hi=120.0),
        max_dead_reckoning_s=r.float("max_dead_reckoning_s", MissionConfig.max_dead_reckoning_s, lo=0.0, hi=600.0,
                                     lo_open=True),
    )
    r.finish()
    return m


def _parse_failsafe(r: TableReader) -> FailsafeConfig:
    ret = r.float("battery_return_fraction", lo=0.0, hi=1.0)
    land = r.float("battery_land_fraction", lo=0.0, hi=1.0)
    if land >= ret:
        raise r.error("battery_land_fraction", f"a fraction below battery_return_fraction ({ret})", land)
    f = FailsafeConfig(
        battery_return_fraction=ret, battery_land_fraction=land,
        navdata_timeout_s=r.float("navdata_timeout_s", lo=0.0, hi=10.0, lo_open=True),
        ground_link_timeout_s=r.float("ground_link_timeout_s", lo=0.0, hi=600.0, lo_open=True),
        localisation_lost_s=r.float("localisation_lost_s", lo=0.0, hi=60.0, lo_open=True),
    )
    r.finish()
    return f


def _parse_mavlink(r: TableReader) -> MavlinkConfig:
    endpoint = r.str("endpoint")
    if not endpoint.startswith(("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")):
        raise r.error("endpoint", "a pymavlink connection string such as 'udpout:127.0.0.1:14550'", endpoint)
    m = MavlinkConfig(
        endpoint=endpoint, system_id=r.int("system_id", 1, lo=1, hi=255),
        component_id=r.int("component_id", 1, lo=0, hi=255),
        stream_rate_hz=r.float("stream_rate_hz", 10.0, lo=0.0, hi=100.0, lo_open=True),
    )
    r.finish()
    return m


def _parse_firmware(r: TableReader) -> FirmwareLimits:
    d = FirmwareLimits()
    f = FirmwareLimits(
        euler_angle_max=r.float("euler_angle_max_rad", d.euler_angle_max, lo=0.0, hi=0.52, lo_open=True),
        control_vz_max=r.float("control_vz_max_mm_s", d.control_vz_max * 1000.0, lo=200.0, hi=2000.0) / 1000.0,
        control_yaw=r.float("control_yaw_rad_s", d.control_yaw, lo=0.7, hi=6.11),
    )
    r.finish()
    return f
