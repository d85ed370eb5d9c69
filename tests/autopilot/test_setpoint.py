"""Landmark-relative setpoints against hand-computed geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.autopilot import Setpoint, fronto_parallel_camera_to_object, landmark_setpoint
from labdrone.geometry import (
    BOTTOM_CAMERA_TO_BODY_ROTATION,
    FRONT_CAMERA_TO_BODY_ROTATION,
    camera_to_body,
    euler_to_matrix,
    make_transform,
    rot_z,
    transform_points,
)

FRONT = camera_to_body(FRONT_CAMERA_TO_BODY_ROTATION, np.array([0.2, 0.0, 0.0]))
BOTTOM = camera_to_body(BOTTOM_CAMERA_TO_BODY_ROTATION, np.zeros(3))
TOL = 1e-9  # pure rigid-transform arithmetic


def panel_to_world(axes_world: tuple, centre: tuple) -> np.ndarray:
    """object_to_world from the panel's x (right), y (down), z (into it) axes in the world."""
    return make_transform(np.column_stack(axes_world).astype(float), np.array(centre, dtype=float))


def test_standoff_in_front_of_a_panel_facing_minus_x():
    """Panel at (3, 1, 1.5) seen looking along +x: 1 m stand-off puts the body at (1.8, 1, 1.5), yaw 0."""
    # looking along +x: right = -y, down = -z, into the panel = +x
    obj = panel_to_world(((0, -1, 0), (0, 0, -1), (1, 0, 0)), (3.0, 1.0, 1.5))
    result = landmark_setpoint(obj, fronto_parallel_camera_to_object(1.0), FRONT)
    sp = result.setpoint
    assert (sp.x, sp.y, sp.z) == pytest.approx((1.8, 1.0, 1.5), abs=TOL)
    assert sp.yaw == pytest.approx(0.0, abs=TOL)
    assert result.dropped_tilt == pytest.approx(0.0, abs=1e-7)
    assert result.camera_to_world[:3, 3] == pytest.approx([2.0, 1.0, 1.5], abs=TOL)


def test_standoff_in_front_of_a_panel_on_the_left_wall():
    """Panel at (1, 3, 1.2) seen looking along +y: 1.5 m stand-off gives body (1, 1.3, 1.2), yaw 90 deg."""
    # looking along +y the viewer's right is +x; down = -z; into the panel = +y
    obj = panel_to_world(((1, 0, 0), (0, 0, -1), (0, 1, 0)), (1.0, 3.0, 1.2))
    sp = landmark_setpoint(obj, fronto_parallel_camera_to_object(1.5), FRONT).setpoint
    assert (sp.x, sp.y, sp.z) == pytest.approx((1.0, 1.3, 1.2), abs=TOL)
    assert sp.yaw == pytest.approx(math.pi / 2, abs=TOL)


def test_offset_right_and_down_moves_the_camera_in_the_panel_axes():
    """right=0.3, down=0.1 in front of the +x-facing panel: camera 0.3 m to world -y, 0.1 m lower."""
    obj = panel_to_world(((0, -1, 0), (0, 0, -1), (1, 0, 0)), (3.0, 1.0, 1.5))
    sp = landmark_setpoint(obj, fronto_parallel_camera_to_object(1.0, right=0.3, down=0.1), FRONT).setpoint
    assert (sp.x, sp.y, sp.z) == pytest.approx((1.8, 0.7, 1.4), abs=TOL)


def test_panel_centre_projects_on_the_optical_axis():
    """At the setpoint pose the panel centre lies on the front camera's optical axis at the stand-off."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        yaw = rng.uniform(-math.pi, math.pi)
        into = rot_z(yaw) @ np.array([1.0, 0.0, 0.0])
        right = rot_z(yaw) @ np.array([0.0, -1.0, 0.0])
        obj = panel_to_world((right, (0, 0, -1), into), tuple(rng.uniform(-3, 3, size=3)))
        d = rng.uniform(0.5, 3.0)
        sp = landmark_setpoint(obj, fronto_parallel_camera_to_object(d), FRONT).setpoint
        body_to_world = sp.body_to_world()
        camera_to_world = body_to_world @ FRONT
        centre_cam = transform_points(np.linalg.inv(camera_to_world), obj[:3, 3])
        assert centre_cam == pytest.approx([0.0, 0.0, d], abs=1e-9)
        assert sp.yaw == pytest.approx(yaw, abs=1e-9)


def test_bottom_camera_above_the_landing_pad():
    """Pad at (0.5, -0.2, 0) lying face up: 1 m over it with the bottom camera puts the body at z=1, centred."""
    # pad picture: x right, y down (towards the viewer's feet), z into the floor = world -z.
    # With the picture's top towards world +x: right = -y, down = -x.
    obj = panel_to_world(((0, -1, 0), (-1, 0, 0), (0, 0, -1)), (0.5, -0.2, 0.0))
    sp = landmark_setpoint(obj, fronto_parallel_camera_to_object(1.0), BOTTOM).setpoint
    assert (sp.x, sp.y, sp.z) == pytest.approx((0.5, -0.2, 1.0), abs=TOL)
    assert sp.yaw == pytest.approx(0.0, abs=TOL)  # body x = the picture's "up" = world +x
    turned = landmark_setpoint(obj, fronto_parallel_camera_to_object(1.0, roll_about_axis=math.pi / 2), BOTTOM)
    # +90 deg about the optical axis, which points down: clockwise seen from above, yaw -90 deg
    assert turned.setpoint.yaw == pytest.approx(-math.pi / 2, abs=TOL)
    assert (turned.setpoint.x, turned.setpoint.y) == pytest.approx((0.5, -0.2), abs=TOL)


def test_face_frame_with_z_towards_the_viewer():
    """A head frame (x right, y up, z out of the face) at (3, 0, 1.6) looking along -x: 1.2 m in front
    puts the front camera at (1.8, 0, 1.6) and the body 0.2 m behind it, yaw 0."""
    face = panel_to_world(((0, -1, 0), (0, 0, 1), (-1, 0, 0)), (3.0, 0.0, 1.6))
    view = fronto_parallel_camera_to_object(1.2, down=0.1, z_towards_viewer=True)
    result = landmark_setpoint(face, view, FRONT)
    assert result.camera_to_world[:3, 3] == pytest.approx([1.8, 0.0, 1.5], abs=TOL)
    assert (result.setpoint.x, result.setpoint.y, result.setpoint.z) == pytest.approx((1.6, 0.0, 1.5), abs=TOL)
    assert result.setpoint.yaw == pytest.approx(0.0, abs=TOL) and result.dropped_tilt < 1e-7


def test_tilted_panel_drops_only_the_tilt():
    """A panel tilted back 10 deg: camera centre kept exactly, level body, 10 deg of tilt reported."""
    tilt = math.radians(10.0)
    base = np.column_stack(((0, -1, 0), (0, 0, -1), (1, 0, 0))).astype(float)
    rotation = euler_to_matrix(0.0, -tilt, 0.0) @ base  # pitch the panel about world y
    obj = make_transform(rotation, np.array([3.0, 0.0, 1.5]))
    result = landmark_setpoint(obj, fronto_parallel_camera_to_object(1.0), FRONT)
    desired_cam_centre = transform_points(obj, np.array([0.0, 0.0, -1.0]))
    assert result.camera_to_world[:3, 3] == pytest.approx(desired_cam_centre, abs=TOL)
    assert result.dropped_tilt == pytest.approx(tilt, abs=1e-9)
    assert result.setpoint.yaw == pytest.approx(0.0, abs=TOL)


def test_impossible_views_are_rejected():
    """A front camera asked to look straight down, or a non-rigid transform, raises ValueError."""
    floor = panel_to_world(((0, -1, 0), (-1, 0, 0), (0, 0, -1)), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="roll/pitch|vertical"):
        landmark_setpoint(floor, fronto_parallel_camera_to_object(1.0), FRONT)
    with pytest.raises(ValueError, match="orthonormal"):
        landmark_setpoint(np.diag([2.0, 1.0, 1.0, 1.0]), fronto_parallel_camera_to_object(1.0), FRONT)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        landmark_setpoint(np.eye(3), fronto_parallel_camera_to_object(1.0), FRONT)
    with pytest.raises(ValueError, match="distance"):
        fronto_parallel_camera_to_object(-1.0)


def test_setpoint_wraps_yaw():
    """Setpoint yaw 190 deg is stored as -170 deg."""
    assert Setpoint(0.0, 0.0, 1.0, math.radians(190.0)).yaw == pytest.approx(math.radians(-170.0), abs=1e-12)
