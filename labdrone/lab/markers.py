"""Marker boards fixed in the lab (``[[markers]]``): their layout, their surveyed pose, their image.

A board is an OpenCV ArUco *grid board* (``cv2.aruco.GridBoard``: ``squares`` = markers along its
width x height, each ``marker_m`` square, ``separation_m`` apart, ids ``first_id ..`` row by row
from the top-left marker), printed on a sheet with a white margin and fixed flat on a wall, the
ceiling or the floor. Its pose in the lab is surveyed once (``labdrone markers survey``) and
written here; `labdrone.perception.markers` localises the drone from the boards it sees.

Board frame (the OpenCV object-plane convention of the instruments' planes, `plane_axes_to_world`):
origin at the centre of the marker grid, x to the right and y down as the printed sheet is read,
z into the surface (away from a viewer who can read it). OpenCV's own GridBoard frame has its
origin at the top-left corner of the top-left marker with the same axes
(``GridBoard.getObjPoints``); `MarkerBoardConfig.corners_board` is that frame shifted to the centre
(checked against ``getObjPoints`` by the tests).

Pose keys (degrees, metres, world frame of DESIGN.md):

- ``mount = "wall"`` (default): ``center_m`` and ``facing_deg`` as for the instruments, the yaw of
  the sheet's outward normal (0 = it faces +x); the sheet is upright (its top edge up).
- ``mount = "ceiling"`` / ``"floor"``: the sheet faces down / up; ``facing_deg`` is the yaw of its
  top edge's direction (as the pad's ``yaw_deg``: 0 = the sheet's top points along +x).

Ids must be unique across all boards, whatever their dictionary: OpenCV's predefined dictionaries
of one family nest (the 50 markers of ``DICT_4X4_50`` are the first 50 of ``DICT_4X4_100``), so two
boards of one family with overlapping ids would be one marker with two poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.config_reader import LabConfigError, TableReader
from labdrone.geometry import make_transform

if TYPE_CHECKING:
    from labdrone.lab import RoomConfig

__all__ = [
    "MARKER_DICTIONARIES",
    "MARKER_MOUNTS",
    "PRINT_BLACK",
    "PRINT_WHITE",
    "MarkerBoardConfig",
    "parse_markers",
    "aruco_dictionary",
]

MARKER_DICTIONARIES: dict[str, int] = {
    name: getattr(cv2.aruco, name)
    for name in (
        "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
        "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
        "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
        "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000",
        "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10",
        "DICT_APRILTAG_36h11",
    )
}
"""OpenCV's predefined dictionaries by the name the lab file uses (``cv2.aruco.DICT_*``)."""

MARKER_MOUNTS = ("wall", "ceiling", "floor")
PRINT_BLACK = 20
PRINT_WHITE = 235
"""Grey levels of a printed sheet under the lab's light (the pad's print uses the same): ink is
not black, paper not white, and grey level 0 stays "nothing rendered" in the simulator."""


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined OpenCV dictionary called ``name`` (a key of `MARKER_DICTIONARIES`)."""
    try:
        return cv2.aruco.getPredefinedDictionary(MARKER_DICTIONARIES[name])
    except KeyError:
        raise ValueError(f"aruco_dictionary: unknown dictionary {name!r}; expected one of "
                         f"{', '.join(MARKER_DICTIONARIES)}") from None


def _marker_bits(name: str) -> int:
    return int(aruco_dictionary(name).markerSize)


def _dictionary_size(name: str) -> int:
    return int(aruco_dictionary(name).bytesList.shape[0])


@dataclass(frozen=True)
class MarkerBoardConfig:
    """One ArUco grid board of the lab (module docstring: frames, mounts).

    Attributes
    ----------
    name : str
        Unique name of the board.
    dictionary : str
        OpenCV predefined dictionary (`MARKER_DICTIONARIES`), e.g. ``"DICT_4X4_100"``.
    squares : (int, int)
        Markers along the board's width (x) and height (y).
    marker_m : float
        Side of one marker, black border included (m).
    separation_m : float
        Gap between neighbouring markers (m).
    first_id : int
        Id of the top-left marker; the others follow row by row.
    center_m : (float, float, float)
        Centre of the marker grid in the world (m).
    facing_deg : float
        Wall: yaw of the outward normal; ceiling/floor: yaw of the sheet's top edge (deg).
    mount : str
        ``"wall"``, ``"ceiling"`` or ``"floor"``.
    """

    name: str
    dictionary: str
    squares: tuple[int, int]
    marker_m: float
    separation_m: float
    first_id: int
    center_m: tuple[float, float, float]
    facing_deg: float
    mount: str = "wall"

    # ------------------------------------------------------------------ layout
    @property
    def ids(self) -> tuple[int, ...]:
        """Marker ids, row by row from the top-left marker."""
        return tuple(range(self.first_id, self.first_id + self.squares[0] * self.squares[1]))

    @property
    def width_m(self) -> float:
        """Width of the marker grid (m), margin excluded."""
        nx = self.squares[0]
        return nx * self.marker_m + (nx - 1) * self.separation_m

    @property
    def height_m(self) -> float:
        """Height of the marker grid (m), margin excluded."""
        ny = self.squares[1]
        return ny * self.marker_m + (ny - 1) * self.separation_m

    @property
    def margin_m(self) -> float:
        """White margin printed around the grid (m): one separation, at least one bit cell (the
        quiet zone a marker's black border needs to be found)."""
        return max(self.separation_m, self.marker_m / (_marker_bits(self.dictionary) + 2))

    def aruco_board(self) -> cv2.aruco.GridBoard:
        """The OpenCV board (its own frame: origin at the top-left marker's top-left corner)."""
        return cv2.aruco.GridBoard(self.squares, self.marker_m, self.separation_m,
                                   aruco_dictionary(self.dictionary), np.array(self.ids, dtype=np.int32))

    def corners_board(self) -> NDArray[np.float64]:
        """(n_markers, 4, 3) marker corners in the board frame (m), each marker's corners in
        ArUco order (top-left, top-right, bottom-right, bottom-left as the sheet is read), markers
        in `ids` order."""
        nx, ny = self.squares
        step = self.marker_m + self.separation_m
        col, row = np.meshgrid(np.arange(nx), np.arange(ny))
        x0 = col.ravel() * step - self.width_m / 2.0
        y0 = row.ravel() * step - self.height_m / 2.0
        s = self.marker_m
        offsets = np.array([[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]])
        xy = np.stack([x0, y0], axis=1)[:, None, :] + offsets[None, :, :]
        return np.concatenate([xy, np.zeros((nx * ny, 4, 1))], axis=2)

    def board_to_world(self) -> NDArray[np.float64]:
        """``board_to_world`` (4, 4) (module docstring)."""
        c = np.array(self.center_m, dtype=float)
        yaw = math.radians(self.facing_deg)
        if self.mount == "wall":
            from labdrone.lab import plane_axes_to_world  # here: labdrone.lab imports this module

            return plane_axes_to_world(c, yaw)  # upright, as an instrument panel
        up_dir = np.array([math.cos(yaw), math.sin(yaw), 0.0])  # the sheet's top edge
        into = np.array([0.0, 0.0, 1.0 if self.mount == "ceiling" else -1.0])
        y_axis = -up_dir
        rot = np.column_stack([np.cross(y_axis, into), y_axis, into])
        return make_transform(rot, c)

    def corners_world(self) -> NDArray[np.float64]:
        """(n_markers, 4, 3) marker corners in the world (m), as `corners_board`."""
        b2w = self.board_to_world()
        return self.corners_board() @ b2w[:3, :3].T + b2w[:3, 3]

    # ------------------------------------------------------------------ the printed sheet
    def texel_m(self, max_texel_m: float = 0.0025) -> float:
        """Pixel size (m) of `image`: the largest at most ``max_texel_m`` that divides both the
        marker side and the separation, so every marker edge lies on a pixel edge (the simulator's
        boards are then exactly where this description says). When the two lengths have no such
        common divisor, the marker side's divisor is used and the separation rounded to whole
        pixels (at most half a pixel off)."""
        n0 = max(1, math.ceil(self.marker_m / max_texel_m - 1e-9))
        for n in range(n0, 8 * n0 + 1):
            p = self.marker_m / n
            k = self.separation_m / p
            if abs(k - round(k)) < 1e-6:
                return p
        return self.marker_m / n0

    def image(self, *, texel_m: float | None = None) -> NDArray[np.uint8]:
        """The sheet (H, W) uint8 at ``texel_m`` m per pixel (default `texel_m`): the grid drawn by
        ``GridBoard.generateImage`` with the white `margin_m` around it, ink `PRINT_BLACK`, paper
        `PRINT_WHITE`. Pixel (u, v) (centres at integers) is at board point
        ``((u + 0.5) p - W/2 - margin, (v + 0.5) p - H/2 - margin)``, W, H the grid's size."""
        p = self.texel_m() if texel_m is None else float(texel_m)
        if not p > 0.0:
            raise ValueError(f"MarkerBoardConfig.image({self.name}): texel_m must be > 0; got {texel_m!r}")
        m_px = int(round(self.marker_m / p))
        s_px = int(round(self.separation_m / p))
        nx, ny = self.squares
        grid = (nx * m_px + (nx - 1) * s_px, ny * m_px + (ny - 1) * s_px)
        margin = int(round(self.margin_m / p))
        board = cv2.aruco.GridBoard(self.squares, float(m_px), float(s_px), aruco_dictionary(self.dictionary),
                                    np.array(self.ids, dtype=np.int32))
        img = board.generateImage((grid[0] + 2 * margin, grid[1] + 2 * margin), marginSize=margin, borderBits=1)
        return np.where(img < 128, PRINT_BLACK, PRINT_WHITE).astype(np.uint8)

    def sheet_size_m(self, *, texel_m: float | None = None) -> tuple[float, float]:
        """(width, height) of `image` in metres (grid and margin, whole pixels)."""
        p = self.texel_m() if texel_m is None else float(texel_m)
        h, w = self.image(texel_m=p).shape
        return w * p, h * p


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------


def _parse_board(r: TableReader) -> MarkerBoardConfig:
    dictionary = r.str("dictionary", choices=tuple(MARKER_DICTIONARIES))
    sq = r.vec("squares", 2, lo=1.0, hi=64.0)
    if any(v != int(v) for v in sq):
        raise r.error("squares", "two integers [markers across, markers down], each in [1, 64]", list(sq))
    squares = (int(sq[0]), int(sq[1]))
    if squares[0] * squares[1] < 1:
        raise r.error("squares", "at least one marker", list(sq))
    marker_m = r.float("marker_m", lo=0.01, hi=2.0)
    separation_m = r.float("separation_m", lo=0.0, hi=2.0)
    first_id = r.int("first_id", lo=0)
    n_ids = _dictionary_size(dictionary)
    last = first_id + squares[0] * squares[1] - 1
    if last >= n_ids:
        raise r.error("first_id", f"ids first_id .. first_id + {squares[0] * squares[1] - 1} within "
                                  f"{dictionary}'s 0 .. {n_ids - 1}", first_id)
    mount = r.str("mount", "wall", choices=MARKER_MOUNTS)
    board = MarkerBoardConfig(
        name=r.str("name"), dictionary=dictionary, squares=squares, marker_m=marker_m,
        separation_m=separation_m, first_id=first_id,
        center_m=r.vec("center_m", 3),  # type: ignore[arg-type]
        facing_deg=r.float("facing_deg", lo=-360.0, hi=360.0), mount=mount,
    )
    r.finish()
    return board


def _check_in_room(r: TableReader, board: MarkerBoardConfig, room: RoomConfig) -> None:
    """Every marker corner inside the room's box or on its surfaces (1 mm of slack)."""
    (x0, x1), (y0, y1) = room.x_range_m, room.y_range_m
    eps = 1e-3
    corners = board.corners_world().reshape(-1, 3)
    lo = np.array([x0, y0, 0.0]) - eps
    hi = np.array([x1, y1, room.height_m]) + eps
    bad = np.nonzero(~np.all((corners >= lo) & (corners <= hi), axis=1))[0]
    if bad.size:
        p = corners[bad[0]]
        raise r.error("center_m", f"a board inside the room (x in [{x0}, {x1}], y in [{y0}, {y1}], z in "
                                  f"[0, {room.height_m}]); a marker corner would be at "
                                  f"[{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]", list(board.center_m))


def parse_markers(tables: list[TableReader], *, room: RoomConfig | None = None) -> tuple[MarkerBoardConfig, ...]:
    """The ``[[markers]]`` array of the lab description, validated.

    Parameters
    ----------
    tables : list of TableReader
        ``TableReader.tables("markers")`` of the lab's top table (each knows its dotted path,
        ``markers[2]``).
    room : RoomConfig, optional
        When given, every board must lie inside the room (or on its walls, floor, ceiling).

    Raises
    ------
    LabConfigError
        A key missing, unknown or out of range; a name used twice; ids overlapping between boards
        (module docstring); the message names the file, the dotted key, what was expected and
        what came.
    """
    boards: list[MarkerBoardConfig] = []
    owner: dict[int, tuple[int, str]] = {}
    for i, r in enumerate(tables):
        board = _parse_board(r)
        for j, other in enumerate(boards):
            if other.name == board.name:
                raise LabConfigError(f"{r.file}: {r.key('name')}: expected a unique board name; got "
                                     f"{board.name!r}, also markers[{j}]'s")
        for marker_id in board.ids:
            if marker_id in owner:
                j, name = owner[marker_id]
                raise LabConfigError(
                    f"{r.file}: {r.key('first_id')}: expected ids not used by another board (ids "
                    f"{board.ids[0]} .. {board.ids[-1]}); got id {marker_id}, already on markers[{j}] "
                    f"({name!r}); dictionaries of one family share their first ids, so ids are unique "
                    f"across all boards")
            owner[marker_id] = (i, board.name)
        if room is not None:
            _check_in_room(r, board, room)
        boards.append(board)
    return tuple(boards)
