"""Re-lock rule: a consistent jump of a pose source re-locks the filter, a burst of outliers does not."""

import math

import numpy as np

from labdrone.estimation.estimator import Estimator
from labdrone.geometry import make_transform, rot_z
from labdrone.estimation.model import ProcessNoise
from labdrone.estimation.synthetic import FlightScript, generate_flight

Q_TRUTH = ProcessNoise(accel_xy=0.1, accel_z=0.1, tilt=0.01, yaw_accel=0.1)
SCRIPT = FlightScript(duration=8.0, setpoints=((0.0, (0.0, 0.0, 1.0, 0.0)),),
                      landmark=(3.0, 0.0, 1.0, 0.0))
BURST_START = 4.0  # s, capture time of the first altered pose
BURST = 10  # poses (30 Hz: a third of a second)


def _run(alter):
    """Replay the landmark flight in arrival order with ``alter(k, c2o, o2w)`` applied to the
    k-th pose of the burst; returns the estimator, the burst's capture times and the
    (t, state y, truth y) of the filter after every packet."""
    fl = generate_flight(SCRIPT, seed=11, process_noise_truth=Q_TRUTH)
    est = Estimator(noise=fl.sensor_noise.measurement_noise(), process_noise=Q_TRUTH)
    est.reset(position=np.array(SCRIPT.start[:3]), yaw=SCRIPT.start[3])
    objects = sorted(fl.objects, key=lambda o: o[1])
    first = next(i for i, o in enumerate(objects) if o[1] >= BURST_START)
    burst = objects[first:first + BURST]
    burst_times = [o[1] for o in burst]
    altered = {}
    for k, (t_rx, t_cap, c2o, o2w, cov) in enumerate(burst):
        c2o, o2w = alter(k, c2o, o2w)
        altered[t_cap] = (t_rx, t_cap, c2o, o2w, cov)
    items = [(n.t_received, 0, n) for n in fl.navdata]
    items += [(o[0], 1, altered.get(o[1], o)[1:]) for o in objects]
    items += [(t, 2, c) for t, c in fl.commands]
    items.sort(key=lambda a: (a[0], a[1]))
    track = []
    for t_rx, kind, item in items:
        if kind == 0:
            est.add_navdata(item)
            if item.seq % 4 == 0:
                s = est.state()
                track.append((s.t, s.x[1], fl.truth_at(s.t)[1]))
        elif kind == 1:
            est.add_object_pose(*item)
        else:
            est.add_command(t_rx, item)
    est.state()
    return est, burst_times, np.array(track)


def _outcomes(est, times):
    by_t = {c.t: c.accepted for c in est.corrections if c.source == "object"}
    return [by_t[t] for t in times]


def test_consistent_ten_pose_jump_relocks():
    """Ten poses of a landmark suddenly stored 0.4 m to the left (the same offset in each): five
    are gated, the sixth re-locks the filter onto the shifted frame (the filter is then within
    8 cm of the shifted position: 0.4 m offset, noise and the 0.13 s of the re-lock), the rest
    of the jump is accepted, and after the jump the filter re-locks back."""
    shift = make_transform(np.eye(3), np.array([0.0, 0.4, 0.0]))
    est, times, track = _run(lambda k, c2o, o2w: (c2o, shift @ o2w))
    outcome = _outcomes(est, times)
    assert outcome == [False] * 5 + [True] * 5
    assert est.relocks == 2  # onto the jump, and back after it
    during = track[(track[:, 0] > times[7]) & (track[:, 0] < times[-1])]
    assert len(during) > 0
    np.testing.assert_allclose(during[:, 1] - during[:, 2], 0.4, atol=0.08)
    after = track[track[:, 0] > times[-1] + 0.5]
    assert np.max(np.abs(after[:, 1] - after[:, 2])) < 0.05  # back in the true frame


def test_burst_of_ten_random_outliers_does_not_relock():
    """Ten consecutive poses each off by an independent random ~1 m offset and ~20 deg yaw:
    all are gated, the filter is never re-locked onto them and stays within 5 cm of the truth
    in y (the old rule accepted the sixth one ungated and jumped by up to a metre)."""
    rng = np.random.default_rng(5)

    def scramble(k, c2o, o2w):
        wrong = make_transform(rot_z(rng.normal(0.0, math.radians(20.0))), rng.normal(0.0, 0.6, 3))
        return c2o, wrong @ o2w

    est, times, track = _run(scramble)
    assert _outcomes(est, times) == [False] * BURST
    assert est.relocks == 0
    assert np.max(np.abs(track[:, 1] - track[:, 2])) < 0.05
    # the good poses after the burst are accepted at once by the gate
    after = [c.accepted for c in est.corrections if c.source == "object" and c.t > times[-1]]
    assert after[:10] == [True] * 10
