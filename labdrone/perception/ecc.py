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
input's validity mask with the homography), so a partially visible object still aligns. A
template's dynamic regions (`Template.mask`: an instrument's screen) are left out of the fit
(``cv2.findTransformECCWithMask``): a live trace the template does not show biases the fit by
1-2 px otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.template import Template

__all__ = ["EccResult", "EccAligner", "pixel_scaling", "pixel_translation"]


def pixel_scaling(sx: float, sy: float | None = None) -> NDArray[np.float64]:
    """(3, 3) map of pixel coordinates under an image resize by (sx, sy), pixel centres at integers:
    ``u' = s (u + 0.5) - 0.5``."""
    sy = sx if sy is None else sy
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def pixel_translation(dx: float, dy: float) -> NDArray[np.float64]:
    """(3, 3) map of pixel coordinates under a shift of the origin: ``u' = u + dx, v' = v + dy``
    (a crop at (x0, y0) is ``pixel_translation(-x0, -y0)``)."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def _line_fit(x: NDArray[np.float32], y: NDArray[np.float32]) -> tuple[float, float]:
    """Least-squares (gain, offset) of ``y ~ gain x + offset`` from sums (no BLAS/LAPACK call:
    a threaded BLAS spins on long vectors on a loaded machine)."""
    xm, ym = float(x.mean()), float(y.mean())
    dx = x - xm
    var = float(np.sum(dx * dx))
    gain = float(np.sum(dx * (y - ym))) / var if var > 0.0 else 1.0
    return gain, ym - gain * xm


def _ones_like(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    return np.full(image.shape[:2], 255, np.uint8)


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
    inlier_fraction : float
        Share of the template's fixed pixels kept by the robust refit (1 without it).
    """

    converged: bool
    homography: NDArray[np.float64]
    correlation: float
    reason: str = ""
    inlier_fraction: float = 1.0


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
    robust_below : float
        In ``align(..., robust=True)``, the ECC correlation below which the outlier refit runs.
    robust_min_correlation : float
        ECC correlation (over the kept pixels) a robust refit needs, else alignment fails.
    mask_min_width_px : int
        The template's dynamic regions are masked out of the finest level only from this template
        width up (px): on a small view the screen's bezel and grid carry more than its trace
        biases (measured: 3 m error 16 cm masked, 12 cm unmasked for the oscilloscope).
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
        robust_below: float = 0.85,
        robust_min_correlation: float = 0.8,
        mask_min_width_px: int = 120,
        oversample: float = 1.5,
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
        self.robust_below = float(robust_below)
        self.robust_min_correlation = float(robust_min_correlation)
        self.mask_min_width_px = int(mask_min_width_px)
        self.oversample = float(oversample)
        # Template copies by width, built on first use (a per-instance cache, not module state).
        self._templates: dict[int, Template] = {}

    def _level_template(self, width_px: int) -> Template:
        # Widths are snapped to a geometric ladder (ratio about 1.05) so that a slowly changing
        # apparent size reuses copies instead of resizing the template every frame, and the cache
        # stays bounded (about 80 entries from 8 px to a 480 px template).
        width_px = int(round(1.05 ** round(math.log(max(width_px, 8)) / math.log(1.05))))
        width_px = int(min(width_px, self.template.width_px))
        small = self._templates.get(width_px)
        if small is None:
            small = self.template if width_px == self.template.width_px else self.template.resized(width_px)
            self._templates[width_px] = small
        return small

    def _template_at(self, width_px: int) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
        """(template image, map full-template px -> this copy's px)."""
        small = self._level_template(width_px)
        sx = small.width_px / self.template.width_px
        sy = small.height_px / self.template.height_px
        return small.image, pixel_scaling(sx, sy)

    def _warp_back(self, image: NDArray[np.uint8], h: NDArray[np.float64], width_px: int | None = None):
        """(image warped into the template, template, pixels inside the image, the template's fixed
        pixels) at the resolution the finest ECC level uses; None when the homography is unusable."""
        corners = cv2.perspectiveTransform(self.template.corners_px.reshape(-1, 1, 2), h).reshape(-1, 2)
        if not np.all(np.isfinite(corners)):
            return None
        if width_px is None:  # like for like: the template at the object's apparent resolution
            width = 0.5 * (np.linalg.norm(corners[1] - corners[0]) + np.linalg.norm(corners[2] - corners[3]))
            width_px = int(max(self.min_level_width_px, min(self.max_template_width_px, round(width))))
        tpl, s_tpl = self._template_at(width_px)
        tpl_mask = self._level_template(width_px).mask
        w = h @ np.linalg.inv(s_tpl)
        size = (tpl.shape[1], tpl.shape[0])
        warped = cv2.warpPerspective(image, w, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        valid = cv2.warpPerspective(np.full(image.shape[:2], 255, np.uint8), w, size,
                                    flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
        fixed = (tpl_mask > 0) if tpl_mask is not None else np.ones(tpl.shape, bool)
        return warped, tpl, valid > 0, fixed

    def correlation(self, image: NDArray[np.uint8], h: NDArray[np.float64], *, robust: bool = False
                    ) -> tuple[float, float]:
        """(correlation, fraction of the template used) of the template and the image warped back
        by ``h``, at the resolution of ECC's finest level, without ECC's smoothing.

        The correlation is thesis eq. 3.13 with the means removed, over the template's fixed pixels
        that fall inside the image; a stricter check than ECC's own value, which 8 free parameters
        can inflate on clutter. With ``robust``, outlier pixels (an occluder) are left out too. The
        fraction is of the template's fixed pixels. Returns (-1, 0) when too little is visible.
        """
        out = self._warp_back(image, np.asarray(h, dtype=float))
        if out is None:
            return -1.0, 0.0
        warped, tpl, valid, fixed = out
        m = valid & fixed
        if robust:
            m &= ~self._outliers(warped, tpl, m, m)
        if int(m.sum()) < 64:
            return -1.0, 0.0
        a = warped[m].astype(np.float64)
        b = tpl[m].astype(np.float64)
        a -= a.mean()
        b -= b.mean()
        # elementwise sums, not BLAS dot products: a multi-threaded BLAS spins its threads on
        # vectors this long, which costs tens of ms on a loaded 2-core machine
        den = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
        return (float(np.sum(a * b)) / den if den > 0.0 else -1.0), float(m.sum()) / max(int(fixed.sum()), 1)

    @staticmethod
    def _outliers(warped: NDArray[np.uint8], tpl: NDArray[np.uint8], m: NDArray[np.bool_],
                  evaluate: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Pixels (bool image) that an occluder covers: the residual of ``warped ~ gain tpl + offset``
        (ECC's photometric invariance) beyond ``max(3 sigma, 8)`` grey levels, sigma = 1.4826 MAD of
        the residuals. Gain and offset by trimmed least squares (refit on the 75 % best pixels,
        three times) on the pixels ``m``; outliers flagged among ``evaluate``. An occluder drags a
        plain fit, not the trimmed one. Dilated by one pixel."""
        if int(m.sum()) < 64:
            return np.zeros(m.shape, bool)
        a_img = warped.astype(np.float32)
        b_img = tpl.astype(np.float32)
        a, b = a_img[m], b_img[m]
        gain, offset = _line_fit(b, a) if np.ptp(b) > 0 else (1.0, float(np.median(a) - np.median(b)))
        spread = float(b.std())
        for _ in range(3):
            r = np.abs(a - (gain * b + offset))
            sel = r <= np.percentile(r, 75.0)
            # keep the fit two-sided: a trim that leaves only one grey level (a binary pattern like
            # the pad) would make the gain arbitrary
            if float(b[sel].std()) < 0.3 * spread:
                break
            gain, offset = _line_fit(b[sel], a[sel])
        r_img = np.abs(a_img - (gain * b_img + offset))
        sigma = 1.4826 * float(np.median(r_img[m]))
        bad = evaluate & (r_img > max(3.0 * sigma, 8.0))
        return cv2.dilate(bad.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)

    def _refit(self, base, s_base, h_roi, fine_width, criteria, *, passes: int):
        """(h, correlation, kept fraction) after ``passes`` refits of the finest level from
        ``h_roi`` (template px -> ROI px) with the outlier pixels left out; None when it fails."""
        tpl0, s_tpl = self._template_at(fine_width)
        h = h_roi
        rho, fraction = None, 0.0
        for _ in range(passes):
            back = self._warp_back(base, s_base @ h, fine_width)
            if back is None:
                return None
            warped, tpl_w, valid, fixed = back
            if tpl_w.shape != tpl0.shape:
                return None
            m = valid & fixed
            keep = m & ~self._outliers(warped, tpl_w, m, m)
            fraction = float(keep.sum()) / max(int(fixed.sum()), 1)
            if fraction < 0.2:
                return None
            w0 = s_base @ h @ np.linalg.inv(s_tpl)
            try:
                rho, w0 = cv2.findTransformECCWithMask(
                    tpl0, base, keep.astype(np.uint8) * 255, _ones_like(base), (w0 / w0[2, 2]).astype(np.float32),
                    cv2.MOTION_HOMOGRAPHY, criteria, 3)
            except cv2.error:
                return None
            h = np.linalg.inv(s_base) @ w0.astype(np.float64) @ s_tpl
        return h, float(rho), fraction

    def align(self, image: NDArray[np.uint8], h_init: NDArray[np.float64], *, robust: bool = False) -> EccResult:
        """Refine ``h_init`` (template px -> image px) on a grayscale uint8 image (H, W).

        With ``robust`` and a final correlation below ``robust_below``, the finest level is refit
        without the outlier pixels (an occluder), up to twice.
        """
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
        fine_width = int(min(self.max_template_width_px, round(self.oversample * projected_width)))
        n_levels = self.levels
        while n_levels > 1 and fine_width / 2 ** (n_levels - 1) < self.min_level_width_px:
            n_levels -= 1
        iterations = self.iterations[-n_levels:]
        # Shrink the image only when the object is much larger than the template we use: ECC then
        # needs fewer iterations. (A resize by a factor close to 1 biases the fit by a few tenths
        # of a pixel, INTER_AREA degenerating to a shifted resampling; hence the 1.5x threshold.)
        shrink = fine_width / projected_width if projected_width > 1.5 * fine_width else 1.0
        h_roi = pixel_translation(-x0, -y0) @ h_init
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
            width_k = max(8, int(round(fine_width / 2**k)))
            tpl_k, s_tpl = self._template_at(width_k)
            # Coarse levels ignore the dynamic regions' mask: findTransformECCWithMask has a much
            # smaller capture range (it fails from a 5 px shift where the unmasked fit converges),
            # and the bias a live screen causes is removed at the finest level anyway.
            mask_k = self._level_template(width_k).mask if k == 0 and width_k >= self.mask_min_width_px else None
            w_k = s_img @ h @ np.linalg.inv(s_tpl)
            w_k = (w_k / w_k[2, 2]).astype(np.float32)
            criteria = (criteria_base, iterations[n_levels - 1 - k], self.epsilon)
            blur = 5 if k > 0 else 3
            try:
                if mask_k is None:
                    rho, w_k = cv2.findTransformECC(tpl_k, images[k], w_k, cv2.MOTION_HOMOGRAPHY, criteria,
                                                    _ones_like(images[k]), blur)
                else:  # the template's live regions (screens) do not pull the fit
                    # an explicit input mask: without one, template pixels that fall outside the
                    # image are compared with the zero border (a partly visible object is biased)
                    rho, w_k = cv2.findTransformECCWithMask(tpl_k, images[k], mask_k, _ones_like(images[k]), w_k,
                                                            cv2.MOTION_HOMOGRAPHY, criteria, blur)
            except cv2.error as exc:
                if k > 0:
                    # A coarse level can fail where the finer one succeeds (an occluder fills a
                    # coarse template); keep the estimate so far and let the finer level decide.
                    continue
                text = str(exc).strip()
                msg = text.splitlines()[-1] if text else "cv2.error"
                return EccResult(False, h_init, 0.0, f"ECC did not converge: {msg}")
            h = np.linalg.inv(s_img) @ w_k.astype(np.float64) @ s_tpl
        inlier_fraction = 1.0
        if robust and rho < self.robust_below:
            # Occlusion: leave the outlier pixels out and refit the finest level (iteratively
            # reweighted least squares with 0/1 weights), from the pyramid's answer and from the
            # start (the coarse levels, not robust, may have been dragged off by the occluder).
            best = None
            for start in (h, h_roi):
                fit = self._refit(base, s_base, start, fine_width, (criteria_base, 2 * iterations[-1], self.epsilon),
                                  passes=2)
                # more pixels explained beats a higher correlation on fewer (a wrong fit can
                # reject what it does not explain): rank by correlation x fraction kept
                if fit is not None and (best is None or fit[1] * fit[2] > best[1] * best[2]):
                    best = fit
            if best is None or best[1] < self.robust_min_correlation:
                return EccResult(False, h_init, 0.0, "occluded: no robust fit")
            h, rho, inlier_fraction = best
        h_full = pixel_translation(x0, y0) @ h
        h_full /= h_full[2, 2]
        if not np.all(np.isfinite(h_full)):
            return EccResult(False, h_init, 0.0, "ECC diverged (non-finite homography)")
        return EccResult(True, h_full, float(rho), "", inlier_fraction)
