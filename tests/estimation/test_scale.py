"""Map scale (thesis eq. 3.9-3.11): closed form, sample acceptance, outliers, accuracy."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from labdrone.estimation.scale import MapScaleEstimator, closed_form_scale


def test_closed_form_is_exact_without_noise():
    """dz_v = lam dz_m exactly gives lam back (eq. 3.11 with s_vv under the root)."""
    rng = np.random.default_rng(0)
    dz_m = rng.uniform(-1, 1, 12)
    for lam in (0.3, 1.0, 2.7, 11.0):
        assert closed_form_scale(lam * dz_m, dz_m, sigma_v=0.2, sigma_m=0.01) == pytest.approx(lam, rel=1e-12)


def test_closed_form_is_the_maximum_likelihood():
    """eq. 3.11 minimises eq. 3.9 (profiled over mu_i) for noisy samples."""
    rng = np.random.default_rng(1)
    dz_m = rng.uniform(-1, 1, 15)
    sv, sm = 0.05, 0.03
    dz_v = 2.0 * (dz_m + rng.normal(0, sm, 15)) + rng.normal(0, sv, 15)
    # min over mu_i of eq. 3.9: sum (dz_v - lam dz_m)^2 / (2 (sv^2 + lam^2 sm^2))
    nll = lambda lam: np.sum((dz_v - lam * dz_m) ** 2) / (2 * (sv**2 + lam**2 * sm**2))  # noqa: E731
    best = minimize_scalar(nll, bounds=(0.1, 10.0), method="bounded", options={"xatol": 1e-10}).x
    assert closed_form_scale(dz_v, dz_m, sigma_v=sv, sigma_m=sm) == pytest.approx(best, rel=1e-6)


def _manoeuvre(est, lam, *, seconds=40.0, seed=2, gap_at=None, jump_at=None, alt_noise=0.01):
    """Slow up/down (0.5 m amplitude, 8 s period): ultrasound 25 Hz in 200 Hz navdata, visual 30 Hz."""
    rng = np.random.default_rng(seed)
    alt = 1.0
    for k in range(int(seconds * 200)):
        t = k / 200
        h = 1.0 + 0.5 * math.sin(2 * math.pi * t / 8.0)
        if gap_at is not None and gap_at <= t < gap_at + 0.2:
            continue
        if k % 8 == 0:
            alt = h + rng.normal(0, alt_noise) + (0.3 if jump_at is not None and jump_at <= t < jump_at + 0.5 else 0)
        est.add_altitude(t, alt)
        if k % 7 == 0:  # ~28.6 Hz
            est.add_visual(t, lam * (h + rng.normal(0, 0.01)), True)


def test_up_down_manoeuvre_recovers_the_scale_within_2_percent():
    """A slow up/down manoeuvre gives lam within 2%, a small accuracy figure, and good=True."""
    est = MapScaleEstimator()
    _manoeuvre(est, 3.7)
    assert est.scale == pytest.approx(3.7, rel=0.02)
    assert est.kept >= 10 and est.good
    assert 0.0 < est.accuracy < 0.03


def test_no_manoeuvre_no_scale():
    """Hovering (displacements < 0.1 m) yields no sample: scale stays initial, not good."""
    est = MapScaleEstimator(initial_scale=1.0)
    rng = np.random.default_rng(3)
    for k in range(200 * 20):
        t = k / 200
        est.add_altitude(t, 1.0 + rng.normal(0, 0.01))
        if k % 7 == 0:
            est.add_visual(t, 2.0 * (1.0 + rng.normal(0, 0.01)), True)
    assert est.kept == 0 and not est.good and est.scale == 1.0
    assert est.rejected["small"] > 0
    assert math.isinf(est.accuracy)


def test_navdata_gap_and_altitude_jump_drop_the_interval():
    """An 0.2 s navdata gap and a 0.3 m ultrasound jump each drop the open interval."""
    est = MapScaleEstimator()
    _manoeuvre(est, 2.0, seconds=20.0, gap_at=5.0, jump_at=12.0)
    assert est.rejected["gap"] >= 1
    assert est.rejected["jump"] >= 1
    assert est.scale == pytest.approx(2.0, rel=0.03)  # the spoiled intervals did not bias it


def test_outlier_samples_are_rejected_around_the_median():
    """Samples whose ratio is > 5x the median are excluded from the closed form."""
    est = MapScaleEstimator()
    _manoeuvre(est, 1.5, seconds=24.0)
    n_clean = est.kept
    from labdrone.estimation.scale import ScaleSample
    for i in range(3):  # a relocalisation glitch: visual jumped 10x
        est.samples.append(ScaleSample(100.0 + i, 102.0 + i, 15.0, 1.0))
    est._update()
    assert est.kept == n_clean
    assert est.scale == pytest.approx(1.5, rel=0.02)


def test_tracking_loss_drops_the_interval():
    """A visual frame without tracking drops the open interval."""
    est = MapScaleEstimator()
    _manoeuvre(est, 2.0, seconds=10.0)
    est.add_visual(10.0, math.nan, False)
    est.add_visual(10.05, 2.0, True)
    assert est.rejected["tracking"] == 1


def test_accuracy_is_the_jackknife_of_the_closed_form():
    """`accuracy` equals a brute-force leave-one-out jackknife of eq. 3.11, relative to lam."""
    est = MapScaleEstimator()
    _manoeuvre(est, 2.2, seconds=30.0)
    dz_v = np.array([s.dz_visual for s in est.samples])
    dz_m = np.array([s.dz_metric for s in est.samples])
    n = len(dz_v)
    loo = np.array([closed_form_scale(np.delete(dz_v, i), np.delete(dz_m, i), sigma_v=0.2, sigma_m=0.01)
                    for i in range(n)])
    jack = math.sqrt((n - 1) / n * np.sum((loo - loo.mean()) ** 2))
    assert est.kept == n
    assert est.accuracy == pytest.approx(jack / est.scale, rel=1e-9)


def _height(t):
    """Up/down at up to 0.47 m/s with accelerations up to 0.56 m/s^2 (m)."""
    return 1.2 + 0.4 * np.sin(2 * math.pi * t / 5.3)


def _plain_mean_ratio(t_nav, alt, t_vis, h_vis, sample, window):
    """A sample's ratio with each stream averaged over its own times in the window (the bias)."""
    ends = []
    for t in (sample.t_start, sample.t_end):
        v = (t_vis >= t - window) & (t_vis <= t)
        a = (t_nav >= t - window) & (t_nav <= t)
        ends.append((h_vis[v].mean(), alt[a].mean()))
    return (ends[1][0] - ends[0][0]) / (ends[1][1] - ends[0][1])


def test_end_points_pair_the_streams_at_the_same_instants():
    """Noise-free 200 Hz ultrasound and 30 Hz frames on their own clock (offset phase, dropped
    frames): every sample's ratio is lam within 0.05 %, while averaging each stream over its own
    times in the same windows puts some sample off by more than 1 % (the bias this removes)."""
    lam, est = 0.43, MapScaleEstimator()
    t_nav = np.arange(0.0, 30.0, 1.0 / 200.0)
    t_vis = 0.0123 + np.arange(0, 30 * 30 - 1) / 30.0
    t_vis = t_vis[np.arange(t_vis.size) % 11 != 5]  # the video link drops a frame now and then
    alt, h_vis = _height(t_nav), lam * _height(t_vis)
    i = 0
    for tv, hv in zip(t_vis, h_vis):
        while i < t_nav.size and t_nav[i] <= tv + 0.06:  # navdata arrives before the video
            est.add_altitude(t_nav[i], alt[i])
            i += 1
        est.add_visual(tv, hv, True)
    assert len(est.samples) >= 10
    ratios = np.array([s.ratio for s in est.samples])
    np.testing.assert_allclose(ratios, lam, rtol=5e-4)  # quadratic fit of a sine over 0.25 s
    plain = np.array([_plain_mean_ratio(t_nav, alt, t_vis, h_vis, s, est.window_s) for s in est.samples])
    assert np.max(np.abs(plain / lam - 1.0)) > 0.01
    assert est.scale == pytest.approx(lam, rel=5e-4)


def test_ultrasound_range_is_projected_to_the_vertical():
    """A range along the tilted body -z axis (pitch and roll up to 10 deg, not in step with the
    height) with its attitude gives every sample's ratio within 0.05 %; the same ranges taken
    as heights put some sample off by more than 0.5 %."""
    lam = 1.7
    t_nav = np.arange(0.0, 30.0, 1.0 / 200.0)
    t_vis = np.arange(0.0, 30.0, 1.0 / 30.0)
    pitch = math.radians(10.0) * np.sin(2 * math.pi * t_nav / 3.1)
    roll = math.radians(6.0) * np.cos(2 * math.pi * t_nav / 5.3)
    slant = _height(t_nav) / (np.cos(roll) * np.cos(pitch))
    results = []
    for with_attitude in (True, False):
        est = MapScaleEstimator()
        i = 0
        for tv in t_vis:
            while i < t_nav.size and t_nav[i] <= tv + 0.06:
                if with_attitude:
                    est.add_altitude(t_nav[i], slant[i], roll=roll[i], pitch=pitch[i])
                else:
                    est.add_altitude(t_nav[i], slant[i])
                i += 1
            est.add_visual(tv, lam * _height(tv), True)
        assert len(est.samples) >= 10
        results.append(np.array([s.ratio for s in est.samples]) / lam - 1.0)
    assert np.max(np.abs(results[0])) < 5e-4
    assert np.max(np.abs(results[1])) > 5e-3


def test_an_end_point_waits_for_ultrasound_covering_its_frames():
    """Frames newer than the newest ultrasound reading form no end point (no lagged value); once
    the readings cover them, the next frame does."""
    est = MapScaleEstimator()
    for k in range(100):  # readings up to 0.495 s
        est.add_altitude(k / 200.0, 1.0)
    for k in range(10, 20):  # frames 0.33 .. 0.63 s: the last ones are past the readings
        est.add_visual(k / 30.0, 0.5, True)
    assert est._averages(19 / 30.0) is None
    for k in range(100, 140):
        est.add_altitude(k / 200.0, 1.0)
    assert est._averages(19 / 30.0) == pytest.approx((0.5, 1.0), rel=1e-12)
