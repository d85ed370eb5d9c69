"""Detection of a planar object by template matching on an image pyramid (thesis §3.5.2, §3.7.2).

The thesis' search: the current image is resized to 25 scales uniformly sampled in [0.1, 1]; the
normalised correlation coefficient (``cv2.TM_CCOEFF_NORMED``, thesis eq. 3.13 with the means
removed) of a fixed-size template is computed at every position of every level; the object is
detected when the maximum exceeds alpha = 0.8; a homography is built from the best box (to be
refined by ECC). `TemplateDetector.detect_exhaustive` is exactly that search.

`TemplateDetector.detect` finds the same maxima faster, coarse to fine:

1. coarse: the image and the template are both halved (``coarse_factor``) and the scales are
   sampled geometrically (``coarse_ratio``, so the expensive large levels are not oversampled as
   by a uniform grid); each level gives its best two peaks; the ``candidates`` best distinct
   peaks above ``coarse_threshold`` survive;
2. fine: around each candidate only, at full resolution, the scales between the neighbouring
   coarse levels are searched (``fine_scales`` of them) in a window of a few pixels;
3. with a predicted distance, only the scales within ``distance_tolerance`` of it are searched.

The template size fixes the distance range: at image scale s the object must appear as large as the
template, so s in [0.1, 1] covers distances ``[0.1, 1] * max_distance_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.camera import CameraModel
from labdrone.perception.ecc import pixel_scaling, pixel_translation
from labdrone.perception.template import Template

__all__ = ["Detection", "TemplateDetector", "usable_distance"]


def usable_distance(distance_m: object) -> float | None:
    """``distance_m`` (m) as a float when it is a finite positive number, else None.

    A predicted distance comes from the estimator in flight: NaN, infinite, zero or negative
    values (a diverged filter, a landmark behind the camera) carry no information and must not
    steer the search; an infinite one would narrow it to the far end of the range."""
    if distance_m is None:
        return None
    try:
        d = float(distance_m)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return d if math.isfinite(d) and d > 0.0 else None


def _resize_to(image: NDArray[np.uint8], scale: float) -> tuple[NDArray[np.uint8], float, float]:
    """(resized image, actual sx, actual sy); dsize given explicitly so the map is the size ratio."""
    h, w = image.shape[:2]
    size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    if size == (w, h):
        return image, 1.0, 1.0
    out = cv2.resize(image, size, interpolation=cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR)
    return out, size[0] / w, size[1] / h


@dataclass(frozen=True, eq=False)
class Detection:
    """The best template match of one search.

    Attributes
    ----------
    score : float
        Normalised correlation coefficient of the best match at full resolution, in [-1, 1].
    detected : bool
        ``score >= threshold`` (thesis alpha).
    scale : float
        Image pyramid scale of the match (the object appears ``1 / scale`` times the template).
    box : tuple of float
        (x, y, width, height) of the matched box in image pixels (full resolution).
    homography : ndarray (3, 3)
        Full-resolution template pixels to image pixels implied by the box (a scaling and
        translation); the initial guess for ECC.
    levels_searched : int
        How many (level, window) matchTemplate calls were made (for the benchmark).
    """

    score: float
    detected: bool
    scale: float
    box: tuple[float, float, float, float]
    homography: NDArray[np.float64]
    levels_searched: int


class TemplateDetector:
    """Template matching detector for one object in one camera.

    Parameters
    ----------
    template : Template
        The object.
    camera : CameraModel
        Gives fx to size the matching template for ``max_distance_m``.
    max_distance_m : float
        Farthest distance at which the object must be found: the matching template is as wide as
        the object appears there (``fx * width / max_distance_m`` px).
    levels : int
        Levels of the exhaustive pyramid (thesis: 25).
    scale_range : (float, float)
        Image scales of the pyramid (thesis: 0.1 to 1).
    threshold : float
        Detection threshold on the normalised correlation (thesis alpha = 0.8).
    coarse_factor : int
        Down-sampling of image and template in the fast search's coarse stage.
    coarse_ratio : float
        Ratio between consecutive coarse scales.
    coarse_threshold : float
        Coarse peaks below this are not refined.
    candidates : int
        Coarse peaks refined at full resolution.
    fine_scales : int
        Scales tried around each candidate at full resolution.
    distance_tolerance : float
        With a predicted distance d, scales for distances in ``[d / tol, d * tol]`` are searched.
    """

    def __init__(
        self,
        template: Template,
        camera: CameraModel,
        *,
        max_distance_m: float = 4.5,
        levels: int = 25,
        scale_range: tuple[float, float] = (0.1, 1.0),
        threshold: float = 0.8,
        coarse_factor: int = 2,
        coarse_ratio: float = 1.12,
        coarse_threshold: float = 0.55,
        candidates: int = 4,
        fine_scales: int = 5,
        distance_tolerance: float = 1.4,
    ) -> None:
        lo, hi = (float(v) for v in scale_range)
        if not (0.0 < lo < hi <= 1.0):
            raise ValueError(f"TemplateDetector: scale_range must satisfy 0 < lo < hi <= 1; got {scale_range}")
        if max_distance_m <= 0.0 or levels < 2 or coarse_factor < 1 or coarse_ratio <= 1.0 or candidates < 1:
            raise ValueError(
                "TemplateDetector: need max_distance_m > 0, levels >= 2, coarse_factor >= 1, coarse_ratio > 1, "
                f"candidates >= 1; got {max_distance_m}, {levels}, {coarse_factor}, {coarse_ratio}, {candidates}"
            )
        self.template = template
        self.camera = camera
        self.max_distance_m = float(max_distance_m)
        self.scale_range = (lo, hi)
        self.levels = int(levels)
        self.threshold = float(threshold)
        self.coarse_factor = int(coarse_factor)
        self.coarse_ratio = float(coarse_ratio)
        self.coarse_threshold = float(coarse_threshold)
        self.candidates = int(candidates)
        self.fine_scales = int(fine_scales)
        self.distance_tolerance = float(distance_tolerance)
        width_px = camera.fx * template.size_m[0] / self.max_distance_m
        width_px = int(round(width_px))
        if width_px < 16:
            raise ValueError(
                f"TemplateDetector({template.name}): the object is only {width_px} px wide at "
                f"{max_distance_m} m; lower max_distance_m"
            )
        if width_px > template.width_px:
            raise ValueError(
                f"TemplateDetector({template.name}): the template ({template.width_px} px) is narrower than the "
                f"object appears at {max_distance_m} m ({width_px} px); raise max_distance_m or give a larger template"
            )
        small = template.resized(width_px)
        self.match_template: NDArray[np.uint8] = small.image
        self._s_tpl = pixel_scaling(small.width_px / template.width_px, small.height_px / template.height_px)
        coarse_w = max(8, int(round(width_px / self.coarse_factor)))
        self.coarse_template: NDArray[np.uint8] = template.resized(coarse_w).image

    # ------------------------------------------------------------------ geometry
    def scale_for_distance(self, distance_m: float) -> float:
        """Pyramid scale at which an object at ``distance_m`` appears at the template's size."""
        return float(distance_m) / self.max_distance_m

    def distance_for_scale(self, scale: float) -> float:
        """Distance (m) of a fronto-parallel object matched at pyramid ``scale``."""
        return float(scale) * self.max_distance_m

    def exhaustive_scales(self) -> NDArray[np.float64]:
        """The thesis' pyramid: ``levels`` scales uniformly in ``scale_range``."""
        return np.linspace(self.scale_range[0], self.scale_range[1], self.levels)

    def coarse_scales(self, predicted_distance: float | None = None) -> NDArray[np.float64]:
        """Geometric scales of the coarse stage, narrowed around a predicted distance (m) if given;
        a distance that is not finite and positive is ignored (`usable_distance`)."""
        lo, hi = self.scale_range
        predicted_distance = usable_distance(predicted_distance)
        if predicted_distance is not None:
            s = self.scale_for_distance(predicted_distance)
            lo, hi = max(lo, s / self.distance_tolerance), min(hi, s * self.distance_tolerance)
            if lo > hi:  # predicted outside the searchable range: search the nearest end
                lo = hi = min(max(s, self.scale_range[0]), self.scale_range[1])
        n = max(1, int(math.ceil(math.log(hi / lo) / math.log(self.coarse_ratio))) + 1)
        return np.geomspace(lo, hi, n) if n > 1 else np.array([lo])

    def _detection(self, score: float, scale_xy: tuple[float, float], x: float, y: float, calls: int) -> Detection:
        sx, sy = scale_xy
        # match-template px -> level px (translation) -> full image px (undo the resize)
        h = np.linalg.inv(pixel_scaling(sx, sy)) @ pixel_translation(x, y) @ self._s_tpl
        th, tw = self.match_template.shape
        corners = np.array([[-0.5, -0.5], [tw - 0.5, th - 0.5]])
        full = (corners + np.array([x, y]) + 0.5) / np.array([sx, sy]) - 0.5
        box = (float(full[0, 0]), float(full[0, 1]), float(full[1, 0] - full[0, 0]), float(full[1, 1] - full[0, 1]))
        return Detection(float(score), bool(score >= self.threshold), 0.5 * (sx + sy), box, h / h[2, 2], calls)

    def _no_detection(self, calls: int) -> Detection:
        return Detection(-1.0, False, 0.0, (0.0, 0.0, 0.0, 0.0), np.eye(3), calls)

    # ------------------------------------------------------------------ searches
    def detect_exhaustive(self, image: NDArray[np.uint8]) -> Detection:
        """The thesis' search over every position of every level (grayscale uint8 image)."""
        th, tw = self.match_template.shape
        best: tuple[float, tuple[float, float], int, int] | None = None
        calls = 0
        for s in self.exhaustive_scales():
            level, sx, sy = _resize_to(image, s)
            if level.shape[0] < th or level.shape[1] < tw:
                continue
            res = cv2.matchTemplate(level, self.match_template, cv2.TM_CCOEFF_NORMED)
            calls += 1
            _, score, _, loc = cv2.minMaxLoc(res)
            if best is None or score > best[0]:
                best = (score, (sx, sy), loc[0], loc[1])
        if best is None:
            return self._no_detection(calls)
        return self._detection(best[0], best[1], best[2], best[3], calls)

    def detect_candidates(
        self, image: NDArray[np.uint8], *, predicted_distance: float | None = None
    ) -> list[Detection]:
        """Coarse-to-fine search (module docstring): the refined candidates, best score first.

        A caller that verifies detections (the tracker refines each by ECC) can try them in order,
        so that a look-alike scoring higher at template resolution does not hide the object.
        """
        c = self.coarse_factor
        small, csx, csy = _resize_to(image, 1.0 / c)
        cth, ctw = self.coarse_template.shape
        th, tw = self.match_template.shape
        peaks: list[tuple[float, float, float, float]] = []  # (score, scale, x_full, y_full) box centre
        calls = 0
        for s in self.coarse_scales(predicted_distance):
            level, sx, sy = _resize_to(small, s)
            if level.shape[0] < cth or level.shape[1] < ctw:
                continue
            res = cv2.matchTemplate(level, self.coarse_template, cv2.TM_CCOEFF_NORMED)
            calls += 1
            for _ in range(2):
                _, score, _, loc = cv2.minMaxLoc(res)
                if score < self.coarse_threshold:
                    break
                # box centre in full-resolution pixels
                cx = ((loc[0] + ctw / 2.0) / sx) / csx
                cy = ((loc[1] + cth / 2.0) / sy) / csy
                peaks.append((score, s, cx, cy))
                x0, y0 = max(0, loc[0] - ctw // 2), max(0, loc[1] - cth // 2)
                res[y0 : loc[1] + cth // 2 + 1, x0 : loc[0] + ctw // 2 + 1] = -1.0
        # Non-maximum suppression across levels: one candidate per object-sized neighbourhood.
        peaks.sort(key=lambda p: -p[0])
        chosen: list[tuple[float, float, float, float]] = []
        for p in peaks:
            radius = 0.5 * tw / p[1]
            if all(math.hypot(p[2] - q[2], p[3] - q[3]) > 0.5 * radius for q in chosen):
                chosen.append(p)
            if len(chosen) >= self.candidates:
                break
        img_h, img_w = image.shape[:2]
        found: list[Detection] = []
        for _, s, cx, cy in chosen:
            best: Detection | None = None
            for sf in np.geomspace(s / self.coarse_ratio, s * self.coarse_ratio, self.fine_scales):
                if not (self.scale_range[0] * 0.95 <= sf <= 1.0):
                    continue
                # full-resolution window: the object box at this scale plus a few level pixels
                half_w = (tw / 2.0 + 3.0 * c) / sf
                half_h = (th / 2.0 + 3.0 * c) / sf
                x0 = int(max(0, math.floor(cx - half_w)))
                y0 = int(max(0, math.floor(cy - half_h)))
                x1 = int(min(img_w, math.ceil(cx + half_w) + 1))
                y1 = int(min(img_h, math.ceil(cy + half_h) + 1))
                level, sx, sy = _resize_to(image[y0:y1, x0:x1], sf)
                if level.shape[0] < th or level.shape[1] < tw:
                    continue
                res = cv2.matchTemplate(level, self.match_template, cv2.TM_CCOEFF_NORMED)
                calls += 1
                _, score, _, loc = cv2.minMaxLoc(res)
                if best is None or score > best.score:
                    det = self._detection(score, (sx, sy), loc[0], loc[1], 0)
                    hh = pixel_translation(x0, y0) @ det.homography  # crop -> full image pixels
                    bx, by, bw, bh = det.box
                    best = Detection(det.score, det.detected, det.scale, (bx + x0, by + y0, bw, bh), hh / hh[2, 2], 0)
            if best is not None:
                found.append(best)
        found.sort(key=lambda d: -d.score)
        return [Detection(d.score, d.detected, d.scale, d.box, d.homography, calls) for d in found]

    def detect(self, image: NDArray[np.uint8], *, predicted_distance: float | None = None) -> Detection:
        """Coarse-to-fine search (module docstring); same result type as `detect_exhaustive`."""
        found = self.detect_candidates(image, predicted_distance=predicted_distance)
        return found[0] if found else self._no_detection(0)
