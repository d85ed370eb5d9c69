"""Facial cues for the student's affect (thesis §4.4.5, §4.6.2): brow lowering (AU4), smile, head speed.

The thesis detects AU4 and the smile by SVMs on CANDIDE animation parameters over a sliding window
(§4.4.5); no data set to train such classifiers honestly exists here, so the cues are the standard
geometric measures on the 68 landmarks, scored as a change from a per-person neutral baseline:

- landmarks are first *frontalised*: each landmark's ray is intersected with the plane, fixed to the
  head at the pose of this frame, at that landmark's depth in the mean 3D model; the (x, y) of the
  intersection in the head frame H is the landmark as a frontal camera would see it. Pitch thus no
  longer shortens the brow-to-eye distances, nor yaw the mouth width (to first order);
- all distances are divided by the outer-eye-corner distance (dlib 36-45, the inter-ocular distance);
- AU4 (brow lowerer): the mean of the drops of (a) the brows' height above the eye line (brows 17-26
  against the four eye corners 36, 39, 42, 45, not the lids, which blinks move) and (b) the
  inner-brow to inner-eye-corner distances (21-39, 22-42);
- smile (AU12, lip corner puller): the increase of the mouth width (48-54) plus the rise of the lip
  corners towards the eye line. The reference measure lifts the corners against the 51-57 midline;
  the eye line is used because a dropping jaw (speech) moves 57 down and would read as a lift;
- an event (`HysteresisEvent`) switches on when the score, averaged over a short window, stays above
  its onset threshold for a minimum duration, and off when it stays below half of it as long; the
  onset threshold is the larger of a fixed minimum and a multiple of the score's spread over the
  neutral baseline, so that neutral noise gives no event;
- head speed (`HeadMotion`): least-squares slopes of the head position (m/s) and of the rotation
  vector (rad/s) over a short window of poses (eq. 4.17's V_t and V_r).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from labdrone.perception.camera import CameraModel
from labdrone.perception.faces.head_pose import HeadPose
from labdrone.perception.faces.model import N_LANDMARKS, mean68_depths

__all__ = [
    "ExpressionMeasures",
    "NeutralBaseline",
    "HysteresisEvent",
    "HeadMotion",
    "frontalise",
    "expression_measures",
    "au4_change",
    "smile_change",
    "neutral_baseline",
    "window_mean",
]

_EYE_CORNERS = np.array([36, 39, 42, 45])
_BROWS = np.arange(17, 27)


@dataclass(frozen=True)
class ExpressionMeasures:
    """Geometric measures of one frame's frontalised landmarks, in inter-ocular distances.

    Attributes
    ----------
    brow_height : float
        Mean height of the brows (17-26) above the eye-corner line (36, 39, 42, 45).
    inner_brow : float
        Mean of the distances 21-39 and 22-42 (inner brow to inner eye corner).
    mouth_width : float
        Distance 48-54 (lip corners).
    corner_height : float
        Mean height of the lip corners (48, 54) below the eye-corner line.
    interocular_m : float
        Outer-eye-corner distance (m, in the model's scale) the others are divided by.
    """

    brow_height: float
    inner_brow: float
    mouth_width: float
    corner_height: float
    interocular_m: float


@dataclass(frozen=True)
class NeutralBaseline:
    """A person's neutral face over the baseline window.

    Attributes
    ----------
    measures : ExpressionMeasures
        Mean of each measure over the window.
    au4_sigma, smile_sigma : float
        Standard deviation of the window-averaged AU4 and smile scores over the window (the noise
        an event must rise above).
    n_frames : int
        Frames in the window.
    duration_s : float
        Time spanned by the window (s).
    """

    measures: ExpressionMeasures
    au4_sigma: float
    smile_sigma: float
    n_frames: int
    duration_s: float


def frontalise(ideal_px: Any, pose: HeadPose, camera: CameraModel) -> NDArray[np.float64]:
    """(68, 2) head-frame (x, y) (m) of 68 landmarks given in ideal pinhole pixels (68, 2).

    Each landmark's ray is intersected with the plane z_H = depth of that landmark in the mean
    model (`mean68_depths`), at the head pose of the frame. Rays (nearly) parallel to the plane
    give nan.
    """
    p = np.asarray(ideal_px, dtype=float)
    if p.shape != (N_LANDMARKS, 2):
        raise ValueError(f"frontalise: ideal_px must be (68, 2) px; got shape {p.shape}")
    rays = np.column_stack([(p[:, 0] - camera.cx) / camera.fx, (p[:, 1] - camera.cy) / camera.fy, np.ones(N_LANDMARKS)])
    r, t = pose.rotation, pose.translation
    n = r[:, 2]  # the head's z axis in the camera frame
    denom = rays @ n
    # plane: n . (X - t) = depth  ->  X = lam * ray with lam = (depth + n . t) / (n . ray)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(np.abs(denom) > 1e-6, (mean68_depths() + float(n @ t)) / denom, np.nan)
    x_cam = lam[:, None] * rays
    return ((x_cam - t) @ r)[:, :2]


def expression_measures(frontal_xy: Any) -> ExpressionMeasures:
    """The `ExpressionMeasures` of frontalised landmarks (68, 2) (head frame, y down)."""
    f = np.asarray(frontal_xy, dtype=float)
    if f.shape != (N_LANDMARKS, 2):
        raise ValueError(f"expression_measures: frontal_xy must be (68, 2); got shape {f.shape}")
    iod = float(np.linalg.norm(f[45] - f[36]))
    if not (iod > 0.0 and math.isfinite(iod)):
        raise ValueError(f"expression_measures: the outer eye corners coincide or are not finite ({iod!r})")
    eye_y = float(np.mean(f[_EYE_CORNERS, 1]))
    return ExpressionMeasures(
        brow_height=(eye_y - float(np.mean(f[_BROWS, 1]))) / iod,
        inner_brow=0.5 * (float(np.linalg.norm(f[21] - f[39])) + float(np.linalg.norm(f[22] - f[42]))) / iod,
        mouth_width=float(np.linalg.norm(f[54] - f[48])) / iod,
        corner_height=(0.5 * (f[48, 1] + f[54, 1]) - eye_y) / iod,
        interocular_m=iod,
    )


def au4_change(m: ExpressionMeasures, neutral: ExpressionMeasures) -> float:
    """Brow lowering relative to neutral (inter-ocular distances; > 0 lowered)."""
    return 0.5 * ((neutral.brow_height - m.brow_height) + (neutral.inner_brow - m.inner_brow))


def smile_change(m: ExpressionMeasures, neutral: ExpressionMeasures) -> float:
    """Mouth widening plus lip-corner rise relative to neutral (inter-ocular distances; > 0 smile)."""
    return (m.mouth_width - neutral.mouth_width) + (neutral.corner_height - m.corner_height)


def window_mean(times: NDArray[np.float64], values: NDArray[np.float64], window_s: float) -> NDArray[np.float64]:
    """Trailing mean of ``values`` over ``window_s`` seconds at each of the (sorted) ``times``."""
    t = np.asarray(times, dtype=float)
    v = np.asarray(values, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(v)])
    start = np.searchsorted(t, t - window_s, side="right")
    idx = np.arange(len(t)) + 1
    return (c[idx] - c[start]) / (idx - start)


def neutral_baseline(times: Any, measures: list[ExpressionMeasures], *, window_s: float) -> NeutralBaseline:
    """The `NeutralBaseline` of measures at ``times`` (s, increasing) of a neutral segment; the
    score spreads are those of the scores averaged over ``window_s`` as the events see them."""
    t = np.asarray(times, dtype=float)
    if len(measures) < 2 or t.shape != (len(measures),):
        raise ValueError(f"neutral_baseline: need >= 2 measures with one time each; got {len(measures)} and {t.shape}")
    mean = ExpressionMeasures(*(float(np.mean([getattr(m, k) for m in measures]))
                                for k in ("brow_height", "inner_brow", "mouth_width", "corner_height", "interocular_m")))
    au4 = window_mean(t, np.array([au4_change(m, mean) for m in measures]), window_s)
    smile = window_mean(t, np.array([smile_change(m, mean) for m in measures]), window_s)
    return NeutralBaseline(mean, float(np.std(au4)), float(np.std(smile)), len(measures), float(t[-1] - t[0]))


class HysteresisEvent:
    """An on/off cue from a noisy score: window mean, hysteresis, minimum duration.

    Parameters
    ----------
    on : float
        Onset threshold on the window-averaged score.
    off : float
        Offset threshold (below ``on``).
    min_duration_s : float
        The averaged score must stay above ``on`` (below ``off``) this long to switch on (off).
    window_s : float
        Length of the trailing average (s).
    max_gap_s : float
        A gap in the scores (no face, no pose) longer than this resets the event to off.
    """

    def __init__(self, *, on: float, off: float, min_duration_s: float, window_s: float, max_gap_s: float = 0.5) -> None:
        if not (math.isfinite(on) and math.isfinite(off) and off < on):
            raise ValueError(f"HysteresisEvent: need finite off < on; got on={on!r}, off={off!r}")
        if not (min_duration_s >= 0.0 and window_s > 0.0 and max_gap_s > 0.0):
            raise ValueError("HysteresisEvent: min_duration_s must be >= 0, window_s and max_gap_s > 0; got "
                             f"{min_duration_s!r}, {window_s!r}, {max_gap_s!r}")
        self.on, self.off = float(on), float(off)
        self.min_duration_s, self.window_s, self.max_gap_s = float(min_duration_s), float(window_s), float(max_gap_s)
        self._samples: deque[tuple[float, float]] = deque()
        self.reset()

    def reset(self) -> None:
        self._samples.clear()
        self.active = False
        self.onset_t = math.nan
        self._since = math.nan  # when the averaged score crossed the threshold being waited on
        self.score = math.nan

    def update(self, t: float, value: float | None) -> bool:
        """Add the score at time ``t`` (s; None or nan when unknown); returns whether the event is on."""
        if value is None or not math.isfinite(value):
            if self._samples and t - self._samples[-1][0] > self.max_gap_s:
                self.reset()
            self.score = math.nan
            return self.active
        if self._samples and t - self._samples[-1][0] > self.max_gap_s:
            self.reset()
        self._samples.append((t, float(value)))
        while self._samples[0][0] <= t - self.window_s:
            self._samples.popleft()
        s = sum(v for _, v in self._samples) / len(self._samples)
        self.score = s
        crossing = s < self.off if self.active else s >= self.on
        if not crossing:
            self._since = math.nan
        elif math.isnan(self._since):
            self._since = t
        if crossing and t - self._since >= self.min_duration_s:
            self.active = not self.active
            if self.active:
                self.onset_t = self._since
            self._since = math.nan
        return self.active


class HeadMotion:
    """Head translation and rotation speed from the poses of the last ``window_s`` seconds.

    Parameters
    ----------
    window_s : float
        Length of the window (s).
    min_span_s : float
        The window's poses must span at least this long for a speed (nan before): slopes over a
        few frames are mostly landmark jitter.
    """

    def __init__(self, *, window_s: float = 0.5, min_span_s: float = 0.3) -> None:
        if not (window_s > 0.0 and 0.0 < min_span_s <= window_s):
            raise ValueError(f"HeadMotion: need 0 < min_span_s <= window_s; got {min_span_s!r}, {window_s!r}")
        self.window_s, self.min_span_s = float(window_s), float(min_span_s)
        # (t, position (3,), accumulated rotation vector (3,)); the rotation is integrated from the
        # frame-to-frame increments (camera frame), so it never wraps within a window
        self._poses: deque[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = deque()
        self._last_r: NDArray[np.float64] | None = None

    def reset(self) -> None:
        self._poses.clear()
        self._last_r = None

    def update(self, t: float, pose: HeadPose | None) -> tuple[float, float]:
        """(translation speed m/s, rotation speed rad/s) after adding the pose at time ``t`` (s);
        nan while the window is too short. ``pose=None`` (no face) empties the window."""
        if pose is None:
            self.reset()
            return math.nan, math.nan
        r = pose.rotation
        if self._last_r is None or not self._poses:
            acc = np.zeros(3)
        else:
            acc = self._poses[-1][2] + cv2.Rodrigues(r @ self._last_r.T)[0].reshape(3)
        self._last_r = r
        self._poses.append((t, pose.translation.copy(), acc))
        while self._poses[0][0] < t - self.window_s:
            self._poses.popleft()
        n = len(self._poses)
        if n < 3 or t - self._poses[0][0] < self.min_span_s:
            return math.nan, math.nan
        times = np.fromiter((p[0] for p in self._poses), float, n)
        data = np.array([np.concatenate([p[1], p[2]]) for p in self._poses])  # (n, 6)
        dt = times - times.mean()
        slope = dt @ (data - data.mean(axis=0)) / float(dt @ dt)  # least-squares slopes (6,)
        return float(np.linalg.norm(slope[:3])), float(np.linalg.norm(slope[3:]))
