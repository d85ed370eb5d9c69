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
