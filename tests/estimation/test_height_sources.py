"""Two height sources that disagree: the ultrasound anchor against a tight pose source's z."""

import dataclasses
import math

import numpy as np
import pytest

from labdrone.drone.types import ControlState, NavdataSample, StateBit
from labdrone.estimation.estimator import Estimator
from labdrone.geometry import make_transform
from labdrone.estimation.model import ProcessNoise
from labdrone.estimation.navdata_model import AltitudeObserver
from labdrone.estimation.synthetic import FlightScript, SensorNoise, generate_flight, replay

# A calm hover: the truth's own vertical speed stays within ~0.15 m/s of zero.
Q_CALM = ProcessNoise(accel_xy=0.01, accel_z=0.01, tilt=0.001, yaw_accel=0.01)
T_SWITCH = 4.0  # s: from here the poses come from a landmark stored 4 cm off (a new source's level)


def _hover_with_offset_source(bias: float, seed: int = 0):
    """The mission's FIND_PAD case without the mission: hover at 1.9 m, 200 Hz ultrasound with the
    simulator's 6 mm noise (filter: its default 2 cm), 1 mm landmark poses at 30 Hz with their
    tight covariance; the first 4 s at the true level (the anchor converges on it), then ``bias``
    (m) off it."""
    script = FlightScript(duration=10.0, setpoints=((0.0, (0.0, 0.0, 1.9, 0.0)),),
                          start=(0.0, 0.0, 1.9, 0.0), landmark=(3.0, 0.0, 1.0, 0.0),
                          object_noise=(0.001, math.radians(0.1)), altitude_rate_hz=200.0)
    fl = generate_flight(script, seed=seed, process_noise_truth=Q_CALM, sensor_noise=SensorNoise(altitude=0.006))
    shift = make_transform(np.eye(3), np.array([0.0, 0.0, bias]))
    objects = tuple((t_rx, t_cap, c2o, shift @ o2w if t_cap >= T_SWITCH else o2w, cov)
                    for t_rx, t_cap, c2o, o2w, cov in fl.objects)
    fl = dataclasses.replace(fl, objects=objects)
    est = Estimator()  # the mission's noise and process noise
    est.reset(position=np.array(script.start[:3]), yaw=0.0)
    res = replay(fl, est, source="object")
    truth = np.array([fl.truth_at(t) for t in res.t + script.control_delay_s])
    return est, res, truth


@pytest.mark.parametrize("bias", [0.04, -0.04], ids=["pose_above", "pose_below"])
def test_tight_pose_source_off_the_ultrasound_gives_no_vertical_velocity(bias):
    """A 1 mm pose source 4 cm off the ultrasound's anchored level: the autopilot's vz (now + 100 ms)
    stays unbiased (|mean error| < 5 cm/s, |error| < 0.25 m/s from 0.5 s after the switch) and z
    goes to the tight source's level (within 1 cm on average, a quarter of the offset; seeds 0-4
    are within 4.5 mm).

    Before the anchor was calibrated by the poses, the ultrasound readings after each delayed pose
    pulled z back to their level and the pull went into vz: -0.5 m/s held over the hover (the
    mission's seed 4; here -0.47 and +0.46 m/s on average). 0.25 m/s: the unbiased hover's own
    largest error is 0.15 m/s for this seed and 0.19 m/s over seeds 0-4 (the truth's wobble the
    model does not predict); 5 cm/s is a tenth of the defect, the unbiased run's mean is under
    0.7 cm/s over seeds 0-4. The first 0.5 s are the anchor's own transition (three poses
    to tell a new level from an outlier, then the re-anchoring).
    """
    est, res, truth = _hover_with_offset_source(bias)
    after = res.t >= T_SWITCH + 0.5
    e_vz = res.predicted[after, 5] - truth[after, 5]
    assert abs(float(np.mean(e_vz))) < 0.05
    assert float(np.max(np.abs(e_vz))) < 0.25
    e_z = res.predicted[after, 2] - (truth[after, 2] + bias)
    assert abs(float(np.mean(e_z))) < 0.01
    assert est.floor_steps == 0 and est.kicks == 0


def test_unbiased_tight_source_is_the_reference_for_the_bounds():
    """Without an offset the same hover's vz error is inside the same bounds (the bounds are the
    filter's ordinary accuracy, not a loose threshold)."""
    _, res, truth = _hover_with_offset_source(0.0)
    after = res.t >= T_SWITCH + 0.5
    e_vz = res.predicted[after, 5] - truth[after, 5]
    assert abs(float(np.mean(e_vz))) < 0.05 and float(np.max(np.abs(e_vz))) < 0.25


def _nav(t, seq, altitude):
    return NavdataSample(t_capture=t, t_received=t, seq=seq, state=StateBit.FLYING,
                         control_state=ControlState.FLYING, battery=0.9, roll=0.0, pitch=0.0,
                         yaw=0.0, altitude=altitude, vx=0.0, vy=0.0)


def _anchored(var_ref):
    """An observer anchored at z = 1.0 m (variance ``var_ref``) with 1 s of steady 1.0 m readings."""
    alt = AltitudeObserver()
    for k in range(201):
        alt.observe(_nav(k * 0.005, k, 1.0), 1.0, 0.0, 0.05, 0.02, var_ref)
    alt.var_ref = var_ref  # the first reading anchored it with this variance
    return alt


def test_one_pose_off_the_anchor_is_an_outlier_three_in_a_row_move_it():
    """A pose 10 cm off a 1 cm anchor (beyond 3 sigma) does not move it; the third in a row to the
    same side is a wrong anchor: `calibrate` says re-anchor."""
    alt = _anchored(1e-4)
    assert alt.calibrate(1.0, 1.10, 1e-6, 0.0) == "outlier"
    assert alt.z_ref == 1.0
    assert alt.calibrate(1.033, 1.0, 1e-6, 0.0) == "update"  # back: the streak is broken
    assert alt.calibrate(1.066, 1.10, 1e-6, 0.0) == "outlier"
    assert alt.calibrate(1.1, 1.10, 1e-6, 0.0) == "outlier"
    assert alt.calibrate(1.133, 1.10, 1e-6, 0.0) == "reanchor"


def test_tight_source_owns_the_anchor_a_loose_one_barely_moves_it():
    """3 cm off a 1 cm anchor: ten 1 mm poses (30 Hz) take it over 90 % of the way; one second of
    8 cm poses (the world source) moves it by less than 1 mm (a 1 s correlation time makes those
    30 poses one 8 cm measurement against the anchor's 1 cm: 1.5 % of 3 cm = 0.5 mm)."""
    tight = _anchored(1e-4)
    for k in range(10):
        assert tight.calibrate(1.0 + k / 30.0, 1.03, 1e-6, 0.0) == "update"
    assert tight.z_ref - 1.0 > 0.9 * 0.03
    loose = _anchored(1e-4)
    for k in range(30):
        assert loose.calibrate(1.0 + k / 30.0, 1.03, 0.08**2, 0.0) == "update"
    assert 0.0 < loose.z_ref - 1.0 < 0.001


def test_tight_source_10_cm_off_relocks_and_takes_the_ultrasound_along():
    """A 1 mm pose source 10 cm off (a landmark stored off): its poses are gated (12 sigma of the
    ultrasound-held z), the sixth re-locks the filter (they agree with each other) and moves the
    anchor (`check_pose`, ``confirmed``); from 1 s after the switch z is at the source's level
    (within 1 cm on average) and vz unbiased (the bounds of the 4 cm case).

    The re-lock's homogeneity test used to weigh the innovations by ``R_i + (P_i - P_0)``: with
    0.1 deg poses the filter's own 1 deg roll wobble between them failed it every time, and all
    ~180 poses of the 6 s were gated (z stayed 10 cm below the source).
    """
    est, res, truth = _hover_with_offset_source(0.10)
    assert est.relocks == 1 and est.navdata_observer.reanchors_by_pose == 1
    assert est.gated.get("object", 0) <= 10
    after = res.t >= T_SWITCH + 1.0
    e_vz = res.predicted[after, 5] - truth[after, 5]
    assert abs(float(np.mean(e_vz))) < 0.05 and float(np.max(np.abs(e_vz))) < 0.25
    assert abs(float(np.mean(res.predicted[after, 2] - (truth[after, 2] + 0.10)))) < 0.01
