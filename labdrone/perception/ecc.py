"""Homography refinement by ECC maximisation on an image pyramid (thesis §3.6, §3.7.2).

`EccAligner` wraps ``cv2.findTransformECC`` (Evangelidis & Psarakis 2008, MOTION_HOMOGRAPHY) with
what makes it fast and robust on a 640x360 frame:

- the template is used at (about) the resolution at which the object appears, capped by
  ``max_template_width_px`` (ECC's cost is linear in the template's pixel count);
- the image is cropped to the predicted quadrilateral plus a margin (the blur and gradients that
  ``findTransformECC`` computes on the whole input then cost little);
- a coarse-to-fine pyramid: each level halves template and image, the coarse levels absorb
  large displacements, the finest level gives the sub-pixel fit.

Pixels of the object that fall outside the image are ignored (``findTransformECC`` warps the
input's validity mask with the homography), so a partially visible object still aligns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.template import Template

__all__ = ["EccResult", "EccAligner", "pixel_scaling"]


def pixel_scaling(sx: float, sy: float | None = None) -> NDArray[np.float64]:
    """(3, 3) map of pixel coordinates under an image resize by (sx, sy), pixel centres at integers:
    ``u' = s (u + 0.5) - 0.5``."""
    sy = sx if sy is None else sy
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def _translation(dx: float, dy: float) -> NDArray[np.float64]:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class EccResult:
    """Outcome of one alignment.

    Attributes
    ----------
    converged : bool
        False when ``findTransformECC`` raised (did not converge / singular) or the geometry was
        unusable (object too small or outside the image); ``homography`` is then the initial one.
    homography : ndarray (3, 3)
        Template pixels (full template resolution) to image pixels.
    correlation : float
        Enhanced correlation coefficient of the finest level, in [-1, 1] (0 when not converged).
    reason : str
        Why it failed, empty on success.
    """

    converged: bool
    homography: NDArray[np.float64]
    correlation: float
    reason: str = ""


class EccAligner:
    """Refines a homography template -> image by ECC on a pyramid.

    Parameters
    ----------
    template : Template
        The object's rectified template (full resolution; smaller copies are made here).
    max_template_width_px : int
        Cap on the template width used at the finest level (px); the object's projected width is
        used when smaller. Larger is more precise and slower.
    levels : int
        Pyramid levels (1 = finest only); reduced automatically when the coarse template would be
        narrower than ``min_level_width_px``.
    iterations : tuple of int
        ECC iterations per level, coarsest first (the last entry is the finest level).
    epsilon : float
        ECC termination threshold on the correlation increment.
    margin : float
        Image crop margin around the predicted quadrilateral, as a fraction of its size.
    min_level_width_px : int
        Narrowest template width at which a level is still run (px).
    """

    def __init__(
        self,
        template: Template,
        *,
        max_template_width_px: int = 160,
        levels: int = 3,
        iterations: tuple[int, ...] = (30, 15, 6),
        epsilon: float = 1e-4,
        margin: float = 0.25,
        min_level_width_px: int = 24,
    ) -> None:
        if levels < 1 or len(iterations) < levels:
            raise ValueError(
                f"EccAligner: need levels >= 1 and one iteration count per level; got levels={levels}, "
                f"iterations={iterations}"
            )
        if max_template_width_px < min_level_width_px:
            raise ValueError(
                f"EccAligner: max_template_width_px ({max_template_width_px}) must be >= "
                f"min_level_width_px ({min_level_width_px})"
            )
        self.template = template
        self.max_template_width_px = int(max_template_width_px)
        self.levels = int(levels)
        self.iterations = tuple(int(i) for i in iterations[-levels:])
        self.epsilon = float(epsilon)
        self.margin = float(margin)
        self.min_level_width_px = int(min_level_width_px)
        # Template copies by width, built on first use (a per-instance cache, not module state).
        self._templates: dict[int, NDArray[np.uint8]] = {}

    def _template_at(self, width_px: int) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
        """(template image float32, map full-template px -> this copy's px)."""
        width_px = int(min(width_px, self.template.width_px))
        img = self._templates.get(width_px)
        if img is None:
            if width_px == self.template.width_px:
                small = self.template.image
            else:
                h = max(8, int(round(width_px * self.template.height_px / self.template.width_px)))
                small = cv2.resize(self.template.image, (width_px, h), interpolation=cv2.INTER_AREA)
            img = np.ascontiguousarray(small)
            self._templates[width_px] = img
        sx = img.shape[1] / self.template.width_px
        sy = img.shape[0] / self.template.height_px
        return img, pixel_scaling(sx, sy)

    def correlation(self, image: NDArray[np.uint8], h: NDArray[np.float64]) -> float:
        """Normalised correlation (thesis eq. 3.13, means removed) of the template and the image
        warped back by ``h``, at the resolution ECC's finest level uses, without ECC's smoothing;
        only template pixels that fall inside the image count. In [-1, 1]; -1 when nothing is
        visible. A stricter check than ECC's own value, which 8 free parameters can inflate on
        clutter."""
        h = np.asarray(h, dtype=float)
        corners = cv2.perspectiveTransform(self.template.corners_px.reshape(-1, 1, 2), h).reshape(-1, 2)
        if not np.all(np.isfinite(corners)):
            return -1.0
        width = 0.5 * (np.linalg.norm(corners[1] - corners[0]) + np.linalg.norm(corners[2] - corners[3]))
        tpl, s_tpl = self._template_at(int(max(self.min_level_width_px, min(self.max_template_width_px, round(width)))))
        w = h @ np.linalg.inv(s_tpl)
        size = (tpl.shape[1], tpl.shape[0])
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        warped = cv2.warpPerspective(image, w, size, flags=flags)
        valid = cv2.warpPerspective(np.full(image.shape[:2], 255, np.uint8), w, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
        m = valid > 0
        if int(m.sum()) < 64:
            return -1.0
        a = warped[m].astype(np.float64)
        b = tpl[m].astype(np.float64)
        a -= a.mean()
        b -= b.mean()
        den = math.sqrt(float(a @ a) * float(b @ b))
        return float(a @ b) / den if den > 0.0 else -1.0

    def align(self, image: NDArray[np.uint8], h_init: NDArray[np.float64]) -> EccResult:
        """Refine ``h_init`` (template px -> image px) on a grayscale uint8 image (H, W)."""
        h_init = np.asarray(h_init, dtype=float)
        corners = cv2.perspectiveTransform(self.template.corners_px.reshape(-1, 1, 2), h_init).reshape(-1, 2)
        if not np.all(np.isfinite(corners)):
            return EccResult(False, h_init, 0.0, "initial homography maps the template to infinity")
        widths = (np.linalg.norm(corners[1] - corners[0]), np.linalg.norm(corners[2] - corners[3]))
        projected_width = 0.5 * (widths[0] + widths[1])
        if projected_width < self.min_level_width_px:
            return EccResult(False, h_init, 0.0, f"object too small ({projected_width:.0f} px wide)")
        # Crop to the quadrilateral plus margin (in whole pixels).
        lo = corners.min(axis=0)
        hi = corners.max(axis=0)
        pad = self.margin * (hi - lo) + 4.0
        img_h, img_w = image.shape[:2]
        x0 = int(max(0, math.floor(lo[0] - pad[0])))
        y0 = int(max(0, math.floor(lo[1] - pad[1])))
        x1 = int(min(img_w, math.ceil(hi[0] + pad[0]) + 1))
        y1 = int(min(img_h, math.ceil(hi[1] + pad[1]) + 1))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return EccResult(False, h_init, 0.0, "object outside the image")
        roi = image[y0:y1, x0:x1]
        # Finest level: template at the projected width (capped).
        fine_width = int(min(self.max_template_width_px, round(projected_width)))
        n_levels = self.levels
        while n_levels > 1 and fine_width / 2 ** (n_levels - 1) < self.min_level_width_px:
            n_levels -= 1
        iterations = self.iterations[-n_levels:]
        # Shrink the image only when the object is much larger than the template we use: ECC then
        # needs fewer iterations. (A resize by a factor close to 1 biases the fit by a few tenths
        # of a pixel, INTER_AREA degenerating to a shifted resampling; hence the 1.5x threshold.)
        shrink = fine_width / projected_width if projected_width > 1.5 * fine_width else 1.0
        h_roi = _translation(-x0, -y0) @ h_init
        if shrink < 1.0:
            # dsize given explicitly: with fx/fy OpenCV maps by fx, not by the rounded size ratio.
            size = (max(1, round(roi.shape[1] * shrink)), max(1, round(roi.shape[0] * shrink)))
            base = cv2.resize(roi, size, interpolation=cv2.INTER_AREA)
            s_base = pixel_scaling(base.shape[1] / roi.shape[1], base.shape[0] / roi.shape[0])
        else:
            base, s_base = roi, np.eye(3)
        images = [base]
        for _ in range(n_levels - 1):
            images.append(cv2.pyrDown(images[-1]))
        h = h_roi
        rho = 0.0
        criteria_base = cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS
        for k in range(n_levels - 1, -1, -1):
            # pyrDown samples dst(x) = src(2x): u' = u / 2 exactly, no half-pixel shift.
            s_img = np.diag([0.5**k, 0.5**k, 1.0]) @ s_base
            tpl_k, s_tpl = self._template_at(max(8, int(round(fine_width / 2**k))))
            w_k = s_img @ h @ np.linalg.inv(s_tpl)
            w_k = (w_k / w_k[2, 2]).astype(np.float32)
            try:
                rho, w_k = cv2.findTransformECC(
                    tpl_k,
                    images[k],
                    w_k,
                    cv2.MOTION_HOMOGRAPHY,
                    (criteria_base, iterations[n_levels - 1 - k], self.epsilon),
                    None,
                    5 if k > 0 else 3,
                )
            except cv2.error as exc:
                msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "cv2.error"
                return EccResult(False, h_init, 0.0, f"ECC did not converge at level {k}: {msg}")
            h = np.linalg.inv(s_img) @ w_k.astype(np.float64) @ s_tpl
        h_full = _translation(x0, y0) @ h
        h_full /= h_full[2, 2]
        if not np.all(np.isfinite(h_full)):
            return EccResult(False, h_init, 0.0, "ECC diverged (non-finite homography)")
        return EccResult(True, h_full, float(rho))
