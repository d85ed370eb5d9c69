"""The simulated room as textured planes: walls, floor, ceiling, benches, instruments, pad, teacher.

Built once from a `labdrone.lab.LabConfig`. Each plane is a rectangle with a texture image whose
pixel (u, v) (pixel centres at integers, OpenCV convention) maps to the world point

    p_world = origin + u * du + v * dv        (origin = centre of texture pixel (0, 0))

with ``du``/``dv`` the world step (m) of one texture pixel along u/v. Instruments can move on a
schedule, so a plane's geometry is asked for at a time ``t`` (s).

Plane names: the instrument names, ``"pad"``, ``"teacher"``, ``"floor"``, ``"ceiling"``,
``"wall_front"`` (x = x_max, seen when flying along +x from home), ``"wall_left"`` (y = y_max),
``"wall_back"`` (x = x_min), ``"wall_right"`` (y = y_min), and for each bench
``"<bench>_top"``, ``"<bench>_side_px"``/``_nx``/``_py``/``_ny`` (its faces along its own axes),
and ``"marker_<board>"`` for each marker board of the lab (``[[markers]]``: the printed sheet of
`labdrone.lab.markers.MarkerBoardConfig.image`, its markers exactly where the lab description puts
them).

The oscilloscope's screen shows a live trace (`draw_trace`), redrawn for the time asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import make_transform
from labdrone.lab import LabConfig, plane_axes_to_world

__all__ = ["Plane", "EdgeSupport", "Scene", "draw_trace", "MARKER_PLANE_PREFIX"]

MARKER_PLANE_PREFIX = "marker_"

Image = NDArray[np.uint8]


@dataclass(frozen=True)
class EdgeSupport:
    """A bench top's edge under the hull's rim while the body's centre is beside the bench.

    Attributes
    ----------
    bench : str
        Name of the bench.
    height_m : float
        Height of its top (m, world z).
    outward : tuple of float
        Unit horizontal vector (world x, y) from the top's nearest edge point to the body's
        centre: the way the body tips and slides off.
    centre_distance_m : float
        Horizontal distance (m) from the body's centre to that edge point (0 < d < radius).
    """

    bench: str
    height_m: float
    outward: tuple[float, float]
    centre_distance_m: float


@dataclass(frozen=True, eq=False)
class Plane:
    """A textured rectangle of the scene.

    Attributes
    ----------
    name : str
        Plane name (see the module docstring).
    texture : ndarray (H, W) uint8
        Its image at rest (the oscilloscope's live trace is drawn on a copy by `texture_at`).
    width_m, height_m : float
        Size of the rectangle (m) along the texture's u and v axes.
    pose : callable
        ``pose(t) -> plane_to_world`` (4, 4): origin at the centre, x along u, y along v,
        z into the surface (away from the side it is seen from).
    room : bool
        Part of the room shell (walls, floor, ceiling): drawn first, never occludes the others.
    screen_px : tuple or None
        (u0, v0, u1, v1) where a live oscilloscope trace is drawn.
    moving : bool
        Whether ``pose`` depends on ``t`` (renderers cache the geometry of the others).
    """

    name: str
    texture: Image
    width_m: float
    height_m: float
    pose: Callable[[float], NDArray[np.float64]]
    room: bool = False
    screen_px: tuple[int, int, int, int] | None = None
    moving: bool = False

    def texture_at(self, t: float) -> Image:
        """The texture at time ``t`` (s), with the live trace if this plane has a screen."""
        if self.screen_px is None:
            return self.texture
        return draw_trace(self.texture, self.screen_px, t=t)

    def pixel_to_world(self, t: float = 0.0) -> NDArray[np.float64]:
        """(4, 3) matrix taking homogeneous texture pixels (u, v, 1) to homogeneous world points."""
        plane_to_world = self.pose(t)
        h, w = self.texture.shape[:2]
        su, sv = self.width_m / w, self.height_m / h  # m per texture pixel
        # texture pixel centre (u, v) -> plane point ((u + 0.5) su - W/2, (v + 0.5) sv - H/2, 0)
        pixel_to_plane = np.array([
            [su, 0.0, 0.5 * su - 0.5 * self.width_m],
            [0.0, sv, 0.5 * sv - 0.5 * self.height_m],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
        ])
        return plane_to_world @ pixel_to_plane

    def corners_world(self, t: float = 0.0) -> NDArray[np.float64]:
        """The rectangle's corners (4, 3) in the world (m): texture (0,0), (W,0), (W,H), (0,H)."""
        plane_to_world = self.pose(t)
        hw, hh = self.width_m / 2.0, self.height_m / 2.0
        local = np.array([[-hw, -hh, 0.0], [hw, -hh, 0.0], [hw, hh, 0.0], [-hw, hh, 0.0]])
        return local @ plane_to_world[:3, :3].T + plane_to_world[:3, 3]


def draw_trace(panel: Image, screen_px: tuple[int, int, int, int], *, t: float, periods: float = 2.0,
               phase_rate: float = 0.7) -> Image:
    """Draw the oscilloscope's live trace on a copy of ``panel``: ``periods`` periods of a sine
    across the screen whose phase advances with time ``t`` (s) at ``phase_rate`` (rad/s), on the
    graticule."""
    out = panel.copy()
    u0, v0, u1, v1 = screen_px
    w, h = u1 - u0, v1 - v0
    screen = out[v0:v1, u0:u1]
    screen[:] = 25
    for k in range(1, 10):
        screen[:, k * w // 10] = 60
    for k in range(1, 8):
        screen[k * h // 8, :] = 60
    xs = np.arange(w)
    ys = h / 2 - 0.33 * h * np.sin(2 * np.pi * periods * xs / w + phase_rate * t)
    pts = np.stack([xs, ys], axis=1).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(screen, [pts], False, 235, 2)
    return out


def _load_gray(path) -> Image:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"Scene: cannot read image {path}; expected a PNG/JPEG file")
    return img


def _static(plane_to_world: NDArray[np.float64]) -> Callable[[float], NDArray[np.float64]]:
    return lambda t: plane_to_world


def _bench_texture(rng: np.random.Generator, w: int, h: int, base: float) -> Image:
    """A near-plain laminate panel with a dark edge band: deliberately poor in texture."""
    img = base + cv2.GaussianBlur(rng.standard_normal((h, w)), (0, 0), 6.0) * 12.0
    img[:4, :] = img[-4:, :] = base - 60.0
    img[:, :4] = img[:, -4:] = base - 60.0
    return np.clip(img, 1, 255).astype(np.uint8)


class Scene:
    """All planes of a lab, plus the floor-texture contrast map the optical-flow model reads."""

    def __init__(self, lab: LabConfig) -> None:
        self.lab = lab
        planes: list[Plane] = []
        room = lab.room
        x0, x1 = room.x_range_m
        y0, y1 = room.y_range_m
        hgt = room.height_m

        # walls: one strip unrolled counter-clockwise seen from inside, from the front-left corner
        strip = _load_gray(room.wall_texture)
        px_per_m = strip.shape[0] / hgt
        walls = [
            ("wall_front", (x1, (y0 + y1) / 2), 180.0, y1 - y0),
            ("wall_right", ((x0 + x1) / 2, y0), 90.0, x1 - x0),
            ("wall_back", (x0, (y0 + y1) / 2), 0.0, y1 - y0),
            ("wall_left", ((x0 + x1) / 2, y1), -90.0, x1 - x0),
        ]
        start = 0
        for name, (cx, cy), facing, length in walls:
            n = max(8, int(round(length * px_per_m)))
            cols = np.arange(start, start + n) % strip.shape[1]
            start += n
            pose = plane_axes_to_world(np.array([cx, cy, hgt / 2]), math.radians(facing))
            planes.append(Plane(name, np.ascontiguousarray(strip[:, cols]), length, hgt, _static(pose), room=True))

        floor_pose = make_transform(np.diag([1.0, -1.0, -1.0]), np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0]))
        floor = _load_gray(room.floor_texture)
        planes.append(Plane("floor", floor, x1 - x0, y1 - y0, _static(floor_pose), room=True))
        ceil_pose = make_transform(np.eye(3), np.array([(x0 + x1) / 2, (y0 + y1) / 2, hgt]))
        planes.append(Plane("ceiling", _load_gray(room.ceiling_texture), x1 - x0, y1 - y0, _static(ceil_pose),
                            room=True))

        rng = np.random.default_rng(12345)  # bench laminate; fixed, not part of the flight's randomness
        for b in lab.benches:
            planes.extend(self._bench_planes(b, rng))

        pad = lab.pad
        planes.append(Plane("pad", _load_gray(pad.template), pad.size_m, pad.size_m, _static(pad.plane_to_world())))
        teacher = lab.teacher
        if teacher.present:  # the portrait, moving and turning along its path
            planes.append(Plane("teacher", _load_gray(teacher.image), teacher.width_m, teacher.height_m,
                                teacher.plane_to_world, moving=bool(teacher.path)))
        for inst in lab.instruments:
            planes.append(Plane(inst.name, _load_gray(inst.template), inst.width_m, inst.height_m,
                                inst.plane_to_world, screen_px=inst.screen_px if inst.kind == "oscilloscope" else None,
                                moving=bool(inst.path)))
        for board in lab.markers:
            # the printed sheet (grid and white margin), centred on the grid: labdrone.lab.markers
            texel = board.texel_m()
            sheet = board.image(texel_m=texel)
            planes.append(Plane(f"{MARKER_PLANE_PREFIX}{board.name}", sheet, sheet.shape[1] * texel,
                                sheet.shape[0] * texel, _static(board.board_to_world())))
        self.planes: tuple[Plane, ...] = tuple(planes)
        self._by_name = {p.name: p for p in planes}
        self._floor_contrast, self._contrast_cell_m = self._contrast_map(floor, x1 - x0, y1 - y0)
        self._top_contrast = {b.name: float(self._by_name[f"{b.name}_top"].texture[8:-8, 8:-8].std())
                              for b in lab.benches}
        self._pad_contrast = float(self._by_name["pad"].texture.std())
        # benches as (centre x, y, cos yaw, sin yaw, half length, half width, height): hot path
        self._boxes = tuple((b.center_m[0], b.center_m[1], math.cos(math.radians(b.yaw_deg)),
                             math.sin(math.radians(b.yaw_deg)), b.size_m[0] / 2, b.size_m[1] / 2, b.height_m)
                            for b in lab.benches)

    @staticmethod
    def _bench_planes(b, rng: np.random.Generator) -> list[Plane]:
        yaw = math.radians(b.yaw_deg)
        c = np.array([b.center_m[0], b.center_m[1]])
        ex = np.array([math.cos(yaw), math.sin(yaw)])  # bench's own x axis
        ey = np.array([-math.sin(yaw), math.cos(yaw)])
        lx, ly, h = b.size_m[0], b.size_m[1], b.height_m
        out = []
        top_rot = np.column_stack([[ex[0], ex[1], 0.0], [-ey[0], -ey[1], 0.0], [0.0, 0.0, -1.0]])
        tw, th = max(8, int(lx * 100)), max(8, int(ly * 100))
        out.append(Plane(f"{b.name}_top", _bench_texture(rng, tw, th, 185.0), lx, ly,
                         _static(make_transform(top_rot, np.array([c[0], c[1], h])))))
        for suffix, normal2, along in (("px", ex, ly), ("nx", -ex, ly), ("py", ey, lx), ("ny", -ey, lx)):
            half = (lx if suffix.endswith("x") else ly) / 2.0
            centre = np.array([*(c + normal2 * half), h / 2.0])
            pose = plane_axes_to_world(centre, math.atan2(normal2[1], normal2[0]))
            tex = _bench_texture(rng, max(8, int(along * 100)), max(8, int(h * 100)), 120.0)
            out.append(Plane(f"{b.name}_side_{suffix}", tex, along, h, _static(pose)))
        return out

    @staticmethod
    def _contrast_map(floor: Image, width_m: float, height_m: float) -> tuple[NDArray[np.float64], float]:
        """Grey-level std of the floor texture in cells of about 0.1 m (rows: -y, cols: +x)."""
        h, w = floor.shape
        cell_px = max(2, int(round(0.1 * w / width_m)))
        f = floor.astype(np.float64)
        mean = cv2.blur(f, (cell_px, cell_px))
        sq = cv2.blur(f * f, (cell_px, cell_px))
        std = np.sqrt(np.maximum(sq - mean * mean, 0.0))
        return std, width_m / w

    # ----------------------------------------------------------------------------------------

    def plane(self, name: str) -> Plane:
        """The plane called ``name``."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"Scene.plane: no plane {name!r}; planes are {', '.join(self._by_name)}") from None

    @property
    def plane_names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def ground_height(self, x: float, y: float) -> float:
        """Height (m) of the surface below (x, y): a bench top or the floor (0)."""
        h = 0.0
        for cx, cy, c, s, hx, hy, top in self._boxes:
            dx, dy = x - cx, y - cy
            if abs(c * dx + s * dy) <= hx and abs(-s * dx + c * dy) <= hy and top > h:
                h = top
        return h

    def edge_support(self, x: float, y: float, radius: float) -> EdgeSupport | None:
        """The highest bench top whose edge lies under a hull of ``radius`` (m) centred at (x, y)
        while the centre itself is beside it, above the surface below the centre; None if none.

        The rim resting on such an edge holds the body up, but the centre of mass is outside the
        support: the body tips off it (`labdrone.drone.sim.dynamics.Plant.step`)."""
        below = self.ground_height(x, y)
        best: EdgeSupport | None = None
        for b, (cx, cy, c, s, hx, hy, top) in zip(self.lab.benches, self._boxes):
            if top <= below or (best is not None and top <= best.height_m):
                continue
            dx, dy = x - cx, y - cy
            lx, ly = c * dx + s * dy, -s * dx + c * dy  # centre in the bench's own axes
            qx, qy = lx - min(max(lx, -hx), hx), ly - min(max(ly, -hy), hy)  # from the nearest top point
            d = math.hypot(qx, qy)
            if 0.0 < d < radius:
                best = EdgeSupport(b.name, top, ((c * qx - s * qy) / d, (s * qx + c * qy) / d), d)
        return best

    def ground_contrast(self, x: float, y: float) -> float:
        """Texture contrast (grey-level std over ~0.1 m) of what lies below (x, y): the floor,
        the pad (textured) or a bench top (plain laminate)."""
        top, h = None, 0.0
        for b, (cx, cy, c, s, hx, hy, height) in zip(self.lab.benches, self._boxes):
            dx, dy = x - cx, y - cy
            if abs(c * dx + s * dy) <= hx and abs(-s * dx + c * dy) <= hy and height > h:
                top, h = b, height
        if top is not None:
            return self._top_contrast[top.name]
        pad = self.lab.pad
        c, s = math.cos(math.radians(pad.yaw_deg)), math.sin(math.radians(pad.yaw_deg))
        dx, dy = x - pad.center_m[0], y - pad.center_m[1]
        if abs(c * dx + s * dy) < pad.size_m / 2 and abs(-s * dx + c * dy) < pad.size_m / 2:
            return self._pad_contrast
        x0 = self.lab.room.x_range_m[0]
        y1 = self.lab.room.y_range_m[1]
        col = int((x - x0) / self._contrast_cell_m)
        row = int((y1 - y) / self._contrast_cell_m)
        h, w = self._floor_contrast.shape
        return float(self._floor_contrast[min(max(row, 0), h - 1), min(max(col, 0), w - 1)])

    def inside_obstacle(self, p_world: NDArray[np.float64], radius: float) -> str | None:
        """Name of what a sphere of ``radius`` (m) at ``p_world`` touches: a wall, the ceiling or a
        bench; None if it is free. (The floor is handled by the dynamics: it is where one lands.)"""
        x, y, z = (float(v) for v in p_world)
        x0, x1 = self.lab.room.x_range_m
        y0, y1 = self.lab.room.y_range_m
        if x - radius < x0:
            return "wall_back"
        if x + radius > x1:
            return "wall_front"
        if y - radius < y0:
            return "wall_right"
        if y + radius > y1:
            return "wall_left"
        if z + 0.05 > self.lab.room.height_m:
            return "ceiling"
        for b, (cx, cy, c, s, hx, hy, top) in zip(self.lab.benches, self._boxes):
            # below the top, the hull's rim reaching the box (a body resting on the top is landed)
            if z < top - 0.01:
                dx, dy = x - cx, y - cy
                qx = max(abs(c * dx + s * dy) - hx, 0.0)
                qy = max(abs(-s * dx + c * dy) - hy, 0.0)
                if qx * qx + qy * qy < radius * radius:
                    return b.name
        return None
