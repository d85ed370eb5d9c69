"""``labdrone markers make|survey``: print the lab's marker boards, measure their poses in the lab.

``make`` writes one board (a ``[[markers]]`` entry of the lab description, or a layout given on the
command line) as a PNG at a printing resolution, with its DPI in the file (so a PDF tool or printer
places it at its physical size) and a caption under the sheet: dictionary, id range, marker size
and gap, the grid's size, "print at 100 %". Check the print with a ruler: the marker side must
measure what the caption says.

``survey`` measures where a board hangs, from photographs of it taken with the lab's calibrated
camera (the drone's front camera by default). Each photo must show the board and either other
boards whose poses the lab description already holds (the reference: the camera's world pose
comes from them, by the localiser's joint PnP) or be taken from a known drone pose
(``--drone-pose``: the camera through the lab's extrinsics). The board's own markers then give
its pose relative to the camera (``cv2.solvePnP``, IPPE for the planar board), hence in the world;
the photos' poses are averaged (rotations by their chordal mean) and their spread printed with the
``[[markers]]`` keys to write (``center_m``, ``facing_deg``) and how far the sheet is from the
mount the lab description assumes (upright on a wall, level on the ceiling or floor).

Exit status: 0 on success, 2 on bad input (unknown board, unreadable image, a photo in which the
board or the reference cannot be seen), with a message on stderr. Also runnable as
``python -m labdrone.perception.markers_command``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import concat, euler_to_matrix, make_transform
from labdrone.lab import LabConfigError, default_lab_path, load_lab
from labdrone.lab.markers import MARKER_DICTIONARIES, PRINT_WHITE, MarkerBoardConfig
from labdrone.perception.camera import CameraModel
from labdrone.perception.markers import MarkerLocaliser, MarkerParams

__all__ = ["add_arguments", "run", "main", "board_sheet", "survey_board", "SurveyResult"]

_M_PER_INCH = 0.0254


class UsageError(ValueError):
    """Bad command-line input (exit status 2)."""


# --------------------------------------------------------------------------------------------
# make
# --------------------------------------------------------------------------------------------


def board_sheet(board: MarkerBoardConfig, *, dpi: float) -> NDArray[np.uint8]:
    """The printable sheet (H, W) uint8 of ``board`` at ``dpi``: the board (grid and white margin,
    `MarkerBoardConfig.image` at 0.0254 / dpi m per pixel) and a caption strip under it."""
    if not (math.isfinite(dpi) and 50.0 <= dpi <= 2400.0):
        raise UsageError(f"--dpi must be a resolution in [50, 2400] dots per inch; got {dpi!r}")
    texel = _M_PER_INCH / dpi
    sheet = board.image(texel_m=texel)
    ids = board.ids
    lines = [
        f"{board.name}: {board.dictionary}, ids {ids[0]}-{ids[-1]} ({board.squares[0]} x {board.squares[1]}, "
        f"row by row from the top left)",
        f"markers {1000 * board.marker_m:.1f} mm, gap {1000 * board.separation_m:.1f} mm, grid "
        f"{1000 * board.width_m:.1f} x {1000 * board.height_m:.1f} mm; print at 100 % ({dpi:g} dpi)",
    ]
    w = sheet.shape[1]
    scale = max(0.3, min(3.0, w / 2400.0))  # text legible on the sheet, about 1/60 of its width
    thickness = max(1, int(round(2 * scale)))
    (_, th), _ = cv2.getTextSize("Mg", cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    strip = np.full((int((th + 12 * scale) * (len(lines) + 1)), w), PRINT_WHITE, np.uint8)
    for k, text in enumerate(lines):
        y = int((k + 1) * (th + 12 * scale))
        cv2.putText(strip, text, (int(10 * scale), y), cv2.FONT_HERSHEY_SIMPLEX, scale, 40, thickness, cv2.LINE_AA)
    return np.vstack([sheet, strip])


def _save_png(image: NDArray[np.uint8], path: Path, dpi: float) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path, format="PNG", dpi=(dpi, dpi))


def _parse_pair(text: str, name: str) -> tuple[int, int]:
    parts = text.lower().replace("*", "x").split("x")
    try:
        a, b = (int(p) for p in parts)
    except ValueError:
        raise UsageError(f"{name} must be COLSxROWS, e.g. 3x2; got {text!r}") from None
    if a < 1 or b < 1:
        raise UsageError(f"{name} must be two positive counts; got {text!r}")
    return a, b


def _board_from_args(args: argparse.Namespace) -> MarkerBoardConfig:
    if args.board is not None:
        lab = _load(args.lab)
        for b in lab.markers:
            if b.name == args.board:
                return b
        names = ", ".join(b.name for b in lab.markers) or "none"
        raise UsageError(f"the lab {lab.source} has no board {args.board!r}; its boards: {names}")
    missing = [o for o, v in (("--dictionary", args.dictionary), ("--squares", args.squares),
                              ("--marker-mm", args.marker_mm), ("--separation-mm", args.separation_mm)) if v is None]
    if missing:
        raise UsageError(f"give --board NAME (a board of the lab), or the layout: missing {', '.join(missing)}")
    if args.dictionary not in MARKER_DICTIONARIES:
        raise UsageError(f"--dictionary must be one of {', '.join(MARKER_DICTIONARIES)}; got {args.dictionary!r}")
    if not (args.marker_mm > 0 and args.separation_mm >= 0):
        raise UsageError(f"--marker-mm must be > 0 and --separation-mm >= 0; got {args.marker_mm}, {args.separation_mm}")
    return MarkerBoardConfig(name=args.name, dictionary=args.dictionary, squares=_parse_pair(args.squares, "--squares"),
                             marker_m=args.marker_mm / 1000.0, separation_m=args.separation_mm / 1000.0,
                             first_id=args.first_id, center_m=(0.0, 0.0, 0.0), facing_deg=0.0)


def _make(args: argparse.Namespace) -> int:
    board = _board_from_args(args)
    n = board.squares[0] * board.squares[1]
    size = int(cv2.aruco.getPredefinedDictionary(MARKER_DICTIONARIES[board.dictionary]).bytesList.shape[0])
    if board.first_id < 0 or board.first_id + n > size:
        raise UsageError(f"ids {board.first_id}..{board.first_id + n - 1} are not all in {board.dictionary} (0..{size - 1})")
    image = board_sheet(board, dpi=args.dpi)
    try:
        _save_png(image, args.output, args.dpi)
    except OSError as exc:
        raise UsageError(f"cannot write {args.output}: {exc}") from None
    h, w = image.shape
    print(f"wrote {args.output}: {w}x{h} px at {args.dpi:g} dpi = {1000 * w * _M_PER_INCH / args.dpi:.0f} x "
          f"{1000 * h * _M_PER_INCH / args.dpi:.0f} mm; {board.dictionary} ids {board.ids[0]}-{board.ids[-1]}, "
          f"markers {1000 * board.marker_m:g} mm, gap {1000 * board.separation_m:g} mm")
    return 0


# --------------------------------------------------------------------------------------------
# survey
# --------------------------------------------------------------------------------------------


class SurveyResult:
    """A board's measured pose.

    Attributes
    ----------
    board_to_world : ndarray (4, 4)
        Mean pose over the photos.
    per_photo : list of ndarray (4, 4)
        Each photo's pose.
    spread_m, spread_deg : float
        Largest distance of a photo's board centre from the mean (m); largest rotation of a
        photo's pose from the mean (deg).
    """

    def __init__(self, board: MarkerBoardConfig, poses: list[NDArray[np.float64]]) -> None:
        self.board = board
        self.per_photo = poses
        centres = np.array([p[:3, 3] for p in poses])
        u, _, vt = np.linalg.svd(sum(p[:3, :3] for p in poses))
        rot = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt  # chordal mean
        self.board_to_world = make_transform(rot, centres.mean(axis=0))
        self.spread_m = float(np.max(np.linalg.norm(centres - centres.mean(axis=0), axis=1)))
        self.spread_deg = max(math.degrees(_angle(p[:3, :3] @ rot.T)) for p in poses)

    @property
    def center_m(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.board_to_world[:3, 3])  # type: ignore[return-value]

    @property
    def facing_deg(self) -> float:
        """The ``facing_deg`` of the board's mount (module docstring of `labdrone.lab.markers`)."""
        r = self.board_to_world[:3, :3]
        d = -r[:, 2] if self.board.mount == "wall" else -r[:, 1]  # outward normal / the sheet's top
        return math.degrees(math.atan2(d[1], d[0]))

    @property
    def off_mount_deg(self) -> float:
        """Rotation (deg) between the measured pose and the nominal mount at `facing_deg` (a sheet
        hung askew, a wall not plumb)."""
        nominal = dataclasses.replace(self.board, center_m=self.center_m, facing_deg=self.facing_deg)
        nominal_r = nominal.board_to_world()[:3, :3]
        return math.degrees(_angle(self.board_to_world[:3, :3] @ nominal_r.T))


def _angle(r: NDArray[np.float64]) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0)))


def survey_board(board: MarkerBoardConfig, reference: list[MarkerBoardConfig], images: list[NDArray[np.uint8]],
                 camera: CameraModel, camera_to_body: NDArray[np.float64], *,
                 body_to_world: NDArray[np.float64] | None = None) -> SurveyResult:
    """``board``'s pose in the world from ``images`` (see the module docstring).

    Parameters
    ----------
    board : MarkerBoardConfig
        The board to measure (its layout; its pose is not used).
    reference : list of MarkerBoardConfig
        Boards of known pose that the photos show besides (ignored with ``body_to_world``).
    images : list of ndarray
        The photos.
    camera : CameraModel
        The calibrated camera (with the distortion the photos carry).
    camera_to_body : ndarray (4, 4)
        Its extrinsics.
    body_to_world : ndarray (4, 4), optional
        The drone's known pose for every photo (then no reference is needed).

    Raises
    ------
    UsageError
        A photo without at least two of the board's markers, or without a reference pose.
    """
    target = MarkerLocaliser((board,), camera, camera_to_body, params=MarkerParams(min_markers=2))
    ref = None
    if body_to_world is None:
        if not reference:
            raise UsageError("no reference: the lab has no other board, give --drone-pose")
        ref = MarkerLocaliser(reference, camera, camera_to_body, params=MarkerParams(min_markers=2))
    pinhole = camera.without_distortion()
    corners_board = {i: c for i, c in zip(board.ids, board.corners_board())}
    poses = []
    for k, image in enumerate(images):
        det = target.detect(image)
        if len(det.ids) < 2:
            raise UsageError(f"photo {k + 1}: {len(det.ids)} marker(s) of board {board.name!r} found; at least 2 needed")
        if body_to_world is not None:
            c2w = concat(camera_to_body, body_to_world)
        else:
            fix = ref.localise(image, t_capture=0.0)
            if not fix.found:
                raise UsageError(f"photo {k + 1}: no camera pose from the reference boards ({fix.reason})")
            c2w = fix.camera_to_world
        obj = np.concatenate([corners_board[int(i)] for i in det.ids]).reshape(-1, 1, 3)
        img = det.ideal_px.reshape(-1, 1, 2)
        ok, rvec, tvec = cv2.solvePnP(obj, img, pinhole.K, None, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            raise UsageError(f"photo {k + 1}: no pose of board {board.name!r} from its markers")
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, pinhole.K, None, rvec, tvec)
        board_to_camera = make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel())
        poses.append(concat(board_to_camera, c2w))
    return SurveyResult(board, poses)


def _parse_drone_pose(text: str) -> NDArray[np.float64]:
    try:
        v = [float(p) for p in text.replace(";", ",").split(",") if p.strip()]
    except ValueError:
        v = []
    if len(v) not in (4, 6) or not all(math.isfinite(x) for x in v):
        raise UsageError(f"--drone-pose must be X,Y,Z,YAW_DEG or X,Y,Z,ROLL_DEG,PITCH_DEG,YAW_DEG (m, deg, world); "
                         f"got {text!r}")
    roll, pitch, yaw = (0.0, 0.0, v[3]) if len(v) == 4 else (v[3], v[4], v[5])
    return make_transform(euler_to_matrix(math.radians(roll), math.radians(pitch), math.radians(yaw)), np.array(v[:3]))


def _load(path: Path | None):
    try:
        return load_lab(path if path is not None else default_lab_path())
    except LabConfigError as exc:
        raise UsageError(str(exc)) from None


def _survey(args: argparse.Namespace) -> int:
    lab = _load(args.lab)
    board = next((b for b in lab.markers if b.name == args.board), None)
    if board is None:
        names = ", ".join(b.name for b in lab.markers) or "none"
        raise UsageError(f"the lab {lab.source} has no board {args.board!r} (add its [[markers]] entry with its "
                         f"layout and a rough pose first); its boards: {names}")
    cfg = lab.camera(args.camera)
    camera = CameraModel.from_config(cfg, images_are_pinhole=args.pinhole)
    images = []
    for path in args.images:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) if path.is_file() else None
        if img is None:
            raise UsageError(f"not a readable image: {path}")
        if img.shape != (cfg.height, cfg.width):
            raise UsageError(f"{path}: {img.shape[1]}x{img.shape[0]} px; the {args.camera} camera's calibration is "
                             f"for {cfg.width}x{cfg.height}")
        images.append(img)
    b2w = _parse_drone_pose(args.drone_pose) if args.drone_pose else None
    reference = [b for b in lab.markers if b.name != board.name]
    result = survey_board(board, reference, images, camera, cfg.camera_to_body, body_to_world=b2w)
    c = result.center_m
    print(f"board {board.name!r} from {len(images)} photo(s): spread {100 * result.spread_m:.1f} cm, "
          f"{result.spread_deg:.2f} deg; {result.off_mount_deg:.2f} deg off a {board.mount} mount")
    print("[[markers]] keys to write:")
    print(f"center_m = [{c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}]")
    print(f"facing_deg = {result.facing_deg:.1f}")
    if result.off_mount_deg > 1.0:
        print(f"note: the sheet is {result.off_mount_deg:.1f} deg from the mount the lab description assumes "
              f"({board.mount}); straighten it or expect that error in the localisation", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``make`` and ``survey`` actions to ``parser`` (the ``markers`` subcommand)."""
    sub = parser.add_subparsers(dest="markers_action", required=True, metavar="ACTION")
    make = sub.add_parser("make", help="write a board as a PNG to print",
                          description="Write a marker board as a PNG at a printing resolution (DPI in the file).")
    make.add_argument("-o", "--output", required=True, type=Path, metavar="OUT", help="output PNG")
    make.add_argument("--lab", type=Path, default=None, help="lab description (default: the shipped trees/lab.toml)")
    make.add_argument("--board", default=None, help="a [[markers]] board of the lab, by name")
    make.add_argument("--dpi", type=float, default=300.0, help="printing resolution (dots per inch; default 300)")
    make.add_argument("--dictionary", default=None, help="without --board: OpenCV dictionary, e.g. DICT_4X4_50")
    make.add_argument("--squares", default=None, help="without --board: markers across x down, e.g. 3x2")
    make.add_argument("--marker-mm", type=float, default=None, help="without --board: marker side (mm)")
    make.add_argument("--separation-mm", type=float, default=None, help="without --board: gap between markers (mm)")
    make.add_argument("--first-id", type=int, default=0, help="without --board: id of the top-left marker")
    make.add_argument("--name", default="board", help="without --board: the name in the caption")
    survey = sub.add_parser("survey", help="measure a board's pose in the lab from photos",
                            description="Measure a board's pose in the lab from photos taken with the lab's camera.")
    survey.add_argument("images", type=Path, nargs="+", metavar="IMAGE", help="photos showing the board")
    survey.add_argument("--board", required=True, help="the [[markers]] board to measure, by name")
    survey.add_argument("--lab", type=Path, default=None, help="lab description (default: the shipped trees/lab.toml)")
    survey.add_argument("--camera", choices=("front", "bottom"), default="front", help="the lab camera that took them")
    survey.add_argument("--pinhole", action="store_true",
                        help="the photos are undistorted already (e.g. the simulator's); default: they carry the "
                             "calibrated distortion")
    survey.add_argument("--drone-pose", default=None,
                        help="X,Y,Z,YAW_DEG (or X,Y,Z,ROLL,PITCH,YAW) of the drone for every photo, instead of "
                             "reference boards (m, deg, world)")


def run(args: argparse.Namespace) -> int:
    """Execute a parsed ``markers`` command; returns the exit status."""
    action = getattr(args, "markers_action", None)
    try:
        if action == "make":
            return _make(args)
        if action == "survey":
            return _survey(args)
        raise UsageError(f"unknown action {action!r}; expected 'make' or 'survey'")
    except UsageError as exc:
        print(f"labdrone markers {action or ''}: {exc}".replace("  ", " "), file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m labdrone.perception.markers_command``)."""
    parser = argparse.ArgumentParser(prog="labdrone markers", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
