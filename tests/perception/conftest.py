"""Synthetic frames with known truth for the perception unit tests.

A procedurally drawn instrument panel is warped by the exact homography of a known pose
(``H = K [r1 r2 t] template_to_object``, thesis §3.7.1) onto a textured background. The
acceptance figures are measured on the simulator's frames (test_sim_acceptance.py); these frames
isolate the algorithms from the renderer.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from labdrone.geometry import make_transform, rot_x, rot_y, rot_z
from labdrone.perception.camera import CameraModel
from labdrone.perception.ecc import pixel_scaling
from labdrone.perception.homography_pose import homography_from_pose
from labdrone.perception.template import Template


def draw_panel(rng: np.random.Generator, width_px: int = 480, height_px: int = 300) -> np.ndarray:
    """A gray instrument-like front panel: screen with grid and trace, knobs, buttons, labels."""
    img = np.full((height_px, width_px), 150, np.uint8)
    cv2.rectangle(img, (4, 4), (width_px - 5, height_px - 5), 60, 6)
    sx0, sy0, sx1, sy1 = 20, 20, int(width_px * 0.58), int(height_px * 0.70)
    cv2.rectangle(img, (sx0, sy0), (sx1, sy1), 25, -1)
    for gx in np.linspace(sx0, sx1, 9):
        cv2.line(img, (int(gx), sy0), (int(gx), sy1), 70, 1)
    for gy in np.linspace(sy0, sy1, 7):
        cv2.line(img, (sx0, int(gy)), (sx1, int(gy)), 70, 1)
    xs = np.arange(sx0, sx1)
    ys = (sy0 + sy1) / 2 + (sy1 - sy0) * 0.3 * np.sin((xs - sx0) / (sx1 - sx0) * 4 * math.pi)
    cv2.polylines(img, [np.column_stack([xs, ys]).astype(np.int32)], False, 230, 2)
    for i in range(3):
        for j in range(2):
            c = (int(width_px * (0.68 + 0.11 * i)), int(height_px * (0.2 + 0.28 * j)))
            cv2.circle(img, c, int(height_px * 0.07), 40, -1)
            cv2.circle(img, c, int(height_px * 0.07), 220, 2)
            a = rng.uniform(0, 2 * math.pi)
            cv2.line(img, c, (int(c[0] + 18 * math.cos(a)), int(c[1] + 18 * math.sin(a))), 230, 3)
    for i in range(6):
        x = int(width_px * (0.66 + 0.05 * i))
        cv2.rectangle(img, (x, int(height_px * 0.78)), (x + 14, int(height_px * 0.86)), 30 + 35 * (i % 3) , -1)
    for i in range(5):
        x = int(20 + i * width_px * 0.11)
        cv2.rectangle(img, (x, int(height_px * 0.78)), (x + int(width_px * 0.07), int(height_px * 0.9)), 200, -1)
        cv2.putText(img, "ABCDE"[i], (x + 6, int(height_px * 0.88)), cv2.FONT_HERSHEY_SIMPLEX, 0.6, 20, 2)
    cv2.putText(img, "LD-2026", (int(width_px * 0.66), int(height_px * 0.97)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 240, 1)
    return img


def draw_background(rng: np.random.Generator, width: int = 640, height: int = 360) -> np.ndarray:
    """A cluttered lab-like background: smooth noise, random boxes, lines and blobs."""
    noise = rng.normal(0.0, 1.0, (height // 8 + 1, width // 8 + 1)).astype(np.float32)
    base = cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC)
    img = np.clip(120 + 30 * base, 0, 255).astype(np.uint8)
    for _ in range(25):
        x0, y0 = int(rng.integers(0, width)), int(rng.integers(0, height))
        x1, y1 = x0 + int(rng.integers(10, 120)), y0 + int(rng.integers(10, 90))
        cv2.rectangle(img, (x0, y0), (x1, y1), int(rng.integers(0, 255)), int(rng.choice([-1, 2, 3])))
    for _ in range(15):
        p0 = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        p1 = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.line(img, p0, p1, int(rng.integers(0, 255)), int(rng.integers(1, 4)))
    for _ in range(10):
        c = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.circle(img, c, int(rng.integers(5, 40)), int(rng.integers(0, 255)), -1)
    return img


def view_pose(distance: float, *, yaw_deg: float = 0.0, pitch_deg: float = 0.0, roll_deg: float = 0.0,
              offset=(0.0, 0.0)) -> np.ndarray:
    """``object_to_camera`` of a camera ``distance`` m in front of the object, looking at a point
    ``offset`` (m, object x/y) from its centre, rotated about the object centre by the angles."""
    r_view = rot_y(math.radians(yaw_deg)) @ rot_x(math.radians(pitch_deg)) @ rot_z(math.radians(roll_deg))
    # object_to_camera rotation r_view, object centre at depth `distance`, shifted by the offset
    t = np.array([-offset[0], -offset[1], distance])
    return make_transform(r_view, t)


def render(template: Template, camera: CameraModel, object_to_camera: np.ndarray, background: np.ndarray,
           *, texture: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(image, truth homography template px -> image px) of the object over the background.

    When the object is shrunk, the texture is first resized to about the projected resolution
    (INTER_AREA) so that the warp does not alias, as a camera's optics would not.
    """
    tex = template.image if texture is None else texture
    h = homography_from_pose(object_to_camera, camera, template)
    scale = float(np.sqrt(abs(np.linalg.det(h[:2, :2] - np.outer(h[:2, 2], h[2, :2])))) / abs(h[2, 2]))
    h_tex = h
    if scale < 0.8:
        size = (max(2, round(tex.shape[1] * scale)), max(2, round(tex.shape[0] * scale)))
        tex = cv2.resize(tex, size, interpolation=cv2.INTER_AREA)  # dsize given: exact size ratio
        h_tex = h @ np.linalg.inv(pixel_scaling(tex.shape[1] / template.width_px, tex.shape[0] / template.height_px))
    warped = cv2.warpPerspective(tex, h_tex, camera.size, flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(np.full(tex.shape, 255, np.uint8), h_tex, camera.size, flags=cv2.INTER_LINEAR)
    alpha = mask.astype(np.float32) / 255.0
    out = alpha * warped.astype(np.float32) + (1.0 - alpha) * background.astype(np.float32)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8), h


@pytest.fixture
def camera() -> CameraModel:
    """The AR.Drone 2.0 front intrinsics without distortion (the images are pinhole)."""
    return CameraModel.ardrone2_front().without_distortion()


@pytest.fixture
def panel() -> Template:
    """A 0.32 x 0.20 m instrument panel template at 1500 px/m."""
    rng = np.random.default_rng(5)
    return Template(draw_panel(rng), (0.32, 0.20), "scope")


@pytest.fixture
def background() -> np.ndarray:
    return draw_background(np.random.default_rng(11))


@pytest.fixture
def synth() -> SimpleNamespace:
    """The frame-making helpers of this module (test modules cannot import conftest directly
    under --import-mode=importlib)."""
    return SimpleNamespace(render=render, view_pose=view_pose, draw_background=draw_background, draw_panel=draw_panel)
