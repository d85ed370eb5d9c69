"""Tests of the renderer: true homographies, projection, clipping (labdrone.drone.sim.render)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labdrone.geometry import concat, invert_transform, pose_to_transform
from labdrone.lab import default_lab_path, load_lab
from labdrone.drone.sim.render import Renderer


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(load_lab(default_lab_path()))


def _front_at(renderer, position, yaw, pitch=0.0, roll=0.0):
    body_to_world = pose_to_transform(np.asarray(position, float), roll, pitch, yaw)
    return concat(renderer.lab.front_camera.camera_to_body, body_to_world)


def _standoff_pose(renderer, name, distance, *, yaw_offset=0.0, lateral=0.0, dz=0.0):
    """Front camera ``distance`` m in front of an instrument, looking at it (body yaw = facing + 180)."""
    inst = renderer.lab.instrument(name)
    pose = inst.plane_to_world()
    normal = -pose[:3, 2]
    facing = math.atan2(normal[1], normal[0])
    cam_pos = pose[:3, 3] + distance * normal + lateral * pose[:3, 0] + np.array([0, 0, dz])
    yaw = facing + math.pi + yaw_offset
    body = cam_pos - renderer.lab.front_camera.position_m[0] * np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return _front_at(renderer, body, yaw)


def test_homography_maps_texture_corners_where_projectpoints_puts_the_3d_corners(renderer):
    """H of the oscilloscope at 1.5 m sends the texture's outer corners to cv2.projectPoints of the 3D corners."""
    c2w = _standoff_pose(renderer, "oscilloscope", 1.5, yaw_offset=0.15, lateral=0.1, dz=-0.05)
    h = renderer.plane_homography("oscilloscope", "front", c2w)
    tex = renderer.texture("oscilloscope")
    th, tw = tex.shape
    uv = np.array([[-0.5, -0.5], [tw - 0.5, -0.5], [tw - 0.5, th - 0.5], [-0.5, th - 0.5]])
    mapped = cv2.perspectiveTransform(uv.reshape(-1, 1, 2), h).reshape(-1, 2)
    # independent oracle: the corners from the lab file's geometry, projected by OpenCV
    inst = renderer.lab.instrument("oscilloscope")
    p = inst.plane_to_world()
    hw, hh = inst.width_m / 2, inst.height_m / 2
    corners = np.array([p[:3, 3] + a * hw * p[:3, 0] + b * hh * p[:3, 1] for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    w2c = invert_transform(c2w)
    rvec, _ = cv2.Rodrigues(w2c[:3, :3])
    proj, _ = cv2.projectPoints(corners, rvec, w2c[:3, 3], renderer.lab.front_camera.K, None)
    np.testing.assert_allclose(mapped, proj.reshape(-1, 2), atol=1e-6)  # same maths, float noise only


def test_rendered_instrument_at_1_5_m_is_where_the_true_homography_says(renderer):
    """Warping the rendered frame back through the true H reproduces the panel texture; a 3 px error does not."""
    c2w = _standoff_pose(renderer, "oscilloscope", 1.5, yaw_offset=0.1, lateral=-0.08)
    img = renderer.render("front", c2w, t=0.0)
    h = renderer.plane_homography("oscilloscope", "front", c2w, t=0.0)
    tex = renderer.texture("oscilloscope", t=0.0)
    th, tw = tex.shape
    inner = (slice(15, th - 15), slice(15, tw - 15))  # away from the blended border

    def error(hom):
        back = cv2.warpPerspective(img, np.linalg.inv(hom), (tw, th), flags=cv2.INTER_LINEAR)
        return float(np.mean(np.abs(back[inner].astype(float) - cv2.GaussianBlur(tex, (0, 0), 0.8)[inner])))

    good = error(h)
    shifted = error(np.array([[1, 0, 3.0], [0, 1, 0], [0, 0, 1]]) @ h)
    # the panel is ~2.3x minified at 1.5 m: blur/resampling leaves a few grey levels of error
    assert good < 8.0, good
    assert shifted > 2.0 * good, (good, shifted)


def test_plane_seen_from_behind_is_not_drawn(renderer):
    """From behind the oscilloscope its face is culled: warping back through H no longer gives the panel."""
    inst = renderer.lab.instrument("oscilloscope")
    p = inst.plane_to_world()
    tex = renderer.texture("oscilloscope")
    th, tw = tex.shape

    def panel_error(cam_pos, yaw):
        body = cam_pos - 0.2 * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        c2w = _front_at(renderer, body, yaw)
        img = renderer.render("front", c2w)
        h = renderer.plane_homography("oscilloscope", "front", c2w)
        back = cv2.warpPerspective(img, np.linalg.inv(h), (tw, th))
        return float(np.mean(np.abs(back[20:-20, 20:-20].astype(float) - tex[20:-20, 20:-20])))

    front = panel_error(p[:3, 3] - 0.8 * p[:3, 2], math.atan2(p[1, 2], p[0, 2]))
    behind = panel_error(p[:3, 3] + 0.3 * p[:3, 2], math.atan2(-p[1, 2], -p[0, 2]))
    assert front < 10.0 and behind > 30.0, (front, behind)


def test_room_shell_covers_every_pixel_from_any_pose(renderer):
    """From random poses inside the room (near walls, tilted) no pixel is left unpainted."""
    rng = np.random.default_rng(3)
    lab = renderer.lab
    for _ in range(25):
        pos = [rng.uniform(lab.room.x_range_m[0] + 0.3, lab.room.x_range_m[1] - 0.3),
               rng.uniform(lab.room.y_range_m[0] + 0.3, lab.room.y_range_m[1] - 0.3), rng.uniform(0.2, 2.8)]
        c2w = _front_at(renderer, pos, rng.uniform(-math.pi, math.pi), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3))
        img = renderer.render("front", c2w)
        # unpainted pixels stay exactly 0; the default textures never use grey level 0
        assert not np.any(img == 0)


def test_bottom_camera_sees_pad_centre_at_projection_of_world_origin(renderer):
    """Above the pad, H maps the pad texture centre to the projection of the pad centre (world origin)."""
    lab = renderer.lab
    body_to_world = pose_to_transform(np.array([0.12, -0.07, 1.2]), 0.03, -0.02, 0.4)
    c2w = concat(lab.bottom_camera.camera_to_body, body_to_world)
    h = renderer.plane_homography("pad", "bottom", c2w)
    tex = renderer.texture("pad")
    centre_uv = np.array([[[(tex.shape[1] - 1) / 2, (tex.shape[0] - 1) / 2]]])
    got = cv2.perspectiveTransform(centre_uv, h).reshape(2)
    p_cam = invert_transform(c2w) @ np.array([*lab.pad.center_m, 1.0])
    expected = (lab.bottom_camera.K @ p_cam[:3])[:2] / p_cam[2]
    np.testing.assert_allclose(got, expected, atol=1e-6)
    img = renderer.render("bottom", c2w)
    # the pad's black ring sits on the light background: the image around the centre is high contrast
    x, y = np.round(expected).astype(int)
    assert img[y - 60:y + 60, x - 60:x + 60].std() > 40.0


def test_oscilloscope_trace_is_live(renderer):
    """The oscilloscope screen changes with time while the rest of the panel does not."""
    a, b = renderer.texture("oscilloscope", t=0.0), renderer.texture("oscilloscope", t=2.0)
    u0, v0, u1, v1 = renderer.lab.instrument("oscilloscope").screen_px
    assert np.mean(a[v0:v1, u0:u1] != b[v0:v1, u0:u1]) > 0.01
    outside = a.copy()
    outside[v0:v1, u0:u1] = b[v0:v1, u0:u1]
    np.testing.assert_array_equal(outside, b)


def test_distortion_moves_pixels_as_opencv_projects_them(renderer):
    """With distortion on, a pinhole pixel reappears where cv2.projectPoints with the plumb-bob puts it."""
    cam = renderer.lab.front_camera
    c2w = _standoff_pose(renderer, "oscilloscope", 1.5)
    pin = renderer.render("front", c2w, distort=False)
    dis = renderer.render("front", c2w, distort=True)
    mx, my = renderer._distortion_maps(cam)
    # take a distorted pixel; undistort it analytically; that pinhole pixel must hold the same value
    pts = np.array([[100.0, 80.0], [500.0, 300.0], [320.0, 140.0]])
    und = cv2.undistortPoints(pts.reshape(-1, 1, 2), cam.K, cam.dist_coeffs, P=cam.K).reshape(-1, 2)
    ray = np.c_[(und - [cam.cx, cam.cy]) / [cam.fx, cam.fy], np.ones(3)]
    back, _ = cv2.projectPoints(ray, np.zeros(3), np.zeros(3), cam.K, cam.dist_coeffs)
    np.testing.assert_allclose(back.reshape(-1, 2), pts, atol=0.05)  # the maps invert projectPoints
    for (u, v), (uu, vv) in zip(pts.astype(int), und):
        assert mx[v, u] == pytest.approx(uu, abs=1e-3) and my[v, u] == pytest.approx(vv, abs=1e-3)
    assert np.mean(np.abs(pin.astype(int) - dis.astype(int))) > 3.0  # the distortion is strong


def test_shipped_assets_are_regenerable():
    """The PNGs under trees/assets are exactly what labdrone.drone.sim.assets generates."""
    from labdrone.drone.sim.assets import generate_assets

    assert generate_assets(check=True) == []


def test_instrument_carried_along_its_path_is_rendered_where_it_is(tmp_path):
    """An instrument with a path is drawn at its interpolated pose: H at t matches the image at t."""
    from dataclasses import replace

    from labdrone.lab import PoseKeyframe

    lab = load_lab(default_lab_path())
    inst = lab.instrument("oscilloscope")
    moved = replace(inst, path=(PoseKeyframe(0.0, (5.55, 0.9, 1.05), 180.0), PoseKeyframe(20.0, (4.0, -1.0, 1.2), 150.0)))
    lab2 = replace(lab, instruments=(moved,) + lab.instruments[1:])
    r = Renderer(lab2)
    assert r.scene.plane("oscilloscope").moving
    # at t = 10 s it is half way: centre (4.775, -0.05, 1.125), facing 165 deg; look at it from 1.5 m
    facing = math.radians(165.0)
    normal = np.array([math.cos(facing), math.sin(facing), 0.0])
    cam = np.array([4.775, -0.05, 1.125]) + 1.5 * normal
    yaw = facing - math.pi
    c2w = _front_at(r, cam - 0.2 * np.array([math.cos(yaw), math.sin(yaw), 0.0]), yaw)
    np.testing.assert_allclose(c2w[:3, 3], cam, atol=1e-12)
    tex = r.texture("oscilloscope", t=10.0)
    th, tw = tex.shape
    errors = {}
    for t_render in (10.0, 0.0):
        img = r.render("front", c2w, t=t_render)
        h = r.plane_homography("oscilloscope", "front", c2w, t=10.0)
        back = cv2.warpPerspective(img, np.linalg.inv(h), (tw, th))
        ref = cv2.GaussianBlur(tex, (0, 0), 0.8)  # the 2.3x minified render is a little blurred
        errors[t_render] = float(np.mean(np.abs(back[20:-20, 20:-20].astype(float) - ref[20:-20, 20:-20])))
    assert errors[10.0] < 8.0 and errors[0.0] > 25.0, errors
