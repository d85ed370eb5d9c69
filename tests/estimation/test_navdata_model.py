"""Navdata observation models: velocity rotation, yaw increments, altitude anchor, landed drone."""

import math

import numpy as np
import pytest

from labdrone.drone.types import ControlState, NavdataSample, StateBit
from labdrone.estimation.model import PITCH, ROLL, VX, VY, VZ, YAW, Z
from labdrone.estimation.navdata_model import AltitudeDecision, AltitudeObserver, NavdataObserver
from labdrone.estimation.noise import MeasurementNoise


def _nav(t, seq, *, yaw=0.0, altitude=1.0, vx=0.0, vy=0.0, state=ControlState.FLYING, az=9.81):
    return NavdataSample(t_capture=t, t_received=t, seq=seq, state=StateBit.FLYING, control_state=state,
                         battery=0.9, roll=0.01, pitch=-0.02, yaw=yaw, altitude=altitude, vx=vx, vy=vy, az=az)


def _rows(m):
    return dict(zip(m.index.tolist(), m.z.tolist()))


def test_body_velocity_is_rotated_to_the_world_with_the_filter_yaw():
    """Forward 1 m/s with the filter yaw at +90 deg is world +y (eq. 3.7, second row corrected)."""
    obs = NavdataObserver(MeasurementNoise())
    x = np.zeros(10)
    x[YAW] = math.pi / 2
    rows = _rows(obs.measure(_nav(0.0, 1, vx=1.0, vy=0.5), x, 0.1, 1e-4, tracking=False))
    assert rows[VX] == pytest.approx(-0.5) and rows[VY] == pytest.approx(1.0)
    assert rows[ROLL] == pytest.approx(0.01) and rows[PITCH] == pytest.approx(-0.02)


def test_yaw_is_observed_as_an_increment_across_the_wrap():
    """The navdata yaw's origin is ignored; an increment through +-180 deg is followed."""
    obs = NavdataObserver(MeasurementNoise())
    x = np.zeros(10)
    x[YAW] = 0.3  # the filter's yaw; navdata says 3.1 for the same heading
    obs.measure(_nav(0.0, 1, yaw=3.1), x, 0.1, 1e-4, tracking=False)
    rows = _rows(obs.measure(_nav(0.005, 2, yaw=-3.1), x, 0.1, 1e-4, tracking=False))
    # +0.083 rad through the wrap (3.1 -> -3.1)
    assert rows[YAW] == pytest.approx(0.3 + (2 * math.pi - 6.2), abs=1e-12)


def test_large_yaw_innovation_reanchors_instead_of_observing():
    """A yaw jump over 10 deg against the filter gives no yaw row and moves the anchor."""
    obs = NavdataObserver(MeasurementNoise())
    x = np.zeros(10)
    obs.measure(_nav(0.0, 1, yaw=0.0), x, 0.1, 1e-4, tracking=False)
    assert YAW not in _rows(obs.measure(_nav(0.005, 2, yaw=0.5), x, 0.1, 1e-4, tracking=False))
    assert _rows(obs.measure(_nav(0.01, 3, yaw=0.51), x, 0.1, 1e-4, tracking=False))[YAW] == pytest.approx(0.01)


def test_altitude_observes_z_from_the_anchor_and_repeats_only_every_8_packets():
    """z = z_anchor + (alt - alt_anchor); an unchanged reading is re-observed every 8 packets."""
    alt = AltitudeObserver()
    assert alt.observe(_nav(0.0, 0, altitude=0.9), 2.0, 0.0, 0.1, 0.02)[0] == AltitudeDecision.NONE
    decision, z, dv = alt.observe(_nav(0.04, 8, altitude=0.93), 2.0, 0.0, 0.1, 0.02)
    assert decision == AltitudeDecision.NORMAL and z == pytest.approx(2.03) and dv == 0.0
    assert alt.observe(_nav(0.045, 9, altitude=0.93), 2.03, 0.0, 0.1, 0.02)[0] == AltitudeDecision.NONE
    assert alt.observe(_nav(0.08, 16, altitude=0.93), 2.03, 0.0, 0.1, 0.02)[0] == AltitudeDecision.NORMAL


def test_unpredicted_motion_below_a_floor_step_is_motion_not_noise():
    """A 9 cm rise in 40 ms with vz predicted 0 (3 sigma = 3 cm) is real motion: dv = 2.25 m/s."""
    alt = AltitudeObserver()
    alt.observe(_nav(0.0, 0, altitude=1.0), 1.0, 0.0, 0.05, 0.01)
    decision, z, dv = alt.observe(_nav(0.04, 8, altitude=1.09), 1.0, 0.0, 0.05, 0.01)
    assert decision == AltitudeDecision.MOTION and z == pytest.approx(1.09)
    assert dv == pytest.approx(0.09 / 0.04)


def test_single_outlier_reading_is_not_a_floor_step():
    """One reading 0.3 m off, then back: counted as an outlier, the anchor does not move."""
    alt = AltitudeObserver()
    alt.observe(_nav(0.0, 0, altitude=1.0), 1.0, 0.0, 0.05, 0.02)
    assert alt.observe(_nav(0.04, 8, altitude=1.3), 1.0, 0.0, 0.05, 0.02)[0] == AltitudeDecision.NONE
    decision, z, _ = alt.observe(_nav(0.08, 16, altitude=1.0), 1.0, 0.0, 0.05, 0.02)
    assert decision == AltitudeDecision.NORMAL and z == pytest.approx(1.0)
    assert alt.outliers == 1 and alt.floor_steps == 0


def test_floor_step_moves_the_anchor_after_a_confirming_reading():
    """A 0.5 m drop that stays (a table edge) is a floor step: the predicted z is kept."""
    alt = AltitudeObserver()
    alt.observe(_nav(0.0, 0, altitude=1.0), 1.0, 0.0, 0.05, 0.02)
    assert alt.observe(_nav(0.04, 8, altitude=0.5), 1.0, 0.0, 0.05, 0.02)[0] == AltitudeDecision.NONE
    assert alt.observe(_nav(0.08, 16, altitude=0.5), 1.0, 0.0, 0.05, 0.02)[0] == AltitudeDecision.FLOOR_STEP
    assert alt.observe(_nav(0.12, 24, altitude=0.52), 1.0, 0.0, 0.05, 0.02)[1] == pytest.approx(1.02)
    assert alt.floor_steps == 1 and alt.floor_height() == pytest.approx(0.5)


def test_jump_explained_by_the_accelerometer_is_a_kick():
    """Pushed up: 30 ms of +40 m/s^2 vertical specific force, then a 14 cm rise is a kick."""
    alt = AltitudeObserver()
    alt.observe(_nav(0.0, 0, altitude=1.0), 1.0, 0.0, 0.05, 0.02)
    for k in range(1, 7):  # 6 packets, 30 ms of push: dv ~ 1.2 m/s (the leak takes a little)
        alt.observe(_nav(0.005 * k, k, altitude=1.0, az=9.81 + 40.0), 1.0, 0.0, 0.05, 0.02)
    decision, z, dv = alt.observe(_nav(0.04, 8, altitude=1.14), 1.0, 0.0, 0.05, 0.02)
    assert decision == AltitudeDecision.KICK and alt.kicks == 1 and alt.v_acc > 1.0
    assert z == pytest.approx(1.14) and dv == pytest.approx(0.14 / 0.04)


def test_landed_drone_observes_zero_vertical_velocity_and_the_floor():
    """Landed with the ultrasound reading 0: vz = 0 and z = the anchored floor height are observed."""
    obs = NavdataObserver(MeasurementNoise())
    x = np.zeros(10)
    x[Z] = 1.0
    obs.measure(_nav(0.0, 0, altitude=1.0), x, 0.1, 1e-4, tracking=False)  # anchor: floor at z = 0
    x[Z] = -0.4  # the filter has drifted below the floor
    rows = _rows(obs.measure(_nav(0.04, 8, altitude=0.0, state=ControlState.LANDED), x, 0.1, 1e-4, tracking=False))
    assert rows[VZ] == 0.0 and rows[Z] == pytest.approx(0.0)
