"""``labdrone template make``: rectify a photograph from the command line; bad input exits 2."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np

from labdrone.perception.template import load_template
from labdrone.perception.template_command import main


def _photo(tmp_path, panel):
    dst = np.array([[100.0, 80.0], [500.0, 60.0], [540.0, 330.0], [90.0, 310.0]])
    h = cv2.getPerspectiveTransform(panel.corners_px.astype(np.float32), dst.astype(np.float32))
    photo = cv2.warpPerspective(panel.image, h, (640, 400))
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), photo)
    return path, ",".join(f"{v:g}" for v in dst.ravel())


def test_make_writes_a_loadable_template(tmp_path, panel, capsys):
    """Exit 0; OUT.png + OUT.json with the size; the template matches the frontal panel."""
    photo, corners = _photo(tmp_path, panel)
    out = tmp_path / "out" / "scope.png"
    assert main(["make", str(photo), "--corners", corners, "--size", "0.32x0.20", "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["size_m"] == [0.32, 0.20] and meta["name"] == "scope"
    tpl = load_template(out)
    resized = cv2.resize(panel.image, (tpl.width_px, tpl.height_px), interpolation=cv2.INTER_AREA)
    assert cv2.matchTemplate(tpl.image, resized, cv2.TM_CCOEFF_NORMED)[0, 0] > 0.95


def test_bad_input_exits_2_with_a_message(tmp_path, panel, capsys):
    """Missing image, three corners, a malformed size, a corner off the image: exit 2 and say why."""
    photo, corners = _photo(tmp_path, panel)
    out = str(tmp_path / "t.png")
    cases = [
        (["make", str(tmp_path / "nope.png"), "--corners", corners, "--size", "0.3x0.2", "-o", out], "not found"),
        (["make", str(photo), "--corners", "1,2,3,4,5,6", "--size", "0.3x0.2", "-o", out], "4 corners"),
        (["make", str(photo), "--corners", corners, "--size", "0.3", "-o", out], "WIDTHxHEIGHT"),
        (["make", str(photo), "--corners", "0,0,900,0,900,300,0,300", "--size", "0.3x0.2", "-o", out], "outside"),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        assert message in capsys.readouterr().err


def test_runs_as_a_module(tmp_path, panel):
    """``python -m labdrone.perception.template_command`` works and exits 2 on a bad corner list."""
    photo, _ = _photo(tmp_path, panel)
    proc = subprocess.run([sys.executable, "-m", "labdrone.perception.template_command", "make", str(photo),
                           "--corners", "1,2", "--size", "0.3x0.2", "-o", str(tmp_path / "x.png")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "corners" in proc.stderr
