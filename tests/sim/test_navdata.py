"""Navdata statistics against the configured values: rates, loss, delays, noise, biases, drift,
and the sensors' view of the room (ultrasound steps, optical-flow dropouts)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.drone.types import Command, ControlState, StateBit
from labdrone.geometry import wrap_angle

from .conftest import goto_on_truth


@pytest.fixture(scope="module")
def hover_record(lab):
    """A 40 s hover over the textured floor near home, polled like the executive does."""
    from dataclasses import replace

    from labdrone.drone.sim import SimDrone

    from .conftest import Flight

    drone = SimDrone(replace(lab, sim=replace(lab.sim, wind=replace(lab.sim.wind, gust_std_m_s=0.0))), seed=21)
    f = Flight(drone)
    polls = []  # (poll time, samples)
    f.run(0.2)
    drone.takeoff()
    t = f.t
    while t < 45.0:
        t += 1.0 / 30.0
        drone.send(Command.hover_command())
        drone.step_to(t)
        polls.append((t, drone.poll_navdata()))
    return drone, polls


def _hovering(drone, polls):
    samples = [s for _, batch in polls for s in batch if s.t_capture > 6.0]
    truth = [drone.truth.at(s.t_capture) for s in samples]
    assert all(tr.control_state == ControlState.HOVERING for tr in truth)
    return samples, truth


def test_navdata_rate_sequence_and_loss_match_config(hover_record):
    """Packets are sent every 1/rate_hz s; the lost share matches sim.navdata.loss (4-sigma binomial)."""
    drone, polls = hover_record
    cfg = drone.lab.sim.navdata
    sent = drone.truth.navdata_sent
    t_cap = np.array([s.t_capture for s, _ in sent])
    np.testing.assert_allclose(np.diff(t_cap), 1.0 / cfg.rate_hz, atol=1e-9)
    n = len(sent)
    lost = sum(1 for _, ok in sent if not ok) / n
    assert lost == pytest.approx(cfg.loss, abs=4 * math.sqrt(cfg.loss * (1 - cfg.loss) / n))
    got = [s for _, batch in polls for s in batch]
    seqs = [s.seq for s in got]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # stale (reordered) packets dropped
    received_rate = len(got) / (got[-1].t_capture - got[0].t_capture)
    assert received_rate == pytest.approx(cfg.rate_hz * (1 - cfg.loss), rel=0.01)


def test_navdata_delay_matches_config_and_nothing_arrives_early(hover_record):
    """t_received - t_capture >= delay_s, distributed as delay + half-normal jitter through a FIFO link;
    no sample is handed over before it arrives."""
    drone, polls = hover_record
    cfg = drone.lab.sim.navdata
    d = np.array([s.t_received - s.t_capture for _, batch in polls for s in batch])
    assert d.min() >= cfg.delay_s - 1e-12
    # the link draws delay + |N(0, jitter)|, then holds a packet behind a later predecessor (FIFO):
    # the oracle is that same recursion applied to the half-normal's moments, computed by simulation
    rng = np.random.default_rng(0)
    raw = cfg.delay_s + cfg.jitter_s * np.abs(rng.standard_normal(200_000))
    t_send = np.arange(raw.size) / cfg.rate_hz
    fifo = np.maximum.accumulate(t_send + raw) - t_send
    assert d.mean() == pytest.approx(fifo.mean(), abs=4 * fifo.std() / math.sqrt(len(d)))
    assert d.std() == pytest.approx(fifo.std(), rel=0.06)
    assert cfg.delay_s + cfg.jitter_s * math.sqrt(2 / math.pi) <= d.mean() <= cfg.delay_s + 2 * cfg.jitter_s
    assert all(s.t_received <= t_poll + 1e-12 for t_poll, batch in polls for s in batch)


def test_attitude_noise_and_bias_match_config(hover_record):
    """roll/pitch minus truth: mean = attitude_bias_deg, std = attitude_noise_deg (the ~0.5 deg accuracy)."""
    drone, polls = hover_record
    cfg = drone.lab.sim.navdata
    samples, truth = _hovering(drone, polls)
    for i, name in enumerate(("roll", "pitch")):
        err = np.degrees([getattr(s, name) - getattr(tr, name) for s, tr in zip(samples, truth)])
        n = len(err)
        assert err.mean() == pytest.approx(cfg.attitude_bias_deg[i], abs=4 * cfg.attitude_noise_deg / math.sqrt(n))
        assert err.std() == pytest.approx(cfg.attitude_noise_deg, rel=0.05)
        assert np.sqrt(np.mean(err ** 2)) < 0.5  # "accurate to about 0.5 deg"


def test_yaw_drifts_at_the_configured_rate(hover_record):
    """Navdata yaw minus truth is an arbitrary origin plus yaw_drift_deg_s * t plus white noise."""
    drone, polls = hover_record
    cfg = drone.lab.sim.navdata
    samples, truth = _hovering(drone, polls)
    t = np.array([s.t_capture for s in samples])
    err = np.unwrap([float(wrap_angle(s.yaw - tr.yaw)) for s, tr in zip(samples, truth)])
    slope, intercept = np.polyfit(t, np.degrees(err), 1)
    # slope std of a 39 s fit with 0.1 deg noise and ~7800 points is ~1e-4 deg/s
    assert slope == pytest.approx(cfg.yaw_drift_deg_s, abs=1e-3)
    residual = np.degrees(err) - (slope * t + intercept)
    assert residual.std() == pytest.approx(cfg.yaw_noise_deg, rel=0.05)


def test_flow_velocity_noise_bias_and_scale_match_config(hover_record):
    """Over texture, vx/vy = (1 + scale error) v_heading + bias + noise: mean and std as configured."""
    drone, polls = hover_record
    cfg = drone.lab.sim.navdata
    samples, truth = _hovering(drone, polls)
    assert all(s.state & StateBit.VISION for s in samples)
    errs = []
    for s, tr in zip(samples, truth):
        c, sn = math.cos(tr.yaw), math.sin(tr.yaw)
        v_heading = np.array([c * tr.velocity[0] + sn * tr.velocity[1], -sn * tr.velocity[0] + c * tr.velocity[1]])
        errs.append(np.array([s.vx, s.vy]) - (1 + cfg.velocity_scale_error) * v_heading)
    errs = np.array(errs)
    n = len(errs)
    clearance = np.mean([tr.position[2] for tr in truth])
    noise = cfg.velocity_noise_m_s * max(1.0, clearance / 1.5)
    np.testing.assert_allclose(errs.mean(axis=0), cfg.velocity_bias_m_s, atol=4 * noise / math.sqrt(n))
    np.testing.assert_allclose(errs.std(axis=0), noise, rtol=0.05)


def test_hover_drifts_against_the_flow_bias(hover_record):
    """The firmware brakes the velocity it believes, a = -(1 + k) v + b) / tau, against drag k1 v: the
    true hover drift settles at v = -b / (1 + k + k1 tau)."""
    drone, polls = hover_record
    cfg = drone.lab.sim.navdata
    _, truth = _hovering(drone, polls)
    v = np.array([[math.cos(tr.yaw) * tr.velocity[0] + math.sin(tr.yaw) * tr.velocity[1],
                   -math.sin(tr.yaw) * tr.velocity[0] + math.cos(tr.yaw) * tr.velocity[1]] for tr in truth])
    dyn = drone.lab.sim.dynamics
    expected = -np.array(cfg.velocity_bias_m_s) / (
        1 + cfg.velocity_scale_error + dyn.drag_linear_per_s * dyn.hover_brake_time_constant_s)
    # small-angle thrust and the quadratic drag at 1 cm/s change this by < 1e-3 m/s; the flow noise
    # averages out over 39 s
    np.testing.assert_allclose(v.mean(axis=0), expected, atol=1.5e-3)


def test_altitude_and_accelerometer_match_truth(hover_record):
    """Ultrasound = clearance / cos(tilt) + noise (std as configured); az = g + noise at hover."""
    drone, polls = hover_record
    cfg = drone.lab.sim.navdata
    samples, truth = _hovering(drone, polls)
    expected = np.array([(tr.position[2] - drone.lab.floor_height_at(*tr.position[:2]))
                         / (math.cos(tr.roll) * math.cos(tr.pitch)) for tr in truth])
    err = np.array([s.altitude for s in samples]) - expected
    assert abs(err.mean()) < 4 * cfg.altitude_noise_m / math.sqrt(len(err))
    assert err.std() == pytest.approx(cfg.altitude_noise_m, rel=0.05)
    az = np.array([s.az for s in samples])
    assert az.mean() == pytest.approx(9.81, abs=0.01)
    assert az.std() == pytest.approx(cfg.accel_noise_m_s2, rel=0.1)


def test_control_states_in_navdata_follow_the_firmware(hover_record):
    """Navdata reports LANDED, then TAKING_OFF, then HOVERING, with the FLYING bit once airborne."""
    _, polls = hover_record
    states = [s.control_state for _, batch in polls for s in batch]
    order = [states[0]] + [b for a, b in zip(states, states[1:]) if a != b]
    assert order == [ControlState.LANDED, ControlState.TAKING_OFF, ControlState.HOVERING]
    first = [s for _, batch in polls for s in batch]
    assert not first[0].flying and first[-1].flying


def test_ultrasound_jumps_over_the_floor_step_and_flow_drops_over_the_plain_patch(make_drone, flight):
    """Crossing the cable cover the ultrasound reads 6 cm less; over the plain floor patch the VISION
    bit clears and the velocity error wanders slowly (the accelerometer/drag-model observer, a
    low-passed error) instead of staying at the flow's white noise."""
    drone = make_drone(seed=22, navdata={"loss": 0.0}, wind={"gust_std_m_s": 0.0})
    f = flight(drone)
    f.takeoff(4.0)
    f.run(14.0, goto_on_truth(drone, (2.2, 0.3)))  # centre of the 0.06 m cable cover
    f.run(24.0, goto_on_truth(drone, (3.9, 1.35)))  # centre of the plain patch
    f.run(30.0, goto_on_truth(drone, (3.9, 1.35)))
    lab = drone.lab
    cover = next(b for b in lab.benches if b.name == "cable_cover")
    over_cover, over_floor = [], []
    for s in f.navdata:
        if not 4.0 < s.t_capture < 14.0:
            continue
        tr = drone.truth.at(s.t_capture)
        residual = s.altitude - tr.position[2] / (math.cos(tr.roll) * math.cos(tr.pitch))
        (over_cover if cover.contains_xy(*tr.position[:2]) else over_floor).append(residual)
    assert len(over_cover) > 100 and len(over_floor) > 100
    assert np.mean(over_cover) == pytest.approx(-cover.height_m, abs=0.005)
    assert np.mean(over_floor) == pytest.approx(0.0, abs=0.005)

    patch = [s for s in f.navdata if s.t_capture > 24.0]
    assert patch and not any(s.state & StateBit.VISION for s in patch)
    # on the way, over the speckled floor tiles before the cable cover (its laminate is plain too)
    early = [s for s in f.navdata if 5.0 < s.t_capture < 14.0 and 0.4 < drone.truth.at(s.t_capture).position[0] < 1.8]
    assert all(s.state & StateBit.VISION for s in early)

    def velocity_error(samples):
        e = []
        for s in samples:
            tr = drone.truth.at(s.t_capture)
            c, sn = math.cos(tr.yaw), math.sin(tr.yaw)
            e.append([s.vx - (c * tr.velocity[0] + sn * tr.velocity[1]),
                      s.vy - (-sn * tr.velocity[0] + c * tr.velocity[1])])
        return np.array(e)

    e_patch = velocity_error(patch)
    # no flow: the observer's error is correlated over its 0.5 s blend time, flow noise is white
    lag1 = np.corrcoef(e_patch[:-1, 0], e_patch[1:, 0])[0, 1]
    e_early = velocity_error(early)
    lag1_early = np.corrcoef(e_early[:-1, 0], e_early[1:, 0])[0, 1]
    assert lag1 > 0.9 and abs(lag1_early) < 0.1
