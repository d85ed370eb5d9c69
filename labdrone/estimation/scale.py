"""Map-scale estimation from ultrasound and visual height changes (thesis §3.4.3, eq. 3.8-3.11).

A monocular map is known up to a scale ``lam``: a vertical displacement ``dz_v`` seen by the
visual source (map units) and the same displacement ``dz_m`` measured by the ultrasound (m) obey
``dz_v = lam dz_m`` (eq. 3.8), so ``lam`` is in map units per metre. With Gaussian noise on both
(sigma_v, sigma_m), the maximum-likelihood ``lam`` of eq. 3.9 has the closed form eq. 3.11 (the
thesis prints ``s_xx`` under the root; it is ``s_vv``, Engel et al. 2012):

    lam = (s_vv - s_mm + sign(s_vm) sqrt((s_vv - s_mm)^2 + 4 s_vm^2)) / (2 sigma_v^-1 sigma_m s_vm)
    s_vv = sigma_m^2 sum dz_v^2,  s_mm = sigma_v^2 sum dz_m^2,  s_vm = sigma_m sigma_v sum dz_v dz_m

Samples follow tum_ardrone (reference/tum-ardrone.md): an interval of 2-3 s of good tracking
gives one sample; navdata gaps over 80 ms, ultrasound jumps (a floor step), or a tracking loss
drop it; displacements under 0.1 m are dropped; outliers are samples whose own ratio
``dz_v / dz_m`` falls outside [0.2, 5] x the median ratio. Departures, named:

- only the vertical displacement is used (the thesis' eq. 3.8); tum adds horizontal displacements
  from integrated navdata velocities, which drift;
- the interval end points average both streams over the same window (thesis: the ultrasound is
  averaged over a small window), and at the same instants: the visual mean is taken over the
  frames in the window, the ultrasound over a quadratic fitted to its readings and evaluated at
  those frames' times (`MapScaleEstimator._averages`). Averaging only one stream, or the two
  over their own sample times, dates the two end values differently while the drone moves
  (8-40 ms here; on the simulator's up/down manoeuvre, seeds 1-20: a mean -0.66 % scale bias,
  -2.55 % for seed 3; paired, the mean is +0.01 % and the RMS 0.69 %, the SLAM drift's share);
- the ultrasound is a range along the body's -z axis; with the navdata roll and pitch it is
  projected to the world vertical (height over a level surface) before use, so a tilt that
  differs between the two ends of an interval (1/cos 10 deg = +1.5 %) does not enter ``dz_m``;
- `accuracy` is the jackknife relative standard error of ``lam`` (from the samples' own scatter,
  so it reflects the real noise rather than the assumed sigmas); ``good`` tests it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["ScaleSample", "MapScaleEstimator", "closed_form_scale"]


def _scale_from_sums(s_vv, s_mm, s_vm, sigma_v: float, sigma_m: float):
    """eq. 3.11 from the three sums (scalars or arrays of them); nan where s_vm = 0."""
    d = s_vv - s_mm
    with np.errstate(divide="ignore", invalid="ignore"):
        # eq. 3.11 (with s_vv under the root, the thesis' s_xx being a typo)
        return (d + np.copysign(np.sqrt(d * d + 4.0 * s_vm * s_vm), s_vm)) / (
            2.0 * sigma_m / sigma_v * s_vm)


def closed_form_scale(dz_v: np.ndarray, dz_m: np.ndarray, *, sigma_v: float, sigma_m: float) -> float:
    """Maximum-likelihood map scale (map units per metre) of paired displacements (thesis eq. 3.11).

    Parameters
    ----------
    dz_v : ndarray (n,)
        Visual displacements (map units).
    dz_m : ndarray (n,)
        Metric displacements of the same intervals (m).
    sigma_v, sigma_m : float
        Noise standard deviations of one visual (map units) and one metric (m) displacement.
    """
    dz_v = np.asarray(dz_v, dtype=float)
    dz_m = np.asarray(dz_m, dtype=float)
    if dz_v.shape != dz_m.shape or dz_v.ndim != 1 or dz_v.size == 0:
        raise ValueError(f"closed_form_scale: dz_v and dz_m must be two equal non-empty (n,) arrays; "
                         f"got shapes {dz_v.shape} and {dz_m.shape}")
    s_vv = sigma_m**2 * float(dz_v @ dz_v)
    s_mm = sigma_v**2 * float(dz_m @ dz_m)
    s_vm = sigma_m * sigma_v * float(dz_v @ dz_m)
    if s_vm == 0.0:
        return math.nan
    return float(_scale_from_sums(s_vv, s_mm, s_vm, sigma_v, sigma_m))


@dataclass(frozen=True)
class ScaleSample:
    """One accepted interval: visual (map units) and metric (m) vertical displacement."""

    t_start: float
    t_end: float
    dz_visual: float
    dz_metric: float

    @property
    def ratio(self) -> float:
        """The sample's own scale estimate ``dz_visual / dz_metric``."""
        return self.dz_visual / self.dz_metric


class MapScaleEstimator:
    """Estimates the map scale ``lam`` (map units per metre) from an up-and-down manoeuvre.

    Feed it every ultrasound reading (`add_altitude`: the range along the body -z axis, with the
    attitude it was measured at) and every visual height (`add_visual`: the camera height along
    the world vertical, in map units, with the tracking flag), each with its capture time.

    Parameters (keyword-only)
    ----------
    sigma_visual, sigma_metric : float
        Noise of one visual (map units) / metric (m) displacement (tum: 0.2, 0.01).
    interval_s : (float, float)
        Accepted interval length (s) of one sample (tum: 2-3 s).
    window_s : float
        Averaging window of the interval end points (s).
    max_gap_s : float
        A navdata or visual gap longer than this (s) drops the open interval (tum: 80 ms navdata).
    altitude_jump : float
        An ultrasound change (m) between consecutive readings above which the interval is dropped.
    min_displacement : float
        Smallest metric displacement (m) of a sample (tum: 0.1 m).
    outlier_band : (float, float)
        Kept ratios, as multiples of the median ratio (tum: 0.2-5).
    good_accuracy : float
        `good` needs `accuracy` (relative standard error) at most this.
    min_samples : int
        `good` needs at least this many kept samples.
    initial_scale : float
        `scale` before any sample.
    max_samples : int
        Oldest samples are forgotten beyond this.
    """

    def __init__(self, *, sigma_visual: float = 0.2, sigma_metric: float = 0.01,
                 interval_s: tuple[float, float] = (2.0, 3.0), window_s: float = 0.25,
                 max_gap_s: float = 0.08, altitude_jump: float = 0.11, min_displacement: float = 0.1,
                 outlier_band: tuple[float, float] = (0.2, 5.0), good_accuracy: float = 0.03,
                 min_samples: int = 4, initial_scale: float = 1.0, max_samples: int = 200) -> None:
        if not (sigma_visual > 0.0 and sigma_metric > 0.0):
            raise ValueError(f"MapScaleEstimator: sigmas must be > 0; got {sigma_visual!r}, {sigma_metric!r}")
        if not 0.0 < interval_s[0] < interval_s[1]:
            raise ValueError(f"MapScaleEstimator: interval_s must be 0 < min < max; got {interval_s!r}")
        self.sigma_visual = sigma_visual
        self.sigma_metric = sigma_metric
        self.interval_s = interval_s
        self.window_s = window_s
        self.max_gap_s = max_gap_s
        self.altitude_jump = altitude_jump
        self.min_displacement = min_displacement
        self.outlier_band = outlier_band
        self.good_accuracy = good_accuracy
        self.min_samples = min_samples
        self.initial_scale = initial_scale
        self.samples: deque[ScaleSample] = deque(maxlen=max_samples)
        self.rejected = {"gap": 0, "jump": 0, "tracking": 0, "small": 0, "length": 0}
        self.reset()

    def reset(self) -> None:
        """Forget every sample (a new map)."""
        self.samples.clear()
        self._alt: deque[tuple[float, float]] = deque()
        self._vis: deque[tuple[float, float]] = deque()
        self._start: tuple[float, float, float] | None = None  # (t, h_visual, h_metric)
        self._spoiled: str | None = None
        self._t_alt = math.nan
        self._t_vis = math.nan
        self._alt_prev = math.nan
        self._t_dirty = -math.inf
        self.scale = self.initial_scale
        self.accuracy = math.inf
        self.kept = 0

    @property
    def good(self) -> bool:
        """True when the scale is known well enough to fly by it (the tree's "scale good")."""
        return self.kept >= self.min_samples and self.accuracy <= self.good_accuracy

    def _spoil(self, reason: str, t: float) -> None:
        # No average window may span a discontinuity: neither an end point nor a new start.
        self._t_dirty = max(self._t_dirty, t)
        if self._start is not None and self._spoiled is None:
            self._spoiled = reason
            self.rejected[reason] += 1

    def add_altitude(self, t: float, altitude: float, *, roll: float = 0.0, pitch: float = 0.0) -> None:
        """One ultrasound reading captured at ``t`` (s).

        ``altitude`` (m) is the range along the body's -z axis (`NavdataSample.altitude`),
        ``roll``, ``pitch`` (rad) the attitude of the same packet: the reading used is the height
        over a level surface, ``altitude cos(roll) cos(pitch)`` (the world-z component of the
        body -z ray, row 3 of `labdrone.geometry.euler_to_matrix`).
        """
        altitude = altitude * math.cos(roll) * math.cos(pitch)
        if not math.isnan(self._t_alt) and t - self._t_alt > self.max_gap_s:
            self._spoil("gap", t)
        if not math.isnan(self._alt_prev) and abs(altitude - self._alt_prev) > self.altitude_jump:
            self._spoil("jump", t)
        self._t_alt, self._alt_prev = t, altitude
        self._alt.append((t, altitude))
        self._trim(self._alt, t)

    def add_visual(self, t: float, height_map: float, tracking: bool) -> bool:
        """One visual height ``height_map`` (map units, along the world vertical) at ``t`` (s).

        Returns True when this call completed a sample and updated the scale.
        """
        if not tracking:
            self._spoil("tracking", t)
            self._t_vis = math.nan
            return False
        if not math.isnan(self._t_vis) and t - self._t_vis > max(self.max_gap_s, 0.2):
            self._spoil("gap", t)
        self._t_vis = t
        self._vis.append((t, height_map))
        self._trim(self._vis, t)
        ends = self._averages(t)
        if ends is None or t - self.window_s <= self._t_dirty:
            return False
        if self._start is None or self._spoiled is not None:
            self._start, self._spoiled = (t, *ends), None
            return False
        t0, hv0, hm0 = self._start
        if t - t0 < self.interval_s[0]:
            return False
        self._start = (t, *ends)
        if t - t0 > self.interval_s[1]:
            self.rejected["length"] += 1
            return False
        dz_v, dz_m = ends[0] - hv0, ends[1] - hm0
        if abs(dz_m) < self.min_displacement:
            self.rejected["small"] += 1
            return False
        self.samples.append(ScaleSample(t0, t, dz_v, dz_m))
        self._update()
        return True

    def _trim(self, buf: deque, t: float) -> None:
        while buf and buf[0][0] < t - 2.0 * self.window_s:
            buf.popleft()

    def _averages(self, t: float) -> tuple[float, float] | None:
        """End-point values (visual map units, ultrasound m) at the instants of the visual frames.

        The visual value is the mean of the tracked frames in ``[t - window_s, t]``; the ultrasound
        value is the mean, over those very frame times, of a least-squares quadratic in time
        fitted to the readings of the same window. Plain means of the two streams describe
        different instants: frames fall where the camera clock puts them (30 Hz: the newest at
        ``t``, the oldest up to 1/30 s inside the window; a dropped frame shifts them), readings
        cover the window evenly (200 Hz), so the two mean times differ by 8-40 ms, and at a
        0.6 m/s climb that alone is 0.5-2.5 cm, 2-8 % of a 0.3 m sample. The fit keeps the
        ultrasound's averaging (every reading counts) and follows an acceleration inside the
        window. None when a stream has too few values, or the readings do not reach the frames'
        first and last times to within ``max_gap_s`` (navdata later than video: a later frame
        completes the end point).
        """
        t_from = t - self.window_s
        vis = [(tv, h) for (tv, h) in self._vis if tv >= t_from]
        alt = [(ta, a) for (ta, a) in self._alt if t_from <= ta <= t]
        n_v, n = len(vis), len(alt)
        if n_v < 2 or n < 3:
            return None
        if alt[0][0] > vis[0][0] + self.max_gap_s or alt[-1][0] < vis[-1][0] - self.max_gap_s:
            return None
        t_c = sum(v[0] for v in vis) / n_v
        inv_w = 1.0 / self.window_s  # time in windows, centred on the frames: well conditioned
        m2 = sum(((v[0] - t_c) * inv_w) ** 2 for v in vis) / n_v
        # Normal equations of y = c0 + c1 x + c2 x^2 (x = (t - t_c) / window, y = reading - first),
        # solved by Cramer's rule; the fit's mean over the frames is c0 + c2 mean(x_v^2), since
        # mean(x_v) = 0. Plain Python: this runs for every frame, on ~50 readings.
        y0 = alt[0][1]
        s1 = s2 = s3 = s4 = b0 = b1 = b2 = 0.0
        for ta, a in alt:
            x = (ta - t_c) * inv_w
            x2 = x * x
            y = a - y0
            s1 += x
            s2 += x2
            s3 += x2 * x
            s4 += x2 * x2
            b0 += y
            b1 += x * y
            b2 += x2 * y
        m00 = s2 * s4 - s3 * s3
        det = n * m00 - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
        if not det > 0.0:  # readings at fewer than 3 distinct times
            return None
        c0 = (b0 * m00 - s1 * (b1 * s4 - s3 * b2) + s2 * (b1 * s3 - s2 * b2)) / det
        c2 = (b0 * (s1 * s3 - s2 * s2) + b1 * (s1 * s2 - n * s3) + b2 * (n * s2 - s1 * s1)) / det
        return sum(v[1] for v in vis) / n_v, y0 + c0 + c2 * m2

    def _update(self) -> None:
        ratios = np.array([s.ratio for s in self.samples])
        median = float(np.median(ratios))
        lo, hi = sorted((self.outlier_band[0] * median, self.outlier_band[1] * median))
        keep = [s for s, r in zip(self.samples, ratios) if lo <= r <= hi]
        self.kept = len(keep)
        if not keep:
            return
        dz_v = np.array([s.dz_visual for s in keep])
        dz_m = np.array([s.dz_metric for s in keep])
        lam = closed_form_scale(dz_v, dz_m, sigma_v=self.sigma_visual, sigma_m=self.sigma_metric)
        if not math.isfinite(lam) or lam <= 0.0:
            return
        self.scale = lam
        n = len(keep)
        if n < 3:
            self.accuracy = math.inf
            return
        # Jackknife standard error of lam, relative; leave-one-out sums in one pass.
        sv2, sm2, svm = self.sigma_metric**2, self.sigma_visual**2, self.sigma_metric * self.sigma_visual
        t_vv, t_mm, t_vm = dz_v * dz_v, dz_m * dz_m, dz_v * dz_m
        loo = _scale_from_sums(sv2 * (t_vv.sum() - t_vv), sm2 * (t_mm.sum() - t_mm),
                               svm * (t_vm.sum() - t_vm), self.sigma_visual, self.sigma_metric)
        var = (n - 1) / n * float(np.sum((loo - loo.mean()) ** 2))
        self.accuracy = math.sqrt(var) / lam
