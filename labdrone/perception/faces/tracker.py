"""Face tracking by searching near the last face, then 68 landmarks (thesis §4.4.3).

Per frame (`FaceTracker.process`):

- not tracking (first frame, after a loss): HOG detection over the whole frame; of several faces
  the one nearest the face tracked last (if it was lost at most ``reacquire_frames`` ago), else the
  largest;
- tracking: detection in an enlarged region around the face expected from the previous landmarks
  (`FaceDetector.detect_near`, resampled so the face is about 90 px wide: a few milliseconds instead
  of tens); of several faces there the nearest. If none is found, the whole frame is searched in
  the same frame, as §4.4.3 prescribes; if that finds none, the face is lost;
- with ``detect_every = n > 1``, only every n-th tracked frame runs the detector; in between, the
  box is predicted from the previous landmarks (the box-to-landmarks relation of the last detection
  and the landmarks' motion) and the predictor's landmarks are accepted when they stay consistent
  with that box (shift, scale), else the detector runs in that frame. A face that leaves the view is
  then noticed at the next detection, at most n - 1 frames late.

The landmarks come from dlib's shape predictor on the chosen box. ``faces_seen`` counts the faces
the detector found in the region it searched in this frame (1 on a frame without detection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labdrone.perception.faces.detector import FaceBox, FaceDetector
from labdrone.perception.faces.landmarks import LandmarkPredictor
from labdrone.perception.template import to_gray

__all__ = ["FaceSearch", "FaceObservation", "FaceTrackerParams", "FaceTracker", "landmark_frame"]

# Landmarks that move little with expressions (nose and eyes) anchor the predicted box.
_ANCHOR = np.arange(27, 48)


class FaceSearch(Enum):
    """Where the face of this frame was looked for."""

    FULL = "full"  # detection over the whole frame
    ROI = "roi"  # detection near the previous face
    LANDMARKS = "landmarks"  # box predicted from the previous landmarks, no detection
    NONE = "none"  # no search (unusable image)


@dataclass(frozen=True, eq=False)
class FaceObservation:
    """The face found in one frame.

    Attributes
    ----------
    found : bool
        A face was found and its landmarks predicted.
    landmarks : ndarray (68, 2) or None
        dlib landmark pixels (x, y) of the face (None when not found).
    box : FaceBox or None
        The box the landmarks were predicted from.
    faces_seen : int
        Faces the detector found in the searched region this frame (1 when no detection ran).
    search : FaceSearch
        How the face was searched.
    reason : str
        Why no face was found ("" when found).
    """

    found: bool
    landmarks: NDArray[np.float64] | None
    box: FaceBox | None
    faces_seen: int
    search: FaceSearch
    reason: str = ""


@dataclass(frozen=True)
class FaceTrackerParams:
    """Options of `FaceTracker`.

    Attributes
    ----------
    detect_every : int
        While tracking, the detector runs near the face every ``detect_every``-th frame (1: every
        frame, as in §4.4.3); in between the box is predicted from the landmarks.
    max_shift_fraction : float
        A predicted box is kept when the landmarks found in it are centred within this fraction of
        the box width of where the box expected them.
    max_scale_change : float
        ... and their size changed by less than this fraction since the previous frame.
    reacquire_frames : int
        After a loss, a full-frame detection prefers the face nearest the lost one for this many
        frames, then the largest.
    relation_gain : float
        Weight of a new detection in the running box-to-landmarks relation (0-1).
    """

    detect_every: int = 1
    max_shift_fraction: float = 0.2
    max_scale_change: float = 0.15
    reacquire_frames: int = 30
    relation_gain: float = 0.5

    def __post_init__(self) -> None:
        if int(self.detect_every) != self.detect_every or self.detect_every < 1:
            raise ValueError(f"FaceTrackerParams.detect_every must be an integer >= 1; got {self.detect_every!r}")
        if not (0.0 < self.max_shift_fraction < 1.0 and 0.0 < self.max_scale_change < 1.0):
            raise ValueError("FaceTrackerParams.max_shift_fraction and max_scale_change must be in (0, 1); got "
                             f"{self.max_shift_fraction!r}, {self.max_scale_change!r}")
        if not 0.0 < self.relation_gain <= 1.0:
            raise ValueError(f"FaceTrackerParams.relation_gain must be in (0, 1]; got {self.relation_gain!r}")


def landmark_frame(landmarks: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """(centre (2,) px, size px) of a face from its nose and eye landmarks: their centroid and RMS
    distance from it (both nearly unchanged by expressions)."""
    a = landmarks[_ANCHOR]
    c = a.mean(axis=0)
    return c, float(np.sqrt(np.mean(np.sum((a - c) ** 2, axis=1))))


class FaceTracker:
    """Detects, tracks and landmarks one face per frame (thesis §4.4.3).

    Parameters
    ----------
    detector : FaceDetector, optional
        Default ``FaceDetector()``.
    predictor : LandmarkPredictor, optional
        Default ``LandmarkPredictor()`` (loads the shipped model, about a second).
    params : FaceTrackerParams, optional
        Options.
    """

    def __init__(self, detector: FaceDetector | None = None, predictor: LandmarkPredictor | None = None, *,
                 params: FaceTrackerParams | None = None) -> None:
        self.detector = detector if detector is not None else FaceDetector()
        self.predictor = predictor if predictor is not None else LandmarkPredictor()
        self.params = params or FaceTrackerParams()
        self._offset = np.zeros(2)  # (box centre - landmark centre) / landmark size
        self._ratio = math.nan  # box width / landmark size
        self._landmarks: NDArray[np.float64] | None = None
        self._velocity = np.zeros(2)
        self._since_detection = 0
        self._force_detection = False
        self._last_lost: tuple[FaceBox, int] | None = None
        self._frame = 0

    # ------------------------------------------------------------------ state
    @property
    def tracking(self) -> bool:
        return self._landmarks is not None

    def reset(self) -> None:
        """Forget the face: the next frame searches the whole image and takes the largest face."""
        self._landmarks = None
        self._ratio = math.nan
        self._velocity = np.zeros(2)
        self._last_lost = None
        self._force_detection = False

    def request_detection(self) -> None:
        """Run the detector near the face in the next frame (e.g. its pose was implausible)."""
        self._force_detection = True

    def expected_box(self) -> FaceBox | None:
        """The box where the face is expected in the next frame (None when not tracking)."""
        if self._landmarks is None:
            return None
        c, s = landmark_frame(self._landmarks)
        return FaceBox.around(c + self._velocity + self._offset * s, self._ratio * s)

    # ------------------------------------------------------------------ per frame
    def process(self, image: Any) -> FaceObservation:
        """The face of this frame (uint8 grayscale or BGR, any size).

        A frame without a face gives ``found=False`` with the reason; a wrong dtype or shape
        raises ValueError (the caller decides whether that is a fault of the frame).
        """
        gray = to_gray(image, name="face image")
        self._frame += 1
        expected = self.expected_box()
        if expected is None:
            return self._full(gray, None)
        p = self.params
        if p.detect_every > 1 and not self._force_detection and self._since_detection < p.detect_every - 1:
            obs = self._from_prediction(gray, expected)
            if obs is not None:
                return obs
        self._force_detection = False
        boxes = self.detector.detect_near(gray, expected)
        if boxes:
            return self._with_box(gray, _nearest(boxes, expected), len(boxes), FaceSearch.ROI)
        return self._full(gray, expected)

    # ------------------------------------------------------------------ internals
    def _full(self, gray: NDArray[np.uint8], expected: FaceBox | None) -> FaceObservation:
        boxes = self.detector.detect(gray)
        if not boxes:
            return self._lose(expected, f"no face in the {gray.shape[1]}x{gray.shape[0]} frame")
        recent = expected
        if recent is None and self._last_lost is not None:
            box, lost_at = self._last_lost
            if self._frame - lost_at <= self.params.reacquire_frames:
                recent = box
        chosen = _nearest(boxes, recent) if recent is not None else max(boxes, key=lambda b: b.area)
        return self._with_box(gray, chosen, len(boxes), FaceSearch.FULL)

    def _with_box(self, gray: NDArray[np.uint8], box: FaceBox, seen: int, search: FaceSearch) -> FaceObservation:
        landmarks = self.predictor.predict(gray, box)
        c, s = landmark_frame(landmarks)
        if not (s > 0.0 and math.isfinite(s)):
            return self._lose(box, "degenerate landmarks")
        offset, ratio = (box.centre - c) / s, box.width / s
        if math.isnan(self._ratio):
            self._offset, self._ratio = offset, ratio
        else:
            g = self.params.relation_gain
            self._offset = (1.0 - g) * self._offset + g * offset
            self._ratio = (1.0 - g) * self._ratio + g * ratio
        self._update(landmarks)
        self._since_detection = 0
        return FaceObservation(True, _frozen(landmarks), box, seen, search)

    def _from_prediction(self, gray: NDArray[np.uint8], expected: FaceBox) -> FaceObservation | None:
        if self._landmarks is None:
            return None
        _, s_prev = landmark_frame(self._landmarks)
        landmarks = self.predictor.predict(gray, expected)
        c, s = landmark_frame(landmarks)
        c_expected = expected.centre - self._offset * s_prev
        shift = float(np.linalg.norm(c - c_expected)) / expected.width
        if shift > self.params.max_shift_fraction or abs(s / s_prev - 1.0) > self.params.max_scale_change:
            return None
        self._update(landmarks)
        self._since_detection += 1
        return FaceObservation(True, _frozen(landmarks), expected, 1, FaceSearch.LANDMARKS)

    def _update(self, landmarks: NDArray[np.float64]) -> None:
        if self._landmarks is not None:
            c0, s0 = landmark_frame(self._landmarks)
            c1, _ = landmark_frame(landmarks)
            v = c1 - c0
            n = float(np.linalg.norm(v))
            limit = 0.3 * self._ratio * s0  # a third of a box: beyond, the motion is not believed
            self._velocity = v if n <= limit else v * (limit / n)
        else:
            self._velocity = np.zeros(2)
        self._landmarks = landmarks

    def _lose(self, last: FaceBox | None, reason: str) -> FaceObservation:
        if last is not None:
            self._last_lost = (last, self._frame)
        self._landmarks = None
        self._velocity = np.zeros(2)
        self._ratio = math.nan
        return FaceObservation(False, None, None, 0, FaceSearch.FULL, reason)


def _nearest(boxes: list[FaceBox], expected: FaceBox) -> FaceBox:
    return min(boxes, key=lambda b: float(np.linalg.norm(b.centre - expected.centre)))


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)
    return a
