"""Fixtures of the face tests: a 640x480 webcam (f = 600 px), the dlib models loaded once, the
astronaut image of scikit-image (a real face, shipped with the package), and synthetic landmarks:
the 3D mean model (or a person built from it) projected at a known pose.
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from skimage.data import astronaut

from labdrone.geometry import transform_points
from labdrone.perception.camera import CameraModel
from labdrone.perception.faces.detector import FaceDetector
from labdrone.perception.faces.head_pose import head_to_camera_from_angles
from labdrone.perception.faces.landmarks import LandmarkPredictor
from labdrone.perception.faces.model import load_mean68


def mean68_head() -> np.ndarray:
    """(68, 3) mean landmarks (m) in the head frame (origin between the outer eye corners)."""
    m = np.array(load_mean68())
    return m - 0.5 * (m[36] + m[45])


def project(points_h: np.ndarray, head_to_camera: np.ndarray, camera: CameraModel, *,
            rng: np.random.Generator | None = None, sigma_px: float = 0.0) -> np.ndarray:
    """Pixels (N, 2) of head-frame points at a pose, plus Gaussian noise of ``sigma_px``."""
    px = camera.project(transform_points(head_to_camera, points_h))
    if rng is not None and sigma_px > 0.0:
        px = px + rng.normal(0.0, sigma_px, px.shape)
    return px


def landmarks_at(yaw: float, pitch: float, roll: float, translation, camera: CameraModel, *,
                 shape: np.ndarray | None = None, rng: np.random.Generator | None = None,
                 sigma_px: float = 0.0) -> np.ndarray:
    """(68, 2) landmarks of ``shape`` (default the mean model) at the pose (rad, m)."""
    pts = mean68_head() if shape is None else shape
    return project(pts, head_to_camera_from_angles(yaw, pitch, roll, translation), camera, rng=rng, sigma_px=sigma_px)


@pytest.fixture
def webcam() -> CameraModel:
    """A 640x480 pinhole webcam, f = 600 px (about 56 degrees horizontal field of view)."""
    return CameraModel(640, 480, 600.0, 600.0, 319.5, 239.5, name="webcam")


@pytest.fixture(scope="session")
def predictor() -> LandmarkPredictor:
    return LandmarkPredictor()


@pytest.fixture(scope="session")
def detector() -> FaceDetector:
    return FaceDetector()


@pytest.fixture(scope="session")
def astronaut_bgr() -> np.ndarray:
    """scikit-image's astronaut (512x512, one smiling face about 87 px wide), as BGR."""
    return cv2.cvtColor(astronaut(), cv2.COLOR_RGB2BGR)


@pytest.fixture
def synth() -> SimpleNamespace:
    """The helpers of this module (conftest cannot be imported under --import-mode=importlib)."""
    return SimpleNamespace(mean68_head=mean68_head, project=project, landmarks_at=landmarks_at)
