"""Tests of the synthetic student: truth vs OpenCV, dlib on the rendered frames, scripts, video
(labdrone.drone.sim.student, labdrone.drone.sim.face_mesh)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from labdrone.config_reader import LabConfigError
from labdrone.drone.sim.face_mesh import ASTRONAUT_LANDMARKS_PX, astronaut_photo
from labdrone.drone.sim.student import (
    SyntheticStudent,
    head_angles,
    head_to_camera_rotation,
    load_student_script,
    parse_student_script,
    read_truth,
)

STUDENTS = Path(__file__).resolve().parents[2] / "labdrone" / "trees" / "students"


def _script(*keyframes: dict, camera: dict | None = None, sway: dict | None = None, **top) -> dict:
    """A script table: defaults of a still, neutral student at 0.6 m, overridden field by field."""
    first = {"t_s": 0.0, "yaw_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0, "x_m": 0.0, "y_m": 0.02,
             "z_m": 0.6, "au4": 0.0, "smile": 0.0}
    frames = [first | keyframes[0]] + list(keyframes[1:]) if keyframes else [first]
    table = {"duration_s": 2.0, "fps": 15.0, "seed": 7, "keyframe": frames,
             "camera": {"noise_sigma_dn": 2.0, "motion_blur": False} | (camera or {})}
    if sway:
        table["sway"] = sway
    return table | top


def _student(*keyframes: dict, **kw) -> SyntheticStudent:
    return SyntheticStudent(parse_student_script(_script(*keyframes, **kw), file=Path("test-student.toml")))


@pytest.fixture(scope="module")
def dlib_face():
    """dlib's HOG detector and 68-point predictor: ``find(image) -> (68, 2) px or None``."""
    dlib = pytest.importorskip("dlib")
    spec = importlib.util.find_spec("face_recognition_models")
    if spec is None:
        pytest.skip("face-recognition-models is not installed (the 68-landmark predictor)")
    path = Path(spec.submodule_search_locations[0]) / "models" / "shape_predictor_68_face_landmarks.dat"
    predictor, detector = dlib.shape_predictor(str(path)), dlib.get_frontal_face_detector()

    def find(image: np.ndarray) -> np.ndarray | None:
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        boxes = detector(grey, 0)
        if len(boxes) != 1:
            return None
        shape = predictor(grey, boxes[0])
        return np.array([[p.x, p.y] for p in shape.parts()], float)

    return find


def _brow_height(lm: np.ndarray) -> float:
    """Mean brow (17-26) height above the eye centre (36-47), over the outer inter-ocular distance."""
    return float((lm[36:48, 1].mean() - lm[17:27, 1].mean()) / np.linalg.norm(lm[36] - lm[45]))


def _mouth_width(lm: np.ndarray) -> float:
    """Mouth width (48-54) over the outer inter-ocular distance (36-45)."""
    return float(np.linalg.norm(lm[48] - lm[54]) / np.linalg.norm(lm[36] - lm[45]))


# --- geometry ----------------------------------------------------------------------------------


def test_truth_landmarks_are_cv2_projectpoints_of_the_3d_points():
    """The truth's 68 landmarks equal cv2.projectPoints of the posed 3D points (1e-6 px)."""
    st = _student({"yaw_deg": 17.0, "pitch_deg": -8.0, "roll_deg": 5.0, "x_m": 0.03, "y_m": -0.02,
                   "z_m": 0.7, "au4": 0.5, "smile": 0.3},
                  sway={"yaw_deg": 2.0, "pitch_deg": 1.0, "roll_deg": 1.0, "position_m": 0.005})
    for t in (0.0, 0.7, 1.9):
        truth = st.truth(t)
        rvec, _ = cv2.Rodrigues(truth.head_to_camera)
        proj, _ = cv2.projectPoints(st.landmarks_head(truth.au4, truth.smile), rvec, truth.position,
                                    st.K, None)
        np.testing.assert_allclose(truth.landmarks_px, proj.reshape(-1, 2), atol=1e-6)  # float noise only
        assert truth.visible


def test_head_angles_follow_the_documented_convention():
    """On the optical axis head_to_camera = Rot(-y_C, yaw) Rot(x_C, pitch) Rot(-z_C, roll) (cv2.Rodrigues)."""
    yaw, pitch, roll = 0.4, -0.25, 0.15
    expected = (cv2.Rodrigues(np.array([0.0, -yaw, 0.0]))[0] @ cv2.Rodrigues(np.array([pitch, 0.0, 0.0]))[0]
                @ cv2.Rodrigues(np.array([0.0, 0.0, -roll]))[0])
    on_axis = np.array([0.0, 0.0, 0.6])
    np.testing.assert_allclose(head_to_camera_rotation(yaw, pitch, roll, on_axis), expected, atol=1e-12)
    np.testing.assert_allclose(head_angles(expected, on_axis), (yaw, pitch, roll), atol=1e-12)


def test_zero_angles_face_the_camera_from_anywhere():
    """Off the axis, yaw = pitch = roll = 0 looks along the line of sight (z_H) with x_H horizontal."""
    position = np.array([0.15, -0.08, 0.7])
    r = head_to_camera_rotation(0.0, 0.0, 0.0, position)
    np.testing.assert_allclose(r[:, 2], position / np.linalg.norm(position), atol=1e-12)
    assert abs(r[1, 0]) < 1e-12  # x_H has no y_C component: the eyes are level in the camera
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    angles = (0.3, 0.1, -0.2)
    np.testing.assert_allclose(head_angles(head_to_camera_rotation(*angles, position), position), angles,
                               atol=1e-12)


def test_positive_yaw_moves_the_nose_right_and_positive_pitch_moves_it_down():
    """yaw > 0: nose tip (30) right of the face centre in the image; pitch > 0: nose tip lower."""
    def nose_offset(**pose):
        lm = _student(pose).truth(0.0).landmarks_px
        return lm[30] - lm[[36, 45, 48, 54]].mean(0)

    straight = nose_offset()
    assert nose_offset(yaw_deg=20.0)[0] - straight[0] > 5.0  # px, at 0.6 m
    assert nose_offset(pitch_deg=20.0)[1] - straight[1] > 5.0


# --- dlib on the rendered frames ---------------------------------------------------------------


def test_shipped_astronaut_landmarks_are_what_dlib_finds(dlib_face):
    """dlib's 68 landmarks on skimage's astronaut are the shipped ones (1 px: other dlib builds)."""
    found = dlib_face(astronaut_photo())
    assert found is not None
    np.testing.assert_allclose(found, np.array(ASTRONAUT_LANDMARKS_PX, float), atol=1.0)


@pytest.mark.parametrize("yaw_deg, all_px, inner_px", [(0.0, 2.0, 1.8), (20.0, 4.5, 4.0), (-20.0, 4.5, 4.0)])
def test_dlib_finds_the_rendered_face_near_the_truth(dlib_face, yaw_deg, all_px, inner_px):
    """dlib on a rendered frame (noise 2 DN) finds the face, its landmarks within a few px of the truth.

    Tolerances: the mean error of dlib itself on real faces of this size (IOD ~ 90 px) is 2-3 % of
    the IOD, 2 px; at 20 deg yaw the planar photo shows no true far-side silhouette and dlib's
    shape prior pulls the jaw and brows: 5 % of the IOD. A 3 px shift of the mesh fails them.
    """
    st = _student({"yaw_deg": yaw_deg, "pitch_deg": 3.0})
    image, truth = st.frame(0.5)
    found = dlib_face(image)
    assert found is not None, "dlib found no face in the rendered frame"
    err = np.linalg.norm(found - truth.landmarks_px, axis=1)
    assert err.mean() < all_px
    assert err[17:].mean() < inner_px  # brows, nose, eyes, mouth


def test_au4_lowers_the_brows_as_dlib_measures_them(dlib_face):
    """Brow height over the eyes (dlib, on the image) drops with AU4: 0 > 0.5 > 1, by >= 0.04 IOD at 1."""
    heights = []
    for au4 in (0.0, 0.5, 1.0):
        found = dlib_face(_student({"au4": au4}).frame(0.0)[0])
        assert found is not None
        heights.append(_brow_height(found))
    assert heights[0] > heights[1] > heights[2]
    assert heights[0] - heights[2] > 0.04  # truth drop 0.08 IOD; dlib sees 0.045-0.08 near frontal


def test_smile_widens_the_mouth_as_dlib_measures_it(dlib_face):
    """Mouth width over IOD (dlib, on the image) grows by >= 0.05 from smile 0 to smile 1."""
    neutral = dlib_face(_student({"smile": 0.0}).frame(0.0)[0])
    smiling = dlib_face(_student({"smile": 1.0}).frame(0.0)[0])
    assert neutral is not None and smiling is not None
    assert _mouth_width(smiling) - _mouth_width(neutral) > 0.05  # truth +0.12


# --- webcam effects ----------------------------------------------------------------------------


def test_frames_are_deterministic_and_the_noise_is_seeded_with_its_sigma():
    """frame(t) repeats exactly; the noise has the scripted sigma and changes with the seed."""
    clean = _student(camera={"noise_sigma_dn": 0.0}).frame(0.4)[0].astype(float)
    a = _student(camera={"noise_sigma_dn": 3.0}).frame(0.4)[0]
    again = _student(camera={"noise_sigma_dn": 3.0}).frame(0.4)[0]
    other = _student(camera={"noise_sigma_dn": 3.0}, seed=8).frame(0.4)[0]
    np.testing.assert_array_equal(a, again)
    assert not np.array_equal(a, other)
    inner = (a.astype(float) - clean)[20:-20, 20:-20]
    assert 2.7 < inner.std() < 3.3  # sigma 3 DN, rounding adds 1/12 DN^2; saturation is rare here


def test_motion_blur_smooths_a_fast_turning_head():
    """A head turning at 120 deg/s has less Laplacian energy on the face with motion blur than without."""
    keys = ({"yaw_deg": -30.0}, {"t_s": 0.5, "yaw_deg": 30.0})

    def sharpness(blur: bool) -> float:
        st = _student(*keys, camera={"noise_sigma_dn": 0.0, "motion_blur": blur, "exposure_s": 0.033})
        image, truth = st.frame(0.25)
        x0, y0 = truth.landmarks_px.min(0).astype(int)
        x1, y1 = truth.landmarks_px.max(0).astype(int)
        grey = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)
        return float(cv2.Laplacian(grey, cv2.CV_64F).var())

    assert sharpness(True) < 0.6 * sharpness(False)


def test_lighting_gain_and_offset_ramp_between_keyframes():
    """gain 1 -> 0.5 over 2 s: the mean grey level at 1 s is 0.75 of the one at 0 s (+ offset)."""
    st = _student({"gain": 1.0, "offset_dn": 0.0}, {"t_s": 2.0, "gain": 0.5, "offset_dn": 10.0},
                  camera={"noise_sigma_dn": 0.0})
    m0, m1 = st.frame(0.0)[0].astype(float).mean(), st.frame(1.0)[0].astype(float).mean()
    assert m1 == pytest.approx(0.75 * m0 + 5.0, rel=0.01)  # the head moves nowhere: same pixels


# --- scripts -----------------------------------------------------------------------------------


def test_expressions_are_linear_or_steps_as_the_script_says():
    """au4 keys 0 at 0 s and 1 at 2 s: 0.5 at 1 s (linear); 0 until 2 s with "step"."""
    keys = ({"au4": 0.0}, {"t_s": 2.0, "au4": 1.0, "yaw_deg": 10.0})
    linear = _student(*keys)
    step = _student(*keys, expression_interpolation="step")
    assert linear.truth(1.0).au4 == pytest.approx(0.5)
    assert step.truth(1.0).au4 == 0.0 and step.truth(2.0).au4 == 1.0
    assert math.degrees(step.truth(1.0).yaw) == pytest.approx(5.0)  # the pose stays linear


@pytest.mark.parametrize("edit, where", [
    (lambda s: s["keyframe"][0].pop("yaw_deg"), "keyframe[0].yaw_deg: missing"),
    (lambda s: s["keyframe"].append({"t_s": 1.0, "pitch_deg": "ten"}),
     "keyframe[1].pitch_deg: expected a number"),
    (lambda s: s["keyframe"].extend([{"t_s": 1.0, "au4": 1.0}, {"t_s": 1.0, "au4": 0.0}]),
     "keyframe[2].t_s: expected a time after keyframe[1].t_s"),
    (lambda s: s["keyframe"].append({"t_s": 1.0, "yawdeg": 3.0}), "keyframe[1].yawdeg: unknown key"),
    (lambda s: s["keyframe"].append({"t_s": 1.0, "smile": 1.5}),
     "keyframe[1].smile: expected a number in [0.0, 1.0]"),
    (lambda s: s["camera"].update(width_px=641), "camera.width_px: expected an even integer"),
    (lambda s: s.pop("fps"), "fps: missing"),
])
def test_malformed_scripts_are_refused_naming_file_and_keyframe(tmp_path, edit, where):
    """A missing field, a wrong type, non-increasing times, an unknown key: the error names file and key."""
    table = _script()
    edit(table)
    with pytest.raises(LabConfigError) as err:
        parse_student_script(table, file=tmp_path / "bad.toml")
    assert str(tmp_path / "bad.toml") in str(err.value)
    assert where in str(err.value)


def test_a_script_file_that_is_not_toml_is_refused_with_its_name(tmp_path):
    """Invalid TOML: the error names the file."""
    path = tmp_path / "broken.toml"
    path.write_text("duration_s = [\n")
    with pytest.raises(LabConfigError, match="broken.toml: not valid TOML"):
        load_student_script(path)


def test_the_thesis_scenario_follows_section_4_6_2():
    """thesis_4_6_2.toml: at the screen to 70 s, away/up with a false smile, bored, a real smile at 125 s."""
    st = SyntheticStudent.from_script(STUDENTS / "thesis_4_6_2.toml")
    assert st.script.duration_s == pytest.approx(150.0)
    at = {t: st.truth(float(t)) for t in range(150)}
    flow = [at[t] for t in range(70)]
    screen = math.radians(5)  # the webcam is on top of the screen: looking at it is 5 deg nose-down
    assert all(abs(tr.yaw) < math.radians(6) and abs(tr.pitch - screen) < math.radians(6) for tr in flow)
    assert all(tr.smile == 0.0 and tr.au4 == 0.0 for tr in flow)
    false_smile = [at[t] for t in range(81, 86)]
    assert all(tr.smile > 0.5 and tr.pitch < math.radians(-15) for tr in false_smile)  # staring up
    bored = [at[t] for t in range(92, 119)]
    away = [abs(tr.yaw) > math.radians(15) or tr.pitch < math.radians(-10) for tr in bored]
    assert all(away) and all(tr.smile == 0.0 for tr in bored)
    assert at[126].smile == 1.0 and abs(at[126].yaw) < math.radians(5)
    assert all(tr.visible for tr in at.values())


def test_the_confused_students_frown_long_and_short():
    """confused.toml frowns (AU4 > 0.7) >= 35 s at the screen; confused_short.toml 3 s only."""
    for name, lo, hi in (("confused.toml", 35.0, 45.0), ("confused_short.toml", 2.5, 3.5)):
        st = SyntheticStudent.from_script(STUDENTS / name)
        ts = np.arange(0.0, st.script.duration_s, 0.1)
        truths = [st.truth(float(t)) for t in ts]
        frowning = 0.1 * sum(tr.au4 > 0.7 for tr in truths)
        assert lo <= frowning <= hi, name
        assert max(abs(tr.yaw) for tr in truths) < math.radians(8), name
        assert all(tr.smile == 0.0 for tr in truths), name


# --- output ------------------------------------------------------------------------------------


def test_written_video_decodes_to_the_frame_count_and_size_with_its_truth(tmp_path):
    """write(): the MP4 decodes (PyAV) to 30 frames of 320x240 near the rendered ones; the CSV reads back."""
    av = pytest.importorskip("av")
    st = _student({"yaw_deg": -10.0}, {"t_s": 2.0, "yaw_deg": 10.0, "smile": 1.0},
                  camera={"width_px": 320, "height_px": 240, "focal_px": 300.0})
    video, truth_csv = tmp_path / "student.mp4", tmp_path / "student.csv"
    assert st.write(video, truth_csv) == 30
    with av.open(str(video)) as container:
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(video=0)]
    assert len(frames) == 30
    assert frames[0].shape == (240, 320, 3)
    rendered = st.frame(12 / 15.0)[0]
    assert np.abs(frames[12].astype(float) - rendered).mean() < 4.0  # H.264 CRF 18 / mpeg4 8 Mb/s
    rows = read_truth(truth_csv)
    assert len(rows) == 30
    expected = st.truth(12 / 15.0)
    assert rows[12].t == pytest.approx(12 / 15.0)
    np.testing.assert_allclose(rows[12].landmarks_px, expected.landmarks_px, atol=1e-4)  # written to 1e-4 px
    np.testing.assert_allclose(rows[12].head_to_camera, expected.head_to_camera, atol=1e-12)
    assert rows[12].smile == pytest.approx(expected.smile)
