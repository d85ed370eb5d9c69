"""The ``[[markers]]`` boards of the lab description (labdrone.lab.markers)."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from labdrone.lab import LabConfigError, default_lab_path, load_lab, parse_lab
from labdrone.lab.markers import PRINT_BLACK, PRINT_WHITE, MarkerBoardConfig

MARKER_LAB = default_lab_path().with_name("lab_markers.toml")


def _doc() -> dict:
    with MARKER_LAB.open("rb") as f:
        return tomllib.load(f)


def _parse(doc: dict):
    return parse_lab(doc, file=MARKER_LAB)


def _board(**changes) -> MarkerBoardConfig:
    base = dict(name="b", dictionary="DICT_4X4_50", squares=(3, 2), marker_m=0.36, separation_m=0.09, first_id=4,
                center_m=(5.0, 0.0, 1.6), facing_deg=180.0)
    return MarkerBoardConfig(**{**base, **changes})


def test_shipped_marker_lab_loads():
    """lab_markers.toml: boards with disjoint ids, no SLAM sensor, the first instrument > 5 m from the pad."""
    lab = load_lab(MARKER_LAB)
    assert len(lab.markers) >= 3
    ids = [i for b in lab.markers for i in b.ids]
    assert len(ids) == len(set(ids))
    assert lab.sim.slam.enabled is False
    far = lab.instruments[0]
    assert math.hypot(far.center_m[0], far.center_m[1]) > 5.0


def test_default_lab_has_no_markers():
    """Without a [[markers]] array the lab has none (the field's default)."""
    assert load_lab(default_lab_path()).markers == ()


def test_grid_matches_opencv_board_object_points():
    """Our board-frame corners are OpenCV's GridBoard object points moved to the grid centre (oracle: getObjPoints)."""
    b = _board(squares=(4, 3), marker_m=0.2, separation_m=0.04, first_id=10)
    ours = b.corners_board()
    opencv = np.asarray(b.aruco_board().getObjPoints(), dtype=float)
    shift = np.array([b.width_m / 2.0, b.height_m / 2.0, 0.0])
    np.testing.assert_allclose(ours + shift, opencv, atol=1e-6)  # float32 object points
    np.testing.assert_array_equal(np.asarray(b.aruco_board().getIds()).ravel(), b.ids)


@pytest.mark.parametrize("mount, facing, normal", [
    ("wall", 180.0, (-1.0, 0.0, 0.0)), ("wall", 90.0, (0.0, 1.0, 0.0)),
    ("ceiling", 0.0, (0.0, 0.0, -1.0)), ("floor", 30.0, (0.0, 0.0, 1.0)),
])
def test_board_to_world_faces_the_room(mount, facing, normal):
    """The board's visible side (its -z axis) points along the expected normal; a proper rotation."""
    r = _board(mount=mount, facing_deg=facing).board_to_world()[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(-r[:, 2], normal, atol=1e-12)


def test_floor_board_top_edge_follows_facing_like_the_pad():
    """A floor board's top edge (-y) points along facing_deg, the pad's yaw_deg rule."""
    r = _board(mount="floor", facing_deg=90.0).board_to_world()[:3, :3]
    np.testing.assert_allclose(-r[:, 1], (0.0, 1.0, 0.0), atol=1e-12)


def test_wall_board_reads_upright():
    """An upright wall board's y axis (sheet down) is the world's -z, its x to the viewer's right."""
    r = _board(facing_deg=180.0).board_to_world()[:3, :3]
    np.testing.assert_allclose(r[:, 1], (0.0, 0.0, -1.0), atol=1e-12)
    # the viewer of a board facing -x looks along +x: with z up, right is -y
    np.testing.assert_allclose(r[:, 0], (0.0, -1.0, 0.0), atol=1e-12)


def test_sheet_image_is_exact_and_decodes():
    """The printed sheet: marker edges on pixel edges, two grey levels, every id decoded where the layout puts it."""
    b = _board(squares=(3, 2), marker_m=0.24, separation_m=0.06, first_id=20)
    p = b.texel_m()
    assert (b.marker_m / p) == pytest.approx(round(b.marker_m / p)) and \
        (b.separation_m / p) == pytest.approx(round(b.separation_m / p))
    img = b.image()
    assert set(np.unique(img)) == {PRINT_BLACK, PRINT_WHITE}
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = det.detectMarkers(img)
    assert sorted(int(i) for i in ids.ravel()) == list(b.ids)
    margin = round(b.margin_m / p)
    first = np.asarray(corners[list(ids.ravel()).index(20)]).reshape(4, 2)
    # the top-left marker's first corner: the margin's last pixel edge (contour pixel centre at margin)
    np.testing.assert_allclose(first[0], (margin, margin), atol=1.0)


def _with_board(doc: dict, **changes) -> dict:
    doc = copy.deepcopy(doc)
    doc["markers"][0].update(changes)
    return doc


@pytest.mark.parametrize("changes, key, expected", [
    ({"dictionary": "DICT_9X9_1"}, "markers[0].dictionary", "one of"),
    ({"squares": [3]}, "markers[0].squares", "an array of 2 numbers"),
    ({"squares": [2.5, 2]}, "markers[0].squares", "two integers"),
    ({"marker_m": 0.0}, "markers[0].marker_m", "a number in [0.01, 2.0]"),
    ({"separation_m": -0.1}, "markers[0].separation_m", "a number in [0.0, 2.0]"),
    ({"first_id": 48}, "markers[0].first_id", "within DICT_4X4_50's 0 .. 49"),
    ({"first_id": -1}, "markers[0].first_id", "an integer >= 0"),
    ({"mount": "table"}, "markers[0].mount", "one of 'wall', 'ceiling', 'floor'"),
    ({"center_m": [30.0, 0.0, 1.5]}, "markers[0].center_m", "a board inside the room"),
    ({"facing_deg": "north"}, "markers[0].facing_deg", "a number"),
    ({"colour": "red"}, "markers[0].colour", "unknown key"),
])
def test_bad_board_is_refused_naming_file_key_and_expectation(changes, key, expected):
    """Each malformed board key is refused with the file, the dotted key, what was expected and what came."""
    with pytest.raises(LabConfigError) as err:
        _parse(_with_board(_doc(), **changes))
    msg = str(err.value)
    assert str(MARKER_LAB) in msg and key in msg and expected in msg
    assert "got" in msg


def test_missing_key_is_refused():
    """A board without its dictionary is refused, naming the key."""
    doc = copy.deepcopy(_doc())
    del doc["markers"][1]["dictionary"]
    with pytest.raises(LabConfigError, match=r"markers\[1\]\.dictionary: missing"):
        _parse(doc)


def test_overlapping_ids_are_refused_even_across_dictionaries():
    """Two boards whose id ranges overlap are refused, naming both (DICT_4X4_50's ids are DICT_4X4_100's first ones)."""
    doc = copy.deepcopy(_doc())
    doc["markers"][1]["first_id"] = doc["markers"][0]["first_id"] + 2
    doc["markers"][1]["dictionary"] = "DICT_4X4_100"
    with pytest.raises(LabConfigError) as err:
        _parse(doc)
    msg = str(err.value)
    assert "markers[1].first_id" in msg and "markers[0]" in msg and doc["markers"][0]["name"] in msg


def test_duplicate_board_name_is_refused():
    """Two boards with one name are refused."""
    doc = copy.deepcopy(_doc())
    doc["markers"][1]["name"] = doc["markers"][0]["name"]
    with pytest.raises(LabConfigError, match=r"markers\[1\]\.name: expected a unique board name"):
        _parse(doc)


def test_markers_must_be_an_array_of_tables():
    """``markers = 3`` is refused as not an array of tables."""
    doc = copy.deepcopy(_doc())
    doc["markers"] = 3
    with pytest.raises(LabConfigError, match=r"markers: expected an array of tables"):
        _parse(doc)


def test_board_on_the_ceiling_parses(tmp_path: Path):
    """A ceiling board inside the room parses with its mount."""
    doc = _with_board(_doc(), mount="ceiling", center_m=[5.0, 0.0, 3.0], facing_deg=0.0)
    lab = _parse(doc)
    assert lab.markers[0].mount == "ceiling"
    assert lab.markers[0].corners_world()[..., 2] == pytest.approx(3.0)
