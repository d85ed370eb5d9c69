"""Templates: rectification from a photograph (thesis Fig. 3.7-3.8), frames, files."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from labdrone.lab import default_lab_path, load_lab
from labdrone.perception.template import Template, load_template, make_template, save_template, template_from_config


def _photo_of(panel: Template, rng: np.random.Generator):
    """A 'photograph': the panel warped by an oblique homography onto clutter; its corners."""
    dst = np.array([[130.0, 90.0], [520.0, 60.0], [560.0, 330.0], [110.0, 300.0]])
    h = cv2.getPerspectiveTransform(panel.corners_px.astype(np.float32), dst.astype(np.float32))
    photo = cv2.warpPerspective(panel.image, h, (700, 420), flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(np.full(panel.image.shape, 255, np.uint8), h, (700, 420))
    clutter = rng.integers(0, 255, (420, 700), dtype=np.uint8)
    return np.where(mask > 128, photo, clutter).astype(np.uint8), dst


def test_rectified_template_reproduces_the_frontal_view(panel):
    """make_template of an oblique photo gives back the frontal panel (NCC > 0.97 at equal size)."""
    photo, corners = _photo_of(panel, np.random.default_rng(0))
    tpl = make_template(photo, corners, panel.size_m, px_per_m=panel.px_per_m[0], name="scope")
    assert tpl.image.shape == panel.image.shape
    ncc = cv2.matchTemplate(tpl.image, panel.image, cv2.TM_CCOEFF_NORMED)[0, 0]
    assert ncc > 0.97  # bilinear resampling twice blurs fine text a little


def test_default_resolution_follows_the_photo(panel):
    """Without px_per_m the template takes the photo's longest edge resolution."""
    photo, corners = _photo_of(panel, np.random.default_rng(1))
    tpl = make_template(photo, corners, (0.32, 0.20))
    longest_top_bottom = max(np.linalg.norm(corners[1] - corners[0]), np.linalg.norm(corners[2] - corners[3]))
    assert abs(tpl.width_px - longest_top_bottom) <= 2
    assert abs(tpl.height_px / tpl.width_px - 0.20 / 0.32) < 0.01


def test_template_pixels_map_to_the_object_frame(panel):
    """Outer template corners map to (+-W/2, +-H/2) m and back; pixel centres sit half a pixel in."""
    obj = (np.column_stack([panel.corners_px, np.ones(4)]) @ panel.template_to_object.T)[:, :2]
    np.testing.assert_allclose(obj, panel.corners_object[:, :2], atol=1e-12)
    np.testing.assert_allclose(panel.template_to_object @ panel.object_to_template, np.eye(3), atol=1e-12)
    centre_of_first_pixel = panel.template_to_object @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(centre_of_first_pixel[:2], [-0.16 + 0.5 / 1500, -0.10 + 0.5 / 1500], atol=1e-12)


def test_bad_corners_are_refused(panel):
    """Three corners, or corners out of order (crossed), raise ValueError saying what is expected."""
    photo, corners = _photo_of(panel, np.random.default_rng(2))
    with pytest.raises(ValueError, match="4 points"):
        make_template(photo, corners[:3], (0.3, 0.2))
    with pytest.raises(ValueError, match="convex"):
        make_template(photo, corners[[0, 2, 1, 3]], (0.3, 0.2))
    with pytest.raises(ValueError, match="size_m"):
        make_template(photo, corners, (0.3, -0.2))


def test_save_and_load_round_trip(panel, tmp_path):
    """save_template writes PNG + JSON; load_template restores image, size and name."""
    png, meta = save_template(panel, tmp_path / "scope.png")
    back = load_template(meta)
    assert back.size_m == panel.size_m and back.name == panel.name
    np.testing.assert_array_equal(back.image, panel.image)
    with pytest.raises(ValueError, match="size_m"):
        meta.unlink()
        load_template(png)


def test_templates_of_the_default_lab():
    """template_from_config reads every instrument and the (square) landing pad of the lab."""
    lab = load_lab(default_lab_path())
    for inst in lab.instruments:
        tpl = template_from_config(inst)
        assert tpl.size_m == (inst.width_m, inst.height_m) and tpl.name == inst.name
    pad = template_from_config(lab.pad)
    assert pad.size_m == (lab.pad.size_m, lab.pad.size_m)
