"""The simulated teacher: a life-size portrait with a textured 3D head the face pipeline finds and
poses from the AR.Drone 2.0 front camera at the teacher call's distances (truth: the portrait's
head frame, `TeacherConfig.face_to_world`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.drone.sim.render import Renderer
from labdrone.geometry import invert_transform, make_transform, rot_y
from labdrone.lab import default_lab_path, load_lab
from labdrone.perception import CameraModel
from labdrone.perception.faces import pose_angles
from labdrone.perception.faces.teacher_face import TeacherFaceTracker


@pytest.fixture(scope="module")
def scene():
    lab = load_lab(default_lab_path())
    renderer = Renderer(lab)
    camera = CameraModel.from_config(lab.front_camera, images_are_pinhole=None)
    return lab, renderer, TeacherFaceTracker(camera)


def _view(distance: float, around_deg: float) -> np.ndarray:
    """camera_to_head of a camera ``distance`` m from the head origin, ``around_deg`` round it
    (about the head's vertical), looking at it."""
    r = rot_y(math.radians(around_deg))
    return make_transform(r, r @ np.array([0.0, 0.0, -distance]))


@pytest.mark.parametrize("distance", [1.0, 1.2, 1.5])
@pytest.mark.parametrize("around_deg", [-20.0, 0.0, 20.0, 30.0])
def test_the_head_is_found_and_posed(scene, distance, around_deg):
    """Detected and posed from 1-1.5 m and up to 30 deg off its axis: the head origin within 6 %
    of the distance of the truth (the depth of a 9 cm face at 1.5 m is the weak direction), the yaw relative to the line of sight within 8 deg of the truth's (the mean
    face model fitted to this face: its yaw reads ~15 % short), the face ~70 px wide at 1.2 m."""
    lab, renderer, tracker = scene
    h2w = lab.teacher.face_to_world(0.0)
    c2h = _view(distance, around_deg)
    image = renderer.render("front", h2w @ c2h)
    tracker.reset()
    fix = tracker.process(image)
    fix = tracker.process(image)  # tracked: LM from the first frame's pose
    assert fix.found, fix.reason
    true_h2c = invert_transform(c2h)
    assert np.linalg.norm(fix.head_to_camera[:3, 3] - true_h2c[:3, 3]) < 0.06 * distance
    assert math.degrees(abs(fix.pose.yaw - pose_angles(true_h2c)[0])) < 8.0
    if distance == 1.2 and around_deg == 0.0:
        assert 60.0 <= fix.box.width <= 95.0
    sd = np.sqrt(np.diag(fix.covariance))
    assert 0.005 < sd[2] < 0.08 and math.radians(0.3) < sd[5] < math.radians(5.0)


def test_a_turned_head_is_seen_turned_a_flat_portrait_would_not_be(scene):
    """The 3D head shows its turn: 30 deg round it the estimated yaw is over 20 deg (a planar
    photograph reads ~1-3 deg: its foreshortening is below a pixel)."""
    lab, renderer, tracker = scene
    image = renderer.render("front", lab.teacher.face_to_world(0.0) @ _view(1.2, 30.0))
    tracker.reset()
    tracker.process(image)
    fix = tracker.process(image)
    assert fix.found and math.degrees(fix.pose.yaw) > 20.0


def test_the_head_is_not_drawn_from_behind_or_when_absent(scene):
    """From behind the portrait the head is culled (the image has no face); a lab with
    present = false has neither portrait nor head."""
    lab, renderer, tracker = scene
    behind = lab.teacher.face_to_world(0.0) @ make_transform(rot_y(math.pi), np.array([0.0, 0.0, 1.2]))
    head = renderer.teacher_head
    image = np.zeros((lab.front_camera.height, lab.front_camera.width), np.uint8)
    assert not head.draw(image, lab.front_camera.K, invert_transform(behind), 0.0)
    assert not image.any()
    import dataclasses

    absent = dataclasses.replace(lab, teacher=dataclasses.replace(lab.teacher, present=False))
    r = Renderer(absent)
    assert r.teacher_head is None and "teacher" not in {p.name for p in r.scene.planes}
