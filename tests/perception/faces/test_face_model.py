"""The 3D face models: CANDIDE-3 parsing, the 68-point mean shape, the dlib->CANDIDE correspondence."""

from __future__ import annotations

import numpy as np
import pytest

from labdrone.perception.faces.model import (
    DLIB_TO_CANDIDE,
    JAW,
    MEAN68_OUTER_EYE_DISTANCE_M,
    FaceModel,
    ModelFormatError,
    load_candide3,
    load_mean68,
)


def _similarity(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) minimising |b - (s R a + t)| (Umeyama 1991)."""
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    u, s, vt = np.linalg.svd((b - mb).T @ (a - ma))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ d @ vt
    scale = float(np.trace(np.diag(s) @ d) / np.sum((a - ma) ** 2))
    return scale, r, mb - scale * r @ ma


def test_candide3_counts_match_the_file_header():
    """The shipped CANDIDE-3.1.6 has 113 vertices, 184 triangles, 65 animation and 14 shape units."""
    c = load_candide3()
    assert c.vertices.shape == (113, 3)
    assert c.faces.shape == (184, 3)
    assert len(c.animation_units) == 65
    assert len(c.shape_units) == 14
    assert c.shape_units[0].name == "Head height" and c.shape_units[-1].name == "Chin width"


def test_candide3_brow_lowerer_moves_the_brows_down():
    """AUV3 (AU4) lowers the brow vertices (negative y in CANDIDE's y-up frame) and eq. 4.1 applies it."""
    c = load_candide3()
    au4 = c.animation_unit("AUV3")
    assert "AU4" in au4.name
    brows = [17, 50]  # inner brow vertices (dlib 22 and 21)
    i = [list(au4.vertices).index(v) for v in brows]
    assert np.all(au4.displacements[i, 1] < 0.0)
    tau_a = np.zeros(len(c.animation_units))
    tau_a[c.animation_units.index(au4)] = 1.0
    moved = c.shape(tau_a=tau_a)
    np.testing.assert_allclose(moved[brows] - c.vertices[brows], au4.displacements[i], atol=1e-12)


def test_candide_parser_names_the_line_of_a_malformed_file(tmp_path):
    """A vertex line with two numbers is rejected with the file and line in the message."""
    bad = tmp_path / "bad.wfm"
    bad.write_text("# VERTEX LIST:\n2\n0.0 1.0 2.0\n0.0 1.0\n# FACE LIST:\n0\n")
    with pytest.raises(ModelFormatError, match=r"bad.wfm: line 4: expected 3 numbers"):
        load_candide3(bad)


def test_mean68_outer_eye_corners_are_91_mm_apart():
    """The mean model is in mm in the file (converted to m): outer eye corners 91.2 mm apart."""
    m = load_mean68()
    assert m.shape == (68, 3)
    assert np.linalg.norm(m[36] - m[45]) == pytest.approx(MEAN68_OUTER_EYE_DISTANCE_M, abs=1e-7)
    assert m[30, 2] < m[36, 2] - 0.03  # nose tip 30-45 mm nearer the camera than the eye corners (z into the head)
    assert m[8, 1] > m[30, 1] > m[27, 1]  # y down: chin below the nose tip below the nose root


def test_correspondence_agrees_with_the_mean_shape():
    """Checked before trusting it: after a similarity, the 37 non-contour CANDIDE vertices of
    DLIB_TO_CANDIDE lie within 6.5 mm RMS of the dlib mean shape, none farther than 15 mm.

    Measured 6.0 mm RMS, worst the nose tip (14 mm: CANDIDE's is 8 mm lower, 9 mm shallower) and the
    nostril wings (13.5 mm, in depth); a swapped left/right pair would be ~60 mm off. The two models'
    axes differ by 5.8 degrees, nearly all about x: their zero pitch differs by that much.
    """
    c = load_candide3()
    m = np.array(load_mean68())
    pairs = [(d, v) for d, v in DLIB_TO_CANDIDE if d not in JAW]
    assert len(DLIB_TO_CANDIDE) == 46 and len(pairs) == 37
    a = c.vertices[[v for _, v in pairs]] * np.array([1.0, -1.0, -1.0])
    b = m[[d for d, _ in pairs]]
    s, r, t = _similarity(a, b)
    err = np.linalg.norm(b - (s * a @ r.T + t), axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.0065
    assert err.max() < 0.015
    assert np.degrees(np.arccos((np.trace(r) - 1) / 2)) < 7.0


def test_face_models_are_in_metres_in_the_head_frame():
    """Both models: origin between the outer eye corners, which are 91.2 mm apart; nose in front."""
    for model, n in ((FaceModel.mean68(), 51), (FaceModel.candide3(), 37)):
        assert model.n_points == n
        where = {int(d): i for i, d in enumerate(model.landmark_indices)}
        mid = 0.5 * (model.points[where[36]] + model.points[where[45]])
        np.testing.assert_allclose(mid, 0.0, atol=1e-12)
        assert model.outer_eye_distance_m == pytest.approx(MEAN68_OUTER_EYE_DISTANCE_M, rel=1e-6)
        assert model.points[where[30], 2] < -0.02  # nose tip towards the camera (z into the head)
        assert model.points[where[45], 0] > 0.0  # subject's left eye at +x


def test_mean68_shape_modes_exclude_the_similarity_motions():
    """The 98 shape modes are orthonormal and orthogonal to in-plane translation, scale and rotation
    (which the pose explains), and never move a point in depth."""
    model = FaceModel.mean68()
    b = model.shape_basis.reshape(len(model.shape_basis), -1)
    assert b.shape[0] == 2 * 51 - 4
    np.testing.assert_allclose(b @ b.T, np.eye(len(b)), atol=1e-9)
    c = model.points[:, :2] - model.points[:, :2].mean(axis=0)
    for mode in (np.tile([1.0, 0.0, 0.0], 51), np.tile([0.0, 1.0, 0.0], 51),
                 np.column_stack([c, np.zeros(51)]).ravel(), np.column_stack([-c[:, 1], c[:, 0], np.zeros(51)]).ravel()):
        np.testing.assert_allclose(b @ mode, 0.0, atol=1e-9)
    assert np.abs(model.shape_basis[:, :, 2]).max() == 0.0


def test_adapted_then_generic_is_the_generic_model():
    """``adapted(tau)`` moves points by S tau (eq. 4.1); ``generic()`` undoes it exactly."""
    model = FaceModel.candide3()
    rng = np.random.default_rng(4)
    tau = rng.normal(0.0, 0.3, len(model.shape_sigma))
    a = model.adapted(tau)
    np.testing.assert_allclose(a.points - model.points, np.tensordot(tau, model.shape_basis, axes=1), atol=1e-15)
    assert a.is_adapted and a.name == "candide3+adapted"
    np.testing.assert_allclose(a.adapted(tau).points, a.points, atol=1e-15)  # replaces, does not add
    np.testing.assert_allclose(a.generic().points, model.points, atol=1e-15)
    with pytest.raises(ValueError, match="tau_s must be 11 finite values"):
        model.adapted(np.zeros(3))
