"""CameraModel: intrinsics, projection, undistortion, configuration."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from labdrone.lab import load_lab, default_lab_path
from labdrone.perception.camera import CameraModel, check_finite, check_positive


def test_front_default_is_the_ardrone2_calibration():
    """The default front camera carries ardrone_autonomy's 640x360 calibration."""
    cam = CameraModel.ardrone2_front()
    assert (cam.width, cam.height) == (640, 360)
    np.testing.assert_allclose(cam.K, [[569.883, 0, 331.403], [0, 568.007, 135.879], [0, 0, 1]])
    np.testing.assert_allclose(cam.distortion, [-0.52663, 0.27436, 0.021143, -0.0063942, 0.0])
    np.testing.assert_allclose(cam.K @ cam.K_inv, np.eye(3), atol=1e-12)


def test_projection_of_a_pinhole_matches_the_closed_form():
    """Without distortion a point (x, y, z) projects to (fx x / z + cx, fy y / z + cy)."""
    cam = CameraModel.ardrone2_front().without_distortion()
    p = np.array([[0.1, -0.2, 2.0], [0.0, 0.0, 1.0]])
    expected = np.column_stack([cam.fx * p[:, 0] / p[:, 2] + cam.cx, cam.fy * p[:, 1] / p[:, 2] + cam.cy])
    np.testing.assert_allclose(cam.project(p), expected, atol=1e-12)


def test_undistort_inverts_distort_over_the_image():
    """undistort_points(distort_points(p)) == p to 1e-3 px over the AR.Drone's fisheye-like lens."""
    cam = CameraModel.ardrone2_front()
    u, v = np.meshgrid(np.linspace(60, 580, 9), np.linspace(40, 320, 7))
    ideal = np.column_stack([u.ravel(), v.ravel()])
    observed = cam.distort_points(ideal)
    assert np.abs(observed - ideal).max() > 5.0  # the lens really distorts (tens of px at the edges)
    np.testing.assert_allclose(cam.undistort_points(observed), ideal, atol=1e-3)  # iterative solver


def test_from_config_reads_the_lab_cameras():
    """from_config takes labdrone.lab.CameraConfig (front and bottom of the default lab)."""
    lab = load_lab(default_lab_path())
    front = CameraModel.from_config(lab.front_camera)
    bottom = CameraModel.from_config(lab.bottom_camera)
    np.testing.assert_allclose(front.K, lab.front_camera.K)
    np.testing.assert_allclose(front.distortion, lab.front_camera.dist_coeffs)
    assert (bottom.width, bottom.height, bottom.name) == (320, 240, "bottom")


def test_invalid_intrinsics_are_refused_with_the_field_named():
    """A non-positive focal length or a wrong distortion length raises ValueError naming the field."""
    with pytest.raises(ValueError, match="fx"):
        CameraModel(640, 360, -1.0, 500.0, 320.0, 180.0)
    with pytest.raises(ValueError, match="distortion"):
        CameraModel(640, 360, 500.0, 500.0, 320.0, 180.0, np.zeros(4))
    with pytest.raises(ValueError, match="z > 0"):
        CameraModel.ardrone2_front().project([0.0, 0.0, -1.0])


def test_from_config_decides_distortion_per_camera():
    """images_are_pinhole: False keeps the calibration, True drops it, None follows each camera's render_distortion."""
    lab = load_lab(default_lab_path())
    front = dataclasses.replace(lab.front_camera, render_distortion=True)
    bottom = dataclasses.replace(lab.bottom_camera, distortion=(0.1, -0.05, 0.0, 0.0, 0.0), render_distortion=False)
    np.testing.assert_allclose(CameraModel.from_config(front).distortion, front.dist_coeffs)  # default: real camera
    assert not CameraModel.from_config(front, images_are_pinhole=True).has_distortion
    np.testing.assert_allclose(CameraModel.from_config(front, images_are_pinhole=None).distortion, front.dist_coeffs)
    assert not CameraModel.from_config(bottom, images_are_pinhole=None).has_distortion
    np.testing.assert_allclose(CameraModel.from_config(bottom, images_are_pinhole=False).distortion, bottom.dist_coeffs)
    with pytest.raises(ValueError, match="render_distortion"):
        CameraModel.from_config(SimpleNamespace(width=4, height=4, fx=1, fy=1, cx=2, cy=2), images_are_pinhole=None)


def test_finite_and_positive_checks_name_the_value():
    """check_finite / check_positive convert, and refuse NaN, inf, non-numbers and (positive) zero with the name."""
    assert check_finite("a", "1.5") == 1.5 and check_positive("b", 2) == 2.0
    for bad in (math.nan, math.inf, "x", None):
        with pytest.raises(ValueError, match="^a must be a finite number"):
            check_finite("a", bad)
    with pytest.raises(ValueError, match="^b must be a finite positive"):
        check_positive("b", 0.0)
    with pytest.raises(ValueError, match="CameraModel.cx"):
        CameraModel(640, 360, 500.0, 500.0, math.nan, 180.0)
    with pytest.raises(ValueError, match="CameraModel.width"):
        CameraModel(640.5, 360, 500.0, 500.0, 320.0, 180.0)


def test_rolling_shutter_map_matches_the_simulator_pipeline():
    """The tracker's rolling-shutter map equals the simulator camera pipeline's shear for the same rates."""
    from labdrone.drone.sim.camera import CameraPipeline
    from labdrone.drone.sim.config import VideoConfig
    from labdrone.drone.sim.render import Renderer

    lab = load_lab(default_lab_path())
    video = VideoConfig(rolling_shutter_s=0.03)
    pipe = CameraPipeline(lab.front_camera, video, Renderer(lab), np.random.default_rng(0))
    cam = CameraModel.from_config(lab.front_camera, images_are_pinhole=True)
    for omega in ([0.0, 0.44, 0.0], [0.3, -0.2, 0.1], [-0.5, 0.0, 0.0]):
        np.testing.assert_allclose(cam.rolling_shutter_map(omega, 0.03)[:2], pipe.rolling_shutter_affine(np.array(omega)),
                                   atol=1e-12)
    np.testing.assert_allclose(cam.rolling_shutter_map([0.0, 0.0, 0.0], 0.03), np.eye(3))
    with pytest.raises(ValueError, match="omega_camera"):
        cam.rolling_shutter_map([math.nan, 0.0, 0.0], 0.03)
