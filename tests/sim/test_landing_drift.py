"""A landing from 1 m stays in place: the firmware holds hover on its optical flow, and without flow
(a plain surface, the last 5 cm) on its accelerometers and rotor-drag model, which measure the
airspeed: the drone moves with the air, at the air's speed, it does not fly away."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from labdrone.drone.sim import SimDrone
from labdrone.drone.sim.dynamics import GRAVITY
from labdrone.drone.sim.navdata import AERO_BLEND_TIME_S, AeroVelocityObserver
from labdrone.drone.types import Command, ControlState
from labdrone.lab import HomeConfig

from .conftest import Flight, goto_on_truth

_PLAIN_PATCH_XY = (3.4, 1.35)  # on the floor's plain patch (x 2.9..4.9, y 0.3..2.4), > 0.8 m from benches


def _land_from_1m(lab, renderer, *, seed: int, home=(0.0, 0.0), wind: dict | None = None):
    """Take off at ``home``, climb to 1 m, hover 1.5 s, land. Returns the truth states (n, 10) while
    LANDING, from the land command's arrival to touchdown, and their times."""
    sim = replace(lab.sim, wind=replace(lab.sim.wind, **(wind or {})))
    drone = SimDrone(replace(lab, sim=sim, home=HomeConfig(position_m=home)), seed=seed, renderer=renderer)
    f = Flight(drone)
    f.run(0.2)
    f.takeoff(2.5)
    f.run(4.5, goto_on_truth(drone, (home[0], home[1], 1.0)))
    f.run(6.0, Command.hover_command())
    drone.land()
    f.run(9.5, Command.hover_command())
    truth = drone.truth
    codes = truth.control_state_codes
    landing = np.flatnonzero(codes == int(ControlState.LANDING))
    assert landing.size and codes[-1] == int(ControlState.LANDED)
    idx = np.append(landing, landing[-1] + 1)  # and the touchdown sample
    return truth.t[idx], truth.states[idx]


def test_landing_from_1m_over_the_floor_stays_within_the_pad_tolerance_in_gusts(lab, shared_renderer):
    """Over the textured floor at the pad, lab gusts on (0.05 m/s, 2 s): < 10 cm from land to touchdown, < 6 cm/s."""
    assert lab.sim.wind.gust_std_m_s > 0.0  # gusts on: the lab's own
    nav, dyn = lab.sim.navdata, lab.sim.dynamics
    # The flow hold brakes its belief (1 + s) v + b: it settles at v = -b / (1 + s + k tau) (see
    # test_navdata), 1.8 cm/s for the default bias, 4.6 cm over the 2.6 s descent. The P hold lets
    # k tau / (1 + k tau) = 27 % of the wind through: 1.4 cm/s std per axis; the air moves 0.1 m std
    # per axis in the descent, the drone 2.8 cm of that. Bounds: the drift alone must not use up the
    # mission's 10 cm landing limit (bias drift + 1.9 sigma of the gust share), and the speed stays
    # under the bias drift + 3 sigma of the gust share (1.8 + 4.1 cm/s).
    bias_speed = math.hypot(*nav.velocity_bias_m_s) / (
        1 + nav.velocity_scale_error + dyn.drag_linear_per_s * dyn.hover_brake_time_constant_s)
    assert bias_speed == pytest.approx(0.0176, abs=5e-4)  # the figure the bounds above are built on
    for seed in range(4):
        t, x = _land_from_1m(lab, shared_renderer, seed=seed)
        assert x[0, 2] == pytest.approx(1.0, abs=0.06)
        drift = np.hypot(*(x[-1, :2] - x[0, :2]))
        speed = np.hypot(x[:, 3], x[:, 4]).max()
        assert drift < 0.10 and speed < 0.06, (seed, drift, speed)


def test_landing_without_flow_moves_with_the_gusts_not_away(lab, shared_renderer):
    """Over the plain patch (no flow from take-off to touchdown), gusts on: < 30 cm and < 0.2 m/s per landing."""
    # Without flow the hold keeps the drone still in the air: it moves with the gusts (std 0.05 m/s
    # per axis, 2 s correlation: the air itself moves 0.1 m std per axis in the 2.6 s descent);
    # 0.3 m is 3 sigma of that, 0.2 m/s 4 sigma of the gust speed. The open-loop dead reckoning this
    # replaced reached 0.40-0.52 m and 0.21-0.30 m/s on these seeds.
    for seed in range(4):
        t, x = _land_from_1m(lab, shared_renderer, seed=seed, home=_PLAIN_PATCH_XY)
        assert x[0, 2] == pytest.approx(1.0, abs=0.06)
        drift = np.hypot(*(x[-1, :2] - x[0, :2]))
        speed = np.hypot(x[:, 3], x[:, 4]).max()
        assert drift < 0.3 and speed < 0.2, (seed, drift, speed)


def test_landing_without_flow_drifts_at_the_wind_speed_plus_the_attitude_bias_leak(lab, shared_renderer):
    """Steady 8 cm/s wind, no gusts, no flow: the mean ground velocity while landing is the wind plus the
    gravity the attitude bias leaks into the observer, tau g sin(bias) / (1 + k tau_hold), within 1.5 cm/s."""
    nav, dyn = lab.sim.navdata, lab.sim.dynamics
    wind = np.array([0.08, 0.0])
    # measured roll/pitch biased by (r, p): R(r, p) (0, 0, g) leaks (g sin p, -g sin r) into the
    # integrated acceleration; the observer settles tau times that off, the P hold brakes the belief
    # against drag k: v - w = -tau L / (1 + k tau_hold)
    r, p = (math.radians(a) for a in nav.attitude_bias_deg)
    leak = GRAVITY * np.array([math.sin(p), -math.sin(r)])
    expected = wind - AERO_BLEND_TIME_S * leak / (1 + dyn.drag_linear_per_s * dyn.hover_brake_time_constant_s)
    for seed in range(2):
        t, x = _land_from_1m(lab, shared_renderer, seed=seed, home=_PLAIN_PATCH_XY,
                             wind={"gust_std_m_s": 0.0, "mean_m_s": tuple(wind)})
        assert x[0, 2] == pytest.approx(1.0, abs=0.06)
        mean_v = (x[-1, :2] - x[0, :2]) / (t[-1] - t[0])  # yaw stays 0: heading frame = world
        # 1.5 cm/s: the observer's accelerometer noise (0.08 m/s^2 / k at 200 Hz, low-passed over
        # 0.5 s: 1.3 cm/s) averaged over the ~5 blend times of the descent, and the descent's start
        np.testing.assert_allclose(mean_v, expected, atol=0.015)


def test_aero_observer_error_decays_with_its_blend_time_on_a_drag_decelerated_body():
    """Level body coasting on drag (f = (-k v, g)): the belief's error shrinks by exactly (1 - dt/tau) a sample."""
    k, dt = 0.42, 0.005
    obs = AeroVelocityObserver(drag_per_s=k)
    v_true = np.array([0.3, -0.1])
    belief = np.zeros(2)  # the flow dropped out with a 0.3 m/s error
    n = int(2 * AERO_BLEND_TIME_S / dt)
    for _ in range(n):
        # the exact discrete coast: v+ = v (1 - k dt), whose acceleration -k v the accelerometer reads
        f_body = np.array([-k * v_true[0], -k * v_true[1], 9.81])
        belief = obs.update(belief, f_body, roll=0.0, pitch=0.0, yaw_rate=0.0, dt=dt)
        v_true = v_true * (1.0 - k * dt)
    # e+ = e (1 - dt / tau): integrating the true acceleration and pulling to the true airspeed
    e0 = -np.array([0.3, -0.1])
    np.testing.assert_allclose(belief - v_true, e0 * (1.0 - dt / AERO_BLEND_TIME_S) ** n, atol=1e-12)


def test_aero_observer_turns_with_the_heading_frame():
    """Yawing at 1 rad/s for 0.5 s, a held belief (tau huge) turns by -0.5 rad in the heading frame."""
    obs = AeroVelocityObserver(drag_per_s=0.42, blend_time_s=1e9)
    belief = np.array([0.2, 0.0])
    for _ in range(100):
        belief = obs.update(belief, np.array([0.0, 0.0, 9.81]), roll=0.0, pitch=0.0, yaw_rate=1.0, dt=0.005)
    # a world-fixed velocity seen from a frame turned left by 0.5 rad points 0.5 rad to the right
    np.testing.assert_allclose(belief, 0.2 * np.array([math.cos(0.5), -math.sin(0.5)]), atol=1e-6)


def test_aero_observer_refuses_a_non_positive_drag_or_blend_time():
    """k and tau must be finite and > 0: the error names the argument and the value."""
    with pytest.raises(ValueError, match="drag_per_s.*0.0"):
        AeroVelocityObserver(drag_per_s=0.0)
    with pytest.raises(ValueError, match="blend_time_s.*nan"):
        AeroVelocityObserver(drag_per_s=0.42, blend_time_s=float("nan"))
