"""Estimator on synthetic streams with known truth: accuracy, consistency, delays, outliers, z kicks."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from labdrone.drone.types import Command, ControlState, NavdataSample, StateBit
from labdrone.estimation.estimator import Estimator, EstimatorConfig
from labdrone.estimation.model import ProcessNoise
from labdrone.estimation.navdata_model import AltitudeObserver
from labdrone.estimation.synthetic import FlightScript, Kick, SensorNoise, Table, generate_flight, replay

# The truth's process noise, given to the filter too: NEES needs the filter's noise to be the truth's.
Q_TRUTH = ProcessNoise(accel_xy=0.1, accel_z=0.1, tilt=0.01, yaw_accel=0.1)
HOVER = ((0.0, (0.0, 0.0, 1.0, 0.0)),)


def _estimator(flight, **kwargs):
    est = Estimator(noise=flight.sensor_noise.measurement_noise(), process_noise=Q_TRUTH, **kwargs)
    est.reset(position=np.array(flight.script.start[:3]), yaw=flight.script.start[3])
    return est


def _errors(flight, times, states):
    truth = np.array([flight.truth_at(t) for t in times])
    e = states - truth
    e[:, 8] = (e[:, 8] + math.pi) % (2 * math.pi) - math.pi
    return e


def _rmse(e, cols):
    return float(np.sqrt(np.mean(np.sum(e[:, cols] ** 2, axis=1))))


@pytest.fixture(scope="module")
def object_runs():
    """Three 20 s flights localised by landmark-relative poses (exactly known landmark)."""
    runs = []
    for seed in range(3):
        fl = generate_flight(FlightScript(duration=20.0, landmark=(3.0, 0.0, 1.0, 0.0)), seed=seed,
                             process_noise_truth=Q_TRUTH)
        est = _estimator(fl)
        runs.append((fl, est, replay(fl, est, source="object")))
    return runs


def test_position_rmse_with_object_poses(object_runs):
    """Position RMSE of the autopilot's state (now + 100 ms) is under 5 cm with 3 cm object poses."""
    for fl, est, res in object_runs:
        e = _errors(fl, res.t + fl.script.control_delay_s, res.predicted)
        assert _rmse(e, [0, 1, 2]) < 0.05
        assert est.active_source == "object"
        assert est.accepted["object"] > 550 and est.late_dropped == 0


@pytest.mark.parametrize("dims", [6, 10], ids=["position_velocity", "full_state"])
def test_nees_is_inside_its_chi_square_bounds(object_runs, dims):
    """Mean NEES (position and velocity; then all 10 states) over 3 runs at 1 Hz is inside the
    two-sided 99% chi-square bounds of its number of samples."""
    nees = []
    for fl, _, res in object_runs:
        e = _errors(fl, res.t + fl.script.control_delay_s, res.predicted)
        for i in range(30, len(res.t), 30):  # 1 Hz, after the first second
            ei = e[i, :dims]
            nees.append(ei @ np.linalg.solve(res.predicted_P[i][:dims, :dims], ei))
    n = len(nees)
    lo, hi = chi2.ppf(0.005, dims * n) / n, chi2.ppf(0.995, dims * n) / n
    assert lo < np.mean(nees) < hi, (lo, np.mean(nees), hi)


def test_drifting_navdata_yaw_is_held_by_the_pose_source():
    """The navdata yaw drifts 1 deg/s: with landmark poses the yaw error stays under 2 deg; without
    them it follows the drift (over 20 deg after 30 s)."""
    import dataclasses

    noise = SensorNoise(nav_yaw_drift=math.radians(1.0))
    script = FlightScript(duration=30.0, landmark=(3.0, 0.0, 1.0, 0.0))
    fl = generate_flight(script, seed=2, process_noise_truth=Q_TRUTH, sensor_noise=noise)
    filter_noise = dataclasses.replace(noise.measurement_noise(), nav_yaw_drift=math.radians(1.0))
    worst = {}
    for source in ("object", "none"):
        est = Estimator(noise=filter_noise, process_noise=Q_TRUTH)
        est.reset(position=np.array(script.start[:3]), yaw=script.start[3])
        res = replay(fl, est, source=source)
        worst[source] = np.max(np.abs(_errors(fl, res.latest_t, res.latest)[res.t > 2.0, 8]))
    assert worst["object"] < math.radians(2.0)
    assert worst["none"] > math.radians(20.0)


def test_world_source_with_known_scale():
    """World visual poses (map rotated, offset, scaled by 2.5) give a position RMSE under 10 cm.

    The alignment averages 30 frames of 0.2 m noise: its own offset error is ~0.2/sqrt(30) m per
    axis (6 cm in 3D) and stays for the flight; a transform-chain bug would cost decimetres.
    """
    fl = generate_flight(FlightScript(duration=20.0), seed=4, process_noise_truth=Q_TRUTH)
    est = _estimator(fl, known_map_scale=fl.script.map_scale, frames_to_align=30)
    res = replay(fl, est)
    e = _errors(fl, res.t + 0.1, res.predicted)
    assert _rmse(e[60:], [0, 1, 2]) < 0.10
    assert est.active_source == "world" and est.gated.get("world", 0) < 5


def test_delay_compensation_lowers_the_error():
    """The autopilot's position is at least 30% closer to the truth with delays compensated (and
    the velocity no worse: 100 ms ahead it is dominated by the truth's unpredictable process noise)."""
    fl = generate_flight(FlightScript(duration=20.0, landmark=(3.0, 0.0, 1.0, 0.0)), seed=5,
                         process_noise_truth=Q_TRUTH)
    comp = replay(fl, _estimator(fl), source="object")
    plain = replay(fl, _estimator(fl, config=EstimatorConfig(control_delay_s=0.0)), source="object",
                   compensate_delays=False)
    # Both are what an autopilot would use for the command it sends now; that command acts
    # control_delay_s later, so that is when the state matters.
    when = comp.t + fl.script.control_delay_s
    e_comp = _errors(fl, when, comp.predicted)
    e_plain = _errors(fl, when, plain.predicted)
    assert _rmse(e_comp, [0, 1, 2]) < 0.7 * _rmse(e_plain, [0, 1, 2])
    assert _rmse(e_comp, [3, 4, 5]) < _rmse(e_plain, [3, 4, 5])


def test_injected_visual_outliers_are_gated():
    """Ten world poses off by ~1.9 m are gated, counted, and do not move the estimate."""
    outliers = tuple(3.0 + 1.3 * k for k in range(10))
    script = FlightScript(duration=18.0, visual_outliers=outliers)
    fl = generate_flight(script, seed=6, process_noise_truth=Q_TRUTH)
    est = _estimator(fl, known_map_scale=script.map_scale, frames_to_align=30)
    res = replay(fl, est)
    assert 10 <= est.gated["world"] <= 12
    gated_t = [c.t for c in est.corrections if not c.accepted]
    assert all(any(abs(t - o) < 0.02 for t in gated_t) for o in outliers)
    e = _errors(fl, res.t + 0.1, res.predicted)
    assert np.max(np.linalg.norm(e[60:, :3], axis=1)) < 0.25


def _navdata_only(script, altitude=None):
    fl = generate_flight(script, seed=3, process_noise_truth=Q_TRUTH)
    est = _estimator(fl, altitude=altitude)
    res = replay(fl, est, source="none")
    ez = _errors(fl, res.latest_t, res.latest)[:, 2]
    return est, res, ez


KICKS = FlightScript(duration=10.0, setpoints=HOVER, kicks=(Kick(3.0, 0.5, 0.2), Kick(6.0, -0.4, 0.2)))


def test_vertical_kick_is_followed_not_taken_for_a_floor_step():
    """A 0.5 m push up and a 0.4 m push down (navdata only) are tracked: z error < 6 cm at the end
    and < 25 cm during the pushes (the filter lags the push by a few ultrasound readings)."""
    est, res, ez = _navdata_only(KICKS)
    assert est.kicks >= 1 and est.floor_steps == 0
    assert est.gated.get("navdata", 0) <= 3  # the kick's readings are not gated away
    assert np.max(np.abs(ez[res.t > 8.0])) < 0.06
    assert np.max(np.abs(ez)) < 0.25


def test_without_the_accelerometer_the_kick_is_lost():
    """The tum rule (every unexplained jump is a floor step) keeps a ~0.4 m error after the kicks."""
    est, res, ez = _navdata_only(KICKS, AltitudeObserver(kick_min_speed=math.inf))
    assert est.floor_steps >= 1
    assert np.max(np.abs(ez[res.t > 8.0])) > 0.3


def test_table_under_the_drone_is_still_rejected():
    """Flying over a 0.7 m table: two floor steps (on and off), z error stays under 6 cm."""
    script = FlightScript(duration=12.0, setpoints=((0.0, (0.0, 0.0, 1.0, 0.0)), (2.0, (2.5, 0.0, 1.0, 0.0))),
                          tables=(Table(0.8, 1.6, -1.0, 1.0, 0.7),))
    est, res, ez = _navdata_only(script)
    assert est.floor_steps == 2 and est.kicks == 0
    assert np.max(np.abs(ez)) < 0.06


def test_refiltering_equals_processing_in_capture_order():
    """Feeding delayed streams in arrival order (re-filtering) ends in the same state as feeding
    them in capture order (no re-filtering needed)."""
    fl = generate_flight(FlightScript(duration=5.0, landmark=(3.0, 0.0, 1.0, 0.0)), seed=7,
                         process_noise_truth=Q_TRUTH)
    items = [(nav.t_received, nav.t_capture, 0, nav) for nav in fl.navdata]
    items += [(o[0], o[1], 1, o[1:]) for o in fl.objects]
    items += [(t, t, 2, (t, c)) for t, c in fl.commands]
    results = []
    for key in (lambda a: (a[0], a[2]), lambda a: (a[1], a[2])):
        est = _estimator(fl)
        for _, _, kind, item in sorted(items, key=key):
            if kind == 0:
                est.add_navdata(item)
            elif kind == 1:
                est.add_object_pose(*item)
            else:
                est.add_command(*item)
        results.append(est.state())
    assert results[0].t == results[1].t == fl.navdata[-1].t_capture
    np.testing.assert_allclose(results[0].x, results[1].x, atol=1e-12)
    np.testing.assert_allclose(results[0].P, results[1].P, atol=1e-14)


def _nav(t, seq, altitude=1.0):
    return NavdataSample(t_capture=t, t_received=t + 0.04, seq=seq, state=StateBit.FLYING,
                         control_state=ControlState.HOVERING, battery=0.9, roll=0.0, pitch=0.0,
                         yaw=0.0, altitude=altitude, vx=0.0, vy=0.0)


def test_measurements_older_than_the_horizon_are_dropped():
    """A packet older than the re-filtering horizon is dropped and counted; others are inserted."""
    est = Estimator(config=EstimatorConfig(horizon_s=0.5))
    est.reset(position=np.array([0.0, 0.0, 1.0]))
    for k in range(200):
        est.add_navdata(_nav(k * 0.005, k))
    est.add_navdata(_nav(0.3, 1000))  # 0.695 s old: beyond the horizon
    assert est.late_dropped == 1
    est.add_navdata(_nav(0.9, 1001))  # 0.095 s old: re-filtered in
    assert est.late_dropped == 1 and est.accepted["navdata"] == 201


def test_filter_is_pushed_forward_when_navdata_stops():
    """Asked for a state 1 s past the newest packet, the filter predicts itself forward once."""
    est = Estimator()
    est.reset(position=np.array([0.0, 0.0, 1.0]))
    est.add_command(0.0, Command(pitch=0.3))
    for k in range(20):
        est.add_navdata(_nav(k * 0.005, k))
    state = est.predict(1.1)
    assert est.pushed_forward == 1
    assert est.state().t == pytest.approx(1.0)  # 1.1 minus the 100 ms command delay
    assert state.t == pytest.approx(1.1)
    assert state.x[3] > 0.0  # the command (acting from 0.1 s) accelerated it forward
    est.add_navdata(_nav(0.5, 99))  # now older than the pushed-forward filter: dropped
    assert est.late_dropped == 1


def test_visual_z_undoes_a_wrong_floor_step_decision():
    """With the accelerometer test disabled the kick is taken for a floor step; the landmark poses
    then disagree (gated), re-lock the filter, and re-anchor the ultrasound: z error < 6 cm later."""
    script = FlightScript(duration=8.0, setpoints=HOVER, kicks=(Kick(3.0, 0.5, 0.2),),
                          landmark=(3.0, 0.0, 1.0, 0.0))
    fl = generate_flight(script, seed=3, process_noise_truth=Q_TRUTH)
    est = _estimator(fl, altitude=AltitudeObserver(kick_min_speed=math.inf))
    res = replay(fl, est, source="object")
    ez = _errors(fl, res.latest_t, res.latest)[:, 2]
    assert est.floor_steps >= 1 and est.relocks >= 1
    assert est.navdata_observer.reanchors_by_pose >= 1
    assert np.max(np.abs(ez[res.t > 4.5])) < 0.06


def test_map_scale_error_is_none_for_a_metric_source():
    """map_scale_error: None with a known scale, the scale estimator's accuracy (inf) otherwise."""
    assert Estimator(known_map_scale=1.0).map_scale_error is None
    assert math.isinf(Estimator().map_scale_error)


def test_bad_inputs_raise_with_the_call_named():
    """Wrong types and non-finite times are rejected at the boundary, naming the call."""
    est = Estimator()
    with pytest.raises(TypeError, match="add_navdata"):
        est.add_navdata({"altitude": 1.0})
    with pytest.raises(ValueError, match="add_command"):
        est.add_command(float("nan"), Command())
    with pytest.raises(ValueError, match="predict"):
        est.predict(float("inf"))
    with pytest.raises(ValueError, match="camera"):
        est.add_object_pose(0.0, np.eye(4), np.eye(4), np.eye(6), camera="left")


def test_source_handover_relocks_onto_the_landmark_frame():
    """World poses until 8 s, then poses of a landmark stored 0.3 m off (its world pose came from
    the drifted world estimate): the filter re-locks onto the landmark frame within 0.5 s, and
    `corrections` / `active_source` record the handover (thesis §3.7.3, one source at a time)."""
    script = FlightScript(duration=12.0, setpoints=HOVER, landmark=(3.0, 0.0, 1.0, 0.0))
    fl = generate_flight(script, seed=8, process_noise_truth=Q_TRUTH)
    est = _estimator(fl, known_map_scale=script.map_scale, frames_to_align=10)
    shift = np.eye(4)
    shift[1, 3] = 0.3  # the stored landmark is 0.3 m to the left of the real one
    items = [(n.t_received, 0, n) for n in fl.navdata]
    items += [(t, 1, p) for t, p in fl.visual if p.t_capture < 8.0]
    items += [(o[0], 2, (o[1], o[2], shift @ o[3], o[4])) for o in fl.objects if o[1] >= 8.0]
    items += [(t, 3, c) for t, c in fl.commands]
    items.sort(key=lambda a: (a[0], a[1]))
    offsets = []
    for t_rx, kind, item in items:
        if kind == 0:
            est.add_navdata(item)
        elif kind == 1:
            est.add_visual_pose(item)
        elif kind == 2:
            est.add_object_pose(*item)
        else:
            est.add_command(t_rx, item)
        if kind == 0 and item.seq % 40 == 0 and item.t_capture > 8.5:
            s = est.state()
            offsets.append(s.x[1] - fl.truth_at(s.t)[1])
    # In the landmark's frame the drone is 0.3 m further left than in the world's.
    assert np.allclose(offsets, 0.3, atol=0.06)
    assert est.active_source == "object" and est.relocks == 1
    sources = [c.source for c in est.corrections if c.accepted]
    assert sources[0] == "world" and sources[-1] == "object"
    first_object = min(c.t for c in est.corrections if c.source == "object")
    first_object_accepted = min(c.t for c in est.corrections if c.source == "object" and c.accepted)
    assert first_object_accepted - first_object < 0.5
