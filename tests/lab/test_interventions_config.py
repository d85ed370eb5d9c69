"""The ``[interventions]`` section and the teacher's keys (``face_px``, ``present``, ``path``)."""

from __future__ import annotations

import math
import tomllib

import cv2
import numpy as np
import pytest

from labdrone.lab import LabConfigError, default_lab_path, parse_lab
from labdrone.lab.interventions import InterventionsConfig, LabServerTarget


def _doc() -> dict:
    with default_lab_path().open("rb") as f:
        return tomllib.load(f)


def _parse(doc: dict):
    return parse_lab(doc, file=default_lab_path())


def test_shipped_lab_writes_out_the_defaults():
    """The shipped [interventions] block is the dataclass defaults, with no lab server."""
    assert _parse(_doc()).interventions == InterventionsConfig()


def test_section_is_optional():
    """Without [interventions] the defaults apply."""
    doc = _doc()
    del doc["interventions"]
    assert _parse(doc).interventions == InterventionsConfig()


@pytest.mark.parametrize("key, value, expected", [
    ("hint_confused_s", 0.0, "interventions.hint_confused_s: expected a number in (0.0, 3600.0]"),
    ("call_confused_s", 5.0, "interventions.call_confused_s: expected a longer limit than hint_confused_s"),
    ("min_interval_s", -1.0, "interventions.min_interval_s: expected a number in [0.0, 3600.0]"),
    ("enabled", "yes", "interventions.enabled: expected true or false"),
    ("server", "http://lab/api", "interventions.server: expected a JSON-lines file path"),
    ("server", "udp://127.0.0.1:0", "interventions.server: expected udp://HOST:PORT"),
    ("hint_s", 10.0, "interventions.hint_s: unknown key"),
])
def test_bad_values_name_the_key(key, value, expected):
    """A wrong type, a bound, an inconsistent pair or a typo: refused with the file and dotted key."""
    doc = _doc()
    doc["interventions"][key] = value
    with pytest.raises(LabConfigError) as err:
        _parse(doc)
    assert expected in str(err.value) and "lab.toml" in str(err.value)


@pytest.mark.parametrize("text, target", [
    ("udp://127.0.0.1:5601", LabServerTarget("udp", host="127.0.0.1", port=5601)),
    ("tcp://lab-server.local:7000", LabServerTarget("tcp", host="lab-server.local", port=7000)),
    ("server/interventions.jsonl",
     LabServerTarget("file", path=(default_lab_path().parent / "server" / "interventions.jsonl").resolve())),
])
def test_server_targets(text, target):
    """A socket URL, or a file path relative to the lab file."""
    doc = _doc()
    doc["interventions"]["server"] = text
    assert _parse(doc).interventions.server == target


def test_teacher_face_is_the_portraits_eye_midpoint():
    """face_to_world puts the head origin at face_px on the picture: its pixel projects through the
    plane's own pixel -> world map (an independent oracle: the pixel centres of a w x h texture
    spanning width_m x height_m), and the head frame has the plane's axes."""
    lab = _parse(_doc())
    t = lab.teacher
    img = cv2.imread(str(t.image), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    u, v = t.face_px
    p_plane = np.array([(u + 0.5) / w * t.width_m - t.width_m / 2, (v + 0.5) / h * t.height_m - t.height_m / 2, 0.0, 1.0])
    f2w = t.face_to_world(0.0)
    np.testing.assert_allclose(f2w[:3, 3], (t.plane_to_world(0.0) @ p_plane)[:3], atol=1e-12)
    np.testing.assert_allclose(f2w[:3, :3], t.plane_to_world(0.0)[:3, :3], atol=1e-12)
    assert t.present and not t.path


def test_portrait_is_life_size():
    """The astronaut's outer eye corners (dlib 36, 45 in the shipped face mesh's landmarks) are
    the mean face model's 91 mm apart on the printed portrait (within 1 mm)."""
    from labdrone.drone.sim.face_mesh import ASTRONAUT_LANDMARKS_PX

    lab = _parse(_doc())
    t = lab.teacher
    w = cv2.imread(str(t.image), cv2.IMREAD_GRAYSCALE).shape[1]
    lm = np.array(ASTRONAUT_LANDMARKS_PX, float)
    iod_px = float(np.linalg.norm(lm[45] - lm[36]))
    assert iod_px * t.width_m / w == pytest.approx(0.0912, abs=0.001)


def test_teacher_path_moves_and_turns_the_portrait():
    """Keyframes like the instruments': linear in between; the head turns with the picture."""
    doc = _doc()
    doc["teacher"]["path"] = [{"t_s": 10.0, "center_m": [2.5, -2.75, 1.2], "facing_deg": 90.0},
                              {"t_s": 14.0, "center_m": [3.5, -2.75, 1.2], "facing_deg": 120.0}]
    t = _parse(doc).teacher
    a, m, b = (t.face_to_world(s) for s in (5.0, 12.0, 20.0))
    assert a[0, 3] == pytest.approx(t.face_to_world(0.0)[0, 3])
    normal = -m[:3, 2]  # the face's outward normal
    assert math.degrees(math.atan2(normal[1], normal[0])) == pytest.approx(105.0)
    assert b[:3, 3] - a[:3, 3] == pytest.approx(t.plane_to_world(20.0)[:3, 3] - t.plane_to_world(5.0)[:3, 3] +
                                                (t.plane_to_world(20.0)[:3, :3] - t.plane_to_world(5.0)[:3, :3])
                                                @ t.face_offset_m(*cv2.imread(str(t.image), 0).shape[::-1]))


def test_teacher_keys_are_checked():
    """face_px outside the picture, a path point outside the room, present not a bool: refused."""
    for key, value, expected in (("face_px", [400.0, 10.0], "teacher.face_px: expected a pixel inside the 260x300"),
                                 ("present", 1, "teacher.present: expected true or false"),
                                 ("path", [{"t_s": 1.0, "center_m": [9.0, 0.0, 1.0], "facing_deg": 0.0}],
                                  "teacher.path[0].center_m: expected a point inside the room")):
        doc = _doc()
        doc["teacher"][key] = value
        with pytest.raises(LabConfigError, match=expected.replace("[", r"\[").replace("(", r"\(")):
            _parse(doc)
