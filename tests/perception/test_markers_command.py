"""``labdrone markers make|survey`` (labdrone.perception.markers_command)."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from PIL import Image

from labdrone.drone.sim.render import Renderer
from labdrone.geometry import concat, pose_to_transform
from labdrone.lab import default_lab_path, load_lab
from labdrone.perception.markers_command import main

MARKER_LAB = default_lab_path().with_name("lab_markers.toml")


def test_make_writes_the_board_at_its_printed_size(tmp_path, capsys):
    """make --board: a PNG whose DPI metadata and pixel size give the board's physical size; every
    id of the board decodes; the caption names the dictionary and the id range."""
    out = tmp_path / "front_right.png"
    assert main(["make", "--lab", str(MARKER_LAB), "--board", "front_right", "--dpi", "150", "-o", str(out)]) == 0
    lab = load_lab(MARKER_LAB)
    board = next(b for b in lab.markers if b.name == "front_right")
    with Image.open(out) as im:
        dpi = im.info["dpi"]
        gray = np.asarray(im.convert("L"))
    assert dpi[0] == pytest.approx(150.0, abs=0.05)  # PNG stores whole pixels per metre
    sheet_w_m = gray.shape[1] * 0.0254 / 150.0
    # each of the 3 markers, 2 gaps and 2 margins is rounded to whole printer dots (half a dot each)
    assert sheet_w_m == pytest.approx(board.width_m + 2 * board.margin_m, abs=3.5 * 0.0254 / 150.0)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = det.detectMarkers(gray)
    assert sorted(int(i) for i in ids.ravel()) == list(board.ids)
    msg = capsys.readouterr().out
    assert "DICT_4X4_50 ids 0-5" in msg and "360 mm" in msg


def test_make_from_a_layout_and_bad_input(tmp_path, capsys):
    """make without a lab board takes the layout from options; missing or bad options exit 2 naming them."""
    out = tmp_path / "b.png"
    assert main(["make", "--dictionary", "DICT_5X5_100", "--squares", "2x3", "--marker-mm", "100",
                 "--separation-mm", "20", "--first-id", "40", "-o", str(out)]) == 0
    assert out.is_file()
    assert main(["make", "--dictionary", "DICT_5X5_100", "-o", str(out)]) == 2
    assert "missing --squares" in capsys.readouterr().err
    assert main(["make", "--dictionary", "DICT_4X4_50", "--squares", "3x3", "--marker-mm", "50",
                 "--separation-mm", "10", "--first-id", "45", "-o", str(out)]) == 2
    assert "not all in DICT_4X4_50" in capsys.readouterr().err
    assert main(["make", "--lab", str(MARKER_LAB), "--board", "nope", "-o", str(out)]) == 2
    assert "no board 'nope'" in capsys.readouterr().err


def _photos(tmp_path, lab, views):
    renderer = Renderer(lab)
    paths = []
    for k, b2w in enumerate(views):
        img = renderer.render("front", concat(lab.front_camera.camera_to_body, b2w))
        path = tmp_path / f"photo{k}.png"
        cv2.imwrite(str(path), img)
        paths.append(str(path))
    return paths


def _parse_keys(out: str) -> tuple[np.ndarray, float]:
    centre = next(line for line in out.splitlines() if line.startswith("center_m"))
    facing = next(line for line in out.splitlines() if line.startswith("facing_deg"))
    c = np.array([float(v) for v in centre.split("=")[1].strip(" []").split(",")])
    return c, float(facing.split("=")[1])


def test_survey_from_reference_boards_finds_a_moved_board(tmp_path, capsys):
    """A board hung 8 cm and 3 deg from where the lab file says is measured from two photos that
    show it beside surveyed boards: within 1 cm and 0.3 deg of where it really is (the simulator's
    truth)."""
    lab = load_lab(MARKER_LAB)
    i = next(k for k, b in enumerate(lab.markers) if b.name == "front_top")
    nominal = lab.markers[i]
    truth = dataclasses.replace(nominal, center_m=(10.5, nominal.center_m[1] + 0.08, nominal.center_m[2] - 0.03),
                                facing_deg=183.0)
    real = dataclasses.replace(lab, markers=lab.markers[:i] + (truth,) + lab.markers[i + 1:])
    views = [pose_to_transform(np.array([5.5, 0.2, 1.8]), 0.0, 0.0, 0.0),
             pose_to_transform(np.array([6.0, -0.3, 1.7]), 0.0, 0.0, -0.1)]
    paths = _photos(tmp_path, real, views)
    assert main(["survey", "--lab", str(MARKER_LAB), "--board", "front_top", "--pinhole", *paths]) == 0
    c, facing = _parse_keys(capsys.readouterr().out)
    # the wall is at x = 10.5: the rotated sheet's centre stays there; 1 cm: PnP of 6 markers at 5 m
    np.testing.assert_allclose(c, truth.center_m, atol=0.01)
    assert math.remainder(facing - 183.0, 360.0) == pytest.approx(0.0, abs=0.3)


def test_survey_from_a_known_drone_pose(tmp_path, capsys):
    """With --drone-pose and no reference, the board is placed from the camera's known pose alone (within 1 cm)."""
    lab = load_lab(MARKER_LAB)
    board = next(b for b in lab.markers if b.name == "near_scope")
    b2w = pose_to_transform(np.array([8.5, 1.6, 1.3]), 0.0, 0.0, math.radians(4.0))
    paths = _photos(tmp_path, lab, [b2w])
    assert main(["survey", "--lab", str(MARKER_LAB), "--board", "near_scope", "--pinhole",
                 "--drone-pose", "8.5,1.6,1.3,4", *paths]) == 0
    c, facing = _parse_keys(capsys.readouterr().out)
    np.testing.assert_allclose(c, board.center_m, atol=0.01)
    assert math.remainder(facing - board.facing_deg, 360.0) == pytest.approx(0.0, abs=0.5)


def test_survey_refuses_a_photo_without_the_board(tmp_path, capsys):
    """A photo of the back wall: exit 2, saying the board's markers were not found."""
    lab = load_lab(MARKER_LAB)
    paths = _photos(tmp_path, lab, [pose_to_transform(np.array([2.0, 0.0, 1.2]), 0.0, 0.0, math.pi)])
    assert main(["survey", "--lab", str(MARKER_LAB), "--board", "front_top", "--pinhole", *paths]) == 2
    assert "marker(s) of board 'front_top' found" in capsys.readouterr().err
