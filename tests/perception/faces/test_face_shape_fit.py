"""Per-person shape adaptation on neutral frames (thesis eq. 4.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.geometry import transform_points
from labdrone.perception.faces.head_pose import HeadPoseEstimator, PoseParams, head_to_camera_from_angles, pose_angles
from labdrone.perception.faces.model import FaceModel
from labdrone.perception.faces.shape_fit import adapt_shape


def _person(model: FaceModel, rng: np.random.Generator) -> FaceModel:
    """A person: the model with shape parameters drawn from its prior."""
    return model.adapted(rng.normal(0.0, 1.0, len(model.shape_sigma)) * model.shape_sigma)


def _neutral_frames(person: FaceModel, webcam, rng, n: int = 8) -> np.ndarray:
    """(n, 68, 2) landmarks of ``person`` facing the camera (small roll, moving a little), 1 px noise."""
    out = np.full((n, 68, 2), 300.0)
    for i in range(n):
        t = [rng.normal(0, 0.05), rng.normal(0, 0.03), 0.7 + rng.normal(0, 0.05)]
        h2c = head_to_camera_from_angles(0.0, 0.0, rng.normal(0, 0.05), t)
        out[i, person.landmark_indices] = webcam.project(transform_points(h2c, person.points)) + rng.normal(0, 1, (person.n_points, 2))
    return out


def _pose_errors(model: FaceModel, person: FaceModel, webcam, rng, n: int = 150) -> np.ndarray:
    """Mean |yaw, pitch, roll| error (deg) of ``model`` on views of ``person`` with 1 px noise."""
    est = HeadPoseEstimator(model, webcam, params=PoseParams(track=False))
    errs = []
    for _ in range(n):
        ang = np.radians(rng.uniform([-40, -25, -15], [40, 25, 15]))
        h2c = head_to_camera_from_angles(*ang, [0.03, 0.02, rng.uniform(0.5, 1.0)])
        lm = np.full((68, 2), 300.0)
        lm[person.landmark_indices] = webcam.project(transform_points(h2c, person.points)) + rng.normal(0, 1, (person.n_points, 2))
        pose = est.estimate(lm)
        errs.append(np.degrees(np.abs(np.array(pose_angles(pose.head_to_camera)) - ang)))
    return np.mean(errs, axis=0)


@pytest.mark.parametrize("make", [FaceModel.mean68, FaceModel.candide3])
def test_adaptation_explains_the_person_and_improves_the_pose(make, webcam):
    """A person drawn from the model's shape prior, seen facing the camera in 8 frames: the frontal
    reprojection RMS drops to the noise level (sqrt(2) px for 1 px per axis; generic 3.5-9 px) and
    the pose errors on other views drop below 1 deg (generic: 1-7 deg)."""
    rng = np.random.default_rng(21)
    model = make()
    person = _person(model, rng)
    fit = adapt_shape(model, _neutral_frames(person, webcam, rng), webcam)
    assert fit.rms_adapted_px < 1.6 < 3.0 < fit.rms_frontal_generic_px
    np.testing.assert_allclose(fit.model.points, model.adapted(fit.tau).points, atol=1e-15)
    e_generic = _pose_errors(model, person, webcam, np.random.default_rng(5))
    e_adapted = _pose_errors(fit.model, person, webcam, np.random.default_rng(5))
    assert np.all(e_adapted < 1.0)
    assert e_adapted[0] + e_adapted[1] < 0.7 * (e_generic[0] + e_generic[1])


def test_mean68_adaptation_recovers_the_shape(webcam):
    """With the mean model's similarity-free in-plane modes the person's shape is identifiable from
    frontal views: recovered within 0.6 mm RMS (measured 0.52; generic 3.7 mm). CANDIDE's shape
    units are not (some trade with the distance), so only its reprojection and pose are tested."""
    rng = np.random.default_rng(21)
    model = FaceModel.mean68()
    person = _person(model, rng)
    fit = adapt_shape(model, _neutral_frames(person, webcam, rng), webcam)
    before = np.sqrt(np.mean(np.sum((person.points - model.points) ** 2, axis=1)))
    after = np.sqrt(np.mean(np.sum((person.points - fit.model.points) ** 2, axis=1)))
    assert after < 0.0006 < 0.003 < before


def test_adaptation_makes_the_neutral_head_the_zero_of_pitch(webcam, synth):
    """Neutral frames are taken as facing the camera (eq. 4.3's known frontal pose): they read
    pitch 0 with the adapted model. A neutral head really pitched 5 deg is absorbed into the shape,
    at a cost: later +-20 deg nods read within 3 deg of +-20 (measured 2.5; 15 deg gives 7-9)."""
    rng = np.random.default_rng(8)
    for p0, tol in ((0.0, 0.3), (5.0, 3.0)):
        frames = [synth.landmarks_at(0.0, math.radians(p0), 0.0, [0.0, 0.0, 0.7], webcam, rng=rng, sigma_px=0.3)
                  for _ in range(6)]
        fit = adapt_shape(FaceModel.mean68(), frames, webcam)
        est = HeadPoseEstimator(fit.model, webcam, params=PoseParams(track=False))
        assert abs(math.degrees(est.estimate(frames[0]).pitch)) < 0.5
        for nod in (-20.0, 20.0):
            lm = synth.landmarks_at(0.0, math.radians(p0 + nod), 0.0, [0.0, 0.0, 0.7], webcam)
            assert math.degrees(est.estimate(lm).pitch) == pytest.approx(nod, abs=tol)


def test_adaptation_rejects_bad_landmarks(webcam):
    """Wrong shapes, non-finite values and frames without any plausible pose raise ValueError."""
    with pytest.raises(ValueError, match=r"\(F, 68, 2\)"):
        adapt_shape(FaceModel.mean68(), np.zeros((3, 51, 2)), webcam)
    with pytest.raises(ValueError, match=r"\(F, 68, 2\)"):
        adapt_shape(FaceModel.mean68(), np.full((68, 2), np.nan), webcam)
    scrambled = np.random.default_rng(0).uniform(0, 640, (2, 68, 2))
    with pytest.raises(ValueError, match="none of the 2 frames has a plausible head pose"):
        adapt_shape(FaceModel.mean68(), scrambled, webcam)
