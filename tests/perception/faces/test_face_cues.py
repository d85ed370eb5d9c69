"""Facial cues at the landmark level: frontalisation, AU4 and smile against a neutral baseline,
hysteresis, head speed (the image-level tests with an animated face come with the simulator)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labdrone.geometry import make_transform, rot_y, rot_z
from labdrone.perception.faces.cues import (
    HeadMotion,
    HysteresisEvent,
    expression_measures,
    frontalise,
)
from labdrone.perception.faces.head_pose import HeadPose, HeadPoseEstimator, PoseMethod, head_to_camera_from_angles
from labdrone.perception.faces.model import FaceModel
from labdrone.perception.faces.pipeline import FacePipeline, FacePipelineParams

FPS = 30.0


def _person(synth, rng) -> np.ndarray:
    """(68, 3) landmarks of a person: the mean model with a random in-plane shape (prior 3 mm)."""
    model = FaceModel.mean68()
    shape = synth.mean68_head().copy()
    shape[model.landmark_indices] = model.adapted(rng.normal(0, 1, len(model.shape_sigma)) * model.shape_sigma).points
    return shape


def _au4(shape: np.ndarray, amount_m: float = 0.004) -> np.ndarray:
    """Brows lowered by ``amount_m`` (all 10 points), inner ends drawn 2 mm towards each other."""
    s = shape.copy()
    s[17:27, 1] += amount_m
    s[21, 0] += 0.002
    s[22, 0] -= 0.002
    return s


def _smile(shape: np.ndarray) -> np.ndarray:
    """Lip corners 4 mm outwards and 3 mm up, the lips around them following by half."""
    s = shape.copy()
    s[48] += [-0.004, -0.003, 0.0]
    s[54] += [0.004, -0.003, 0.0]
    for i, side in ((49, -1), (59, -1), (60, -1), (53, 1), (55, 1), (64, 1)):
        s[i] += [side * 0.002, -0.0015, 0.0]
    return s


def _head_pose(t: float) -> tuple[float, float, float, np.ndarray]:
    """A student swaying slowly: +-8 deg yaw, +-5 deg pitch, +-3 cm, at 0.6 m."""
    return (math.radians(8) * math.sin(0.9 * t), math.radians(5) * math.sin(0.6 * t + 1.0),
            math.radians(2) * math.sin(0.4 * t), np.array([0.03 * math.sin(0.5 * t), 0.02 * math.sin(0.7 * t), 0.6]))


def _run(pipe: FacePipeline, webcam, synth, shape_at, t_end: float, rng, sigma_px: float = 1.0):
    out = []
    for k in range(int(t_end * FPS)):
        t = k / FPS
        yaw, pitch, roll, tr = _head_pose(t)
        lm = synth.landmarks_at(yaw, pitch, roll, tr, webcam, shape=shape_at(t), rng=rng, sigma_px=sigma_px)
        out.append(pipe.process_landmarks(lm, t))
    return out


@pytest.fixture
def pipeline(webcam, predictor, detector) -> FacePipeline:
    return FacePipeline(webcam, params=FacePipelineParams(baseline_s=3.0), predictor=predictor, detector=detector)


def test_neutral_noise_then_au4_then_smile(pipeline, webcam, synth):
    """3 s baseline, 10 s neutral (1 px noise, head swaying): no event; brows 4 mm down at 13 s:
    AU4 within 0.5 s and no smile; mouth corners out and up at 17 s: smile within 0.5 s and no AU4."""
    rng = np.random.default_rng(12)
    person = _person(synth, rng)
    lowered, smiling = _au4(person), _smile(person)

    def shape_at(t: float) -> np.ndarray:
        return lowered if 13.0 <= t < 15.0 else smiling if 17.0 <= t < 19.0 else person

    cues = _run(pipeline, webcam, synth, shape_at, 21.0, rng)
    assert all(c.face_found and c.pose is not None for c in cues)
    ready = [c.t for c in cues if c.baseline_ready]
    assert ready and ready[0] == pytest.approx(3.0, abs=0.05)
    assert pipeline.shape_fit is not None and pipeline.model.is_adapted
    neutral = [c for c in cues if 3.0 <= c.t < 13.0]
    assert not any(c.au4 or c.smile for c in neutral)
    au4_on = [c.t for c in cues if c.au4]
    smile_on = [c.t for c in cues if c.smile]
    assert au4_on and 13.0 <= au4_on[0] <= 13.5
    assert smile_on and 17.0 <= smile_on[0] <= 17.5
    assert not any(c.smile for c in cues if c.t < 17.0)
    assert not any(c.au4 for c in cues if c.t >= 16.0)
    scored = [c for c in neutral if c.t >= 3.1]  # the frame that completes the baseline is not scored
    assert math.isnan(neutral[0].au4_score) and all(math.isfinite(c.au4_score) for c in scored)
    print(f"\nneutral |AU4| max {max(abs(c.au4_score) for c in scored):.4f}, |smile| max "
          f"{max(abs(c.smile_score) for c in scored):.4f}; AU4 held {min(c.au4_score for c in cues if 13.5 <= c.t < 15.0):.4f}, "
          f"smile held {min(c.smile_score for c in cues if 17.5 <= c.t < 19.0):.4f}; onsets {au4_on[0]:.2f}, {smile_on[0]:.2f} s")
    assert max(c.au4_score for c in scored) < 0.5 * min(c.au4_score for c in cues if 13.5 <= c.t < 15.0)


def test_big_head_turns_in_a_neutral_face_give_no_event(pipeline, webcam, synth):
    """After the baseline, the neutral head nods to +-20 deg and turns to +-35 deg over 8 s: brow and
    mouth measures are frontalised, so neither AU4 nor smile fires (1 px noise)."""
    rng = np.random.default_rng(3)
    person = _person(synth, rng)
    for k in range(int(11 * FPS)):
        t = k / FPS
        s = max(0.0, t - 3.0)
        yaw = math.radians(35) * math.sin(0.8 * s)
        pitch = math.radians(20) * math.sin(1.1 * s)
        lm = synth.landmarks_at(yaw, pitch, 0.0, [0.0, 0.0, 0.65], webcam, shape=person, rng=rng, sigma_px=1.0)
        c = pipeline.process_landmarks(lm, t)
        assert not (c.au4 or c.smile), f"event at {t:.2f} s: au4 {c.au4_score:.3f} smile {c.smile_score:.3f}"
    assert pipeline.baseline_ready


def test_frontalised_measures_do_not_depend_on_the_head_pose(webcam, synth):
    """The same face at pitch 0, pitch 20 deg and yaw 30 deg: frontalised brow height, mouth width
    and corner height agree within 0.003 inter-ocular distances (0.3 mm), while the raw image ratio
    of brow height to eye distance moves by more than 0.02 (near the AU4 onset threshold, 0.025)."""
    shape = synth.mean68_head()
    est = HeadPoseEstimator(FaceModel.mean68(), webcam)
    m, raw = [], []
    for yaw, pitch in ((0.0, 0.0), (0.0, 20.0), (30.0, 0.0)):
        lm = synth.landmarks_at(math.radians(yaw), math.radians(pitch), 0.0, [0.02, 0.0, 0.6], webcam, shape=shape)
        est.reset()
        pose = est.estimate(lm)
        m.append(expression_measures(frontalise(lm, pose, webcam)))
        raw.append((np.mean(lm[[36, 39, 42, 45], 1]) - np.mean(lm[17:27, 1])) / np.linalg.norm(lm[45] - lm[36]))
    for a in m[1:]:
        for key in ("brow_height", "inner_brow", "mouth_width", "corner_height"):
            assert getattr(a, key) == pytest.approx(getattr(m[0], key), abs=0.003), key
        assert a.interocular_m == pytest.approx(0.0912, rel=0.01)
    assert abs(raw[1] - raw[0]) > 0.02 and abs(raw[2] - raw[0]) > 0.02


def test_hysteresis_needs_a_minimum_duration_and_switches_off_below_half():
    """A 0.1 s pulse of 2.2 keeps the 0.2 s average above 1 for 0.02 s only: no event (minimum
    duration 0.15 s); a step fires within window + minimum duration, with the onset when the average
    crossed; the event stays on above `off` (0.7 > 0.5) and ends when the average falls below it."""
    ev = HysteresisEvent(on=1.0, off=0.5, min_duration_s=0.15, window_s=0.2)
    t = np.arange(0, 6, 1 / FPS)
    value = np.where((t >= 1.0) & (t < 1.1), 2.2, 0.0)
    value = np.where((t >= 2.0) & (t < 4.0), 2.0, value)
    value = np.where((t >= 4.0) & (t < 5.0), 0.7, value)
    states = np.array([ev.update(float(ti), float(v)) for ti, v in zip(t, value)])
    assert not states[t < 2.0].any()
    first = t[states][0]
    assert 2.0 < first <= 2.0 + 0.2 + 0.15 + 1e-9
    assert 2.0 <= ev.onset_t <= first - 0.15 + 1e-9
    assert states[(t >= first) & (t < 5.0)].all()
    assert not states[t >= 5.4].any()
    long_pulse = HysteresisEvent(on=1.0, off=0.5, min_duration_s=0.15, window_s=0.2)
    assert any(long_pulse.update(float(ti), 2.2 if 1.0 <= ti < 1.3 else 0.0) for ti in t[t < 2.0])


def test_a_long_gap_resets_an_event():
    """Scores missing for longer than max_gap_s (no face) reset the event; a short gap does not."""
    ev = HysteresisEvent(on=1.0, off=0.5, min_duration_s=0.1, window_s=0.1, max_gap_s=0.5)
    for k in range(30):
        ev.update(k / FPS, 2.0)
    assert ev.active
    ev.update(1.1, None)
    assert ev.update(1.2, 2.0)  # 0.23 s gap
    assert not ev.update(2.0, 2.0)  # 0.8 s gap: restarted, needs the minimum duration again


def _pose_at(h2c: np.ndarray) -> HeadPose:
    return HeadPose(h2c, 0.0, 0.0, 0.0, 0.0, PoseMethod.LM, 51)


def test_head_speed_of_a_constant_motion_is_exact():
    """Translating at (0.1, -0.05, 0.02) m/s while turning at 0.5 rad/s about a tilted axis: the
    window regressions give |v| and |w| to 1e-6 (exact for a constant motion)."""
    motion = HeadMotion(window_s=0.3)
    v = np.array([0.1, -0.05, 0.02])
    axis = rot_z(0.3) @ rot_y(0.4) @ np.array([0.0, 0.0, 1.0])
    for k in range(20):
        t = k / FPS
        r = cv2.Rodrigues((axis * 0.5 * t).reshape(3, 1))[0]
        vt, vr = motion.update(t, _pose_at(make_transform(r, np.array([0.0, 0.0, 0.7]) + v * t)))
    assert vt == pytest.approx(float(np.linalg.norm(v)), abs=1e-6)
    assert vr == pytest.approx(0.5, abs=1e-6)
    assert math.isnan(motion.update(1.0, None)[0])
    assert math.isnan(motion.update(1.1, _pose_at(head_to_camera_from_angles(0, 0, 0, [0, 0, 0.7])))[1])


def test_process_landmarks_validates_its_input(pipeline):
    """None is a frame without a face (a result); a wrong shape or a time going back raises."""
    c = pipeline.process_landmarks(None, 0.0)
    assert not c.face_found and "no face" in c.reason and c.pose is None
    with pytest.raises(ValueError, match=r"\(68, 2\)"):
        pipeline.process_landmarks(np.zeros((51, 2)), 0.1)
    with pytest.raises(ValueError, match="must be finite and not decrease"):
        pipeline.process_landmarks(None, 0.05)
