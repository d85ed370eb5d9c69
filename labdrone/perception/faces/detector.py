"""Face detection: dlib's HOG + linear SVM frontal face detector (thesis §4.4.3, Dalal & Triggs).

`FaceDetector.detect` searches a whole grayscale image; `FaceDetector.detect_near` searches only an
enlarged region around where the face is expected, resampled so that the face appears at about
`FaceDetector.roi_face_px` pixels: the detector's 80 x 80 window then scans a few pyramid levels of a
small image instead of the whole frame (the tracking of §4.4.3: "face detection to a neighbouring
region of the last detected face").

The detector's window is 80 x 80 px: it finds faces from about 80 px wide at ``upsample=0`` and
about 40 px at ``upsample=1`` (4 times the cost). It is trained for frontal faces; a face turned far
enough is lost, and the tracker then searches the whole frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import dlib
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.template import to_gray

__all__ = ["FaceBox", "FaceDetector", "MIN_FACE_PX"]

MIN_FACE_PX = 80  # width of dlib's HOG detection window


@dataclass(frozen=True)
class FaceBox:
    """A face bounding box in image pixels (pixel centres at integers).

    Attributes
    ----------
    left, top, right, bottom : float
        Box edges (px), dlib's convention: ``right - left + 1`` is the width of the window.
    score : float
        Detector SVM score (> 0 detected at the default threshold; nan for a predicted box).
    """

    left: float
    top: float
    right: float
    bottom: float
    score: float = math.nan

    @property
    def width(self) -> float:
        return self.right - self.left + 1.0

    @property
    def height(self) -> float:
        return self.bottom - self.top + 1.0

    @property
    def centre(self) -> NDArray[np.float64]:
        """(2,) box centre (px)."""
        return np.array([0.5 * (self.left + self.right), 0.5 * (self.top + self.bottom)])

    @property
    def area(self) -> float:
        return self.width * self.height

    def to_dlib(self) -> "dlib.rectangle":
        return dlib.rectangle(int(round(self.left)), int(round(self.top)), int(round(self.right)),
                              int(round(self.bottom)))

    @classmethod
    def around(cls, centre: Any, width: float, *, score: float = math.nan) -> "FaceBox":
        """The square box of ``width`` px centred on ``centre`` (2,) px."""
        cx, cy = (float(v) for v in centre)
        h = 0.5 * (float(width) - 1.0)
        return cls(cx - h, cy - h, cx + h, cy + h, score)


class FaceDetector:
    """dlib's HOG frontal face detector over a whole image or near an expected face.

    Parameters
    ----------
    upsample : int
        Times the whole image is doubled before a full search (0: faces from 80 px; 1: from 40 px,
        four times slower).
    threshold : float
        SVM score threshold of the whole-image search. dlib's default is 0; 0.3 here because a
        false face found there would then be tracked (real frontal faces score 1-2; scores of
        0.1 appear on textures, e.g. the patch on the astronaut's suit).
    roi_threshold : float
        Threshold of `detect_near`, where a face is expected (dlib's 0: keeps a turning face longer).
    roi_margin : float
        Side of the region searched by `detect_near`, in expected face widths.
    roi_face_px : float
        Width (px) the expected face is resampled to for `detect_near` (above the 80 px window so
        that a face that shrank by up to 10 % is still found).
    """

    def __init__(self, *, upsample: int = 0, threshold: float = 0.3, roi_threshold: float = 0.0,
                 roi_margin: float = 1.6, roi_face_px: float = 90.0) -> None:
        if int(upsample) != upsample or not 0 <= upsample <= 2:
            raise ValueError(f"FaceDetector.upsample must be 0, 1 or 2; got {upsample!r}")
        if not roi_margin >= 1.2:
            raise ValueError(f"FaceDetector.roi_margin must be >= 1.2 face widths; got {roi_margin!r}")
        if not roi_face_px >= MIN_FACE_PX:
            raise ValueError(f"FaceDetector.roi_face_px must be >= {MIN_FACE_PX} px (the HOG window); got {roi_face_px!r}")
        self.upsample = int(upsample)
        self.threshold = float(threshold)
        self.roi_threshold = float(roi_threshold)
        self.roi_margin = float(roi_margin)
        self.roi_face_px = float(roi_face_px)
        self._hog = dlib.get_frontal_face_detector()

    def detect(self, image: Any) -> list[FaceBox]:
        """All faces in a uint8 grayscale or BGR image of any size, best score first.

        An image smaller than the detection window gives an empty list; a wrong dtype or shape
        raises ValueError (from `to_gray`).
        """
        gray = _gray(image)
        if min(gray.shape) * 2 ** self.upsample < MIN_FACE_PX:
            return []
        return self._run(gray, self.upsample, self.threshold, 0.0, 0.0, 1.0)

    def detect_near(self, image: Any, expected: FaceBox) -> list[FaceBox]:
        """Faces in the region of ``roi_margin`` expected widths around ``expected``, in full-image
        pixels, best score first; the image is cropped, then resampled so that a face of the
        expected width is ``roi_face_px`` wide."""
        gray = _gray(image)
        side = self.roi_margin * expected.width
        cx, cy = expected.centre
        x0, y0 = max(0, int(math.floor(cx - 0.5 * side))), max(0, int(math.floor(cy - 0.5 * side)))
        x1 = min(gray.shape[1], int(math.ceil(cx + 0.5 * side)) + 1)
        y1 = min(gray.shape[0], int(math.ceil(cy + 0.5 * side)) + 1)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return []
        scale = self.roi_face_px / expected.width
        crop = gray[y0:y1, x0:x1]
        w, h = max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale))
        if min(w, h) < MIN_FACE_PX:
            return []
        small = cv2.resize(crop, (w, h), interpolation=cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR)
        return self._run(small, 0, self.roi_threshold, float(x0), float(y0), crop.shape[1] / w)

    def _run(self, gray: NDArray[np.uint8], upsample: int, threshold: float, x0: float, y0: float,
             scale: float) -> list[FaceBox]:
        rects, scores, _ = self._hog.run(np.ascontiguousarray(gray), upsample, threshold)
        boxes = []
        for r, s in zip(rects, scores):
            # a pixel centre u in the resampled image is at (u + 0.5) * scale - 0.5 in the crop
            boxes.append(FaceBox(x0 + (r.left() + 0.5) * scale - 0.5, y0 + (r.top() + 0.5) * scale - 0.5,
                                 x0 + (r.right() + 0.5) * scale - 0.5, y0 + (r.bottom() + 0.5) * scale - 0.5,
                                 float(s)))
        return sorted(boxes, key=lambda b: -b.score)


def _gray(image: Any) -> NDArray[np.uint8]:
    return to_gray(image, name="face detector image")
