"""Is a homography a plausible view of the rigid planar object? (thesis §3.7.2: loss is declared
when ECC "converges to a clearly unrealistic estimation").

Each check returns an empty string when it passes, otherwise the reason, for the result's message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.camera import CameraModel
from labdrone.perception.homography_pose import ObjectPose
from labdrone.perception.template import Template

__all__ = ["PlausibilityLimits", "check_homography_geometry", "check_pose_geometry"]


@dataclass(frozen=True)
class PlausibilityLimits:
    """Bounds of a believable view.

    Attributes
    ----------
    min_area_px : float
        Smallest projected area of the object (px^2).
    min_visible_fraction : float
        Smallest fraction of the projected object inside the image.
    max_rigidity_error : float
        Largest deviation of ``K^-1 H`` from a scaled rotation's first two columns: relative
        difference of their norms and cosine of their angle (0 for an exact rigid view).
    distance_range_m : (float, float)
        Believable camera-object distances (m).
    max_view_angle_deg : float
        Largest angle between the object's outward normal and the direction to the camera (deg).
    """

    min_area_px: float = 150.0
    min_visible_fraction: float = 0.35
    max_rigidity_error: float = 0.15
    distance_range_m: tuple[float, float] = (0.15, 8.0)
    max_view_angle_deg: float = 70.0


def check_homography_geometry(
    h_template_to_image: NDArray[np.float64], template: Template, camera: CameraModel, limits: PlausibilityLimits
) -> str:
    """Image-space and rigidity checks of a homography template px -> ideal image px."""
    h = np.asarray(h_template_to_image, dtype=float)
    if not np.all(np.isfinite(h)):
        return "homography is not finite"
    c = np.column_stack([template.corners_px, np.ones(4)]) @ h.T
    if np.any(c[:, 2] * np.sign(h[2, 2]) <= 0.0):
        return "a corner maps behind the camera"
    q = c[:, :2] / c[:, 2:3]
    e = np.roll(q, -1, axis=0) - q
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if not np.all(cross > 0.0):
        return "projected object is not a convex, non-mirrored quadrilateral"
    area = 0.5 * abs(float(np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1])))
    if area < limits.min_area_px:
        return f"projected object too small ({area:.0f} px^2 < {limits.min_area_px:.0f})"
    frame = np.array([[-0.5, -0.5], [camera.width - 0.5, -0.5], [camera.width - 0.5, camera.height - 0.5],
                      [-0.5, camera.height - 0.5]], dtype=np.float32)
    inter, _ = cv2.intersectConvexConvex(q.astype(np.float32), frame)
    visible = float(inter) / area
    if visible < limits.min_visible_fraction:
        return f"object mostly outside the image ({100 * visible:.0f}% visible)"
    m = camera.K_inv @ h @ template.object_to_template
    n1, n2 = np.linalg.norm(m[:, 0]), np.linalg.norm(m[:, 1])
    norm_err = abs(n1 - n2) / max(n1, n2)
    cos_err = abs(float(m[:, 0] @ m[:, 1])) / (n1 * n2)
    if max(norm_err, cos_err) > limits.max_rigidity_error:
        return f"homography is not a rigid view (norm ratio error {norm_err:.2f}, cosine {cos_err:.2f})"
    return ""


def check_pose_geometry(pose: ObjectPose, limits: PlausibilityLimits) -> str:
    """Distance and viewing-angle checks of a pose."""
    d = pose.distance
    lo, hi = limits.distance_range_m
    if not lo <= d <= hi:
        return f"distance {d:.2f} m outside [{lo}, {hi}] m"
    p = pose.camera_position  # object frame; the face is seen from z < 0
    cos_view = -p[2] / max(np.linalg.norm(p), 1e-9)
    angle = math.degrees(math.acos(float(np.clip(cos_view, -1.0, 1.0))))
    if angle > limits.max_view_angle_deg:
        return f"viewing angle {angle:.0f} deg > {limits.max_view_angle_deg:.0f} deg"
    return ""

