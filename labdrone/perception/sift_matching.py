"""Re-detection near the object by SIFT keypoints (thesis §3.5.1, §3.7.2, Fig. 3.9).

Keypoints of the template (computed once, at a resolution close to how the object appears when
near) are matched to those of the image by nearest neighbours with Lowe's ratio test (0.8: a match
is kept when the nearest descriptor distance is below 0.8 times the second nearest), then a
homography is fitted by RANSAC; the object is declared found with at least N = 8 inliers.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.ecc import pixel_scaling
from labdrone.perception.template import Template

__all__ = ["SiftMatch", "SiftMatcher"]


@dataclass(frozen=True, eq=False)
class SiftMatch:
    """Outcome of one SIFT search.

    Attributes
    ----------
    found : bool
        At least ``min_inliers`` RANSAC inliers, spread over the template (``min_spread``), and a
        homography that maps the template to a convex, non-mirrored quadrilateral.
    homography : ndarray (3, 3) or None
        Full-resolution template pixels to image pixels (None when no model could be fitted).
    inliers : int
        RANSAC inliers of the fitted homography.
    matches : int
        Matches that passed the ratio test.
    reprojection_rms_px : float
        RMS transfer error of the inliers (px); inf when none.
    """

    found: bool
    homography: NDArray[np.float64] | None
    inliers: int
    matches: int
    reprojection_rms_px: float


class SiftMatcher:
    """SIFT matching of one template.

    Parameters
    ----------
    template : Template
        The object.
    template_width_px : int
        Width at which the template's keypoints are computed (px); about the object's apparent
        width when SIFT is used (near).
    ratio : float
        Lowe's ratio test threshold (thesis: 0.8).
    min_inliers : int
        Inliers needed to declare the object found (thesis: N = 8).
    ransac_px : float
        RANSAC reprojection threshold (px).
    max_image_features : int
        Cap on the image keypoints (strongest kept; 0 = no cap).
    min_spread : float
        Smallest area of the inliers' convex hull, as a fraction of the template's area.
    """

    def __init__(
        self,
        template: Template,
        *,
        template_width_px: int = 360,
        ratio: float = 0.8,
        min_inliers: int = 8,
        ransac_px: float = 3.0,
        max_image_features: int = 1500,
        min_spread: float = 0.1,
    ) -> None:
        if not 0.0 < ratio < 1.0 or min_inliers < 4:
            raise ValueError(f"SiftMatcher: need 0 < ratio < 1 and min_inliers >= 4; got {ratio}, {min_inliers}")
        self.template = template
        self.ratio = float(ratio)
        self.min_inliers = int(min_inliers)
        self.ransac_px = float(ransac_px)
        self.min_spread = float(min_spread)
        width = int(min(template_width_px, template.width_px))
        small = template.resized(width) if width != template.width_px else template
        self._s_tpl = pixel_scaling(small.width_px / template.width_px, small.height_px / template.height_px)
        self._sift_template = cv2.SIFT_create()
        self._sift_image = cv2.SIFT_create(nfeatures=int(max_image_features))
        kp, desc = self._sift_template.detectAndCompute(small.image, small.mask)
        self.template_keypoints = len(kp)
        if desc is None or len(kp) < min_inliers:
            raise ValueError(
                f"SiftMatcher({template.name}): the template has only {len(kp)} SIFT keypoints at {width} px "
                f"wide; need at least {min_inliers} (texture too poor for SIFT)"
            )
        self._tpl_pts = np.array([k.pt for k in kp], dtype=np.float32)
        self._tpl_desc = desc
        self._matcher = cv2.BFMatcher(cv2.NORM_L2)

    def match(self, image: NDArray[np.uint8], *, mask: NDArray[np.uint8] | None = None,
              image_scale: float = 1.0) -> SiftMatch:
        """Search a grayscale uint8 image (optionally only where ``mask`` is non-zero).

        ``image_scale`` < 1 searches a reduced copy (SIFT's cost is about linear in the pixel
        count: 640x360 takes ~45 ms on one core, half of it in each direction ~12 ms); the
        homography and the RMS are returned in full-resolution pixels.
        """
        s_img = np.eye(3)  # full-resolution px -> searched px
        if image_scale != 1.0:
            if not 0.1 <= image_scale <= 1.0:
                raise ValueError(f"SiftMatcher.match: image_scale must be in [0.1, 1]; got {image_scale}")
            full_h, full_w = image.shape[:2]
            size = (max(16, round(full_w * image_scale)), max(16, round(full_h * image_scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            if mask is not None:
                mask = cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
            s_img = pixel_scaling(size[0] / full_w, size[1] / full_h)
        kp, desc = self._sift_image.detectAndCompute(image, mask)
        if desc is None or len(kp) < self.min_inliers:
            return SiftMatch(False, None, 0, 0, float("inf"))
        pairs = self._matcher.knnMatch(self._tpl_desc, desc, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < self.ratio * p[1].distance]
        # One template keypoint per image keypoint (the best): many template points sent to one
        # image point make a degenerate homography (everything to a point) with many "inliers".
        best: dict[int, cv2.DMatch] = {}
        for m in good:
            if m.trainIdx not in best or m.distance < best[m.trainIdx].distance:
                best[m.trainIdx] = m
        good = list(best.values())
        if len(good) < max(4, self.min_inliers):
            return SiftMatch(False, None, 0, len(good), float("inf"))
        src = self._tpl_pts[[m.queryIdx for m in good]]
        dst = np.array([kp[m.trainIdx].pt for m in good], dtype=np.float32)
        h_small, inl = cv2.findHomography(src, dst, cv2.RANSAC, self.ransac_px, maxIters=2000, confidence=0.995)
        if h_small is None or inl is None:
            return SiftMatch(False, None, 0, len(good), float("inf"))
        inl = inl.ravel().astype(bool)
        n_in = int(inl.sum())
        proj = cv2.perspectiveTransform(src[inl].reshape(-1, 1, 2).astype(np.float64), h_small).reshape(-1, 2)
        rms = float(np.sqrt(np.mean(np.sum((proj - dst[inl]) ** 2, axis=1)))) if n_in else float("inf")
        rms /= float(s_img[0, 0])
        h = np.linalg.inv(s_img) @ h_small @ self._s_tpl
        h /= h[2, 2]
        found = n_in >= self.min_inliers and self._well_spread(src[inl]) and _convex_image(h, self.template)
        return SiftMatch(found, h, n_in, len(good), rms)

    def _well_spread(self, tpl_pts: NDArray[np.float32]) -> bool:
        """Inliers covering a tenth of the template at least: eight matches bunched on one
        repeated feature (a screw, a corner) are not evidence of the whole object."""
        if len(tpl_pts) < 3:
            return False
        hull = cv2.convexHull(tpl_pts.reshape(-1, 1, 2))
        area = float(cv2.contourArea(hull))
        tw = self.template.width_px * self._s_tpl[0, 0]
        th = self.template.height_px * self._s_tpl[1, 1]
        return area >= self.min_spread * tw * th


def _convex_image(h: NDArray[np.float64], template: Template) -> bool:
    """The template's corners map in front of the camera to a convex quadrilateral, same orientation."""
    c = np.column_stack([template.corners_px, np.ones(4)]) @ h.T
    if np.any(c[:, 2] <= 0.0):
        return False
    q = c[:, :2] / c[:, 2:3]
    e = np.roll(q, -1, axis=0) - q
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    return bool(np.all(cross > 0.0))
