"""A height step down in the simulator: the autopilot's descent compensation against the simulated
firmware's climb/descent asymmetry (sim DynamicsConfig.descent_gain, model PredictionParams.descend_gain)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from labdrone.autopilot import Autopilot, Setpoint
from labdrone.autopilot.closed_loop import step_figures
from labdrone.estimation.params import PredictionParams
from labdrone.estimation.state import StateEstimate

pytestmark = pytest.mark.slow

_TICK_S = 1.0 / 30.0
_STEP_AT_S = 9.0


def _z_step(z0: float, z1: float, *, seed: int = 3) -> tuple[dict[str, float], float]:
    """Hover at z0 on the perfect (true) state, step the target to z1; step figures of the true height
    (10 % band) and the firmware's descent gain. A small step keeps gaz unsaturated (linear regime)."""
    from labdrone.drone.sim import SimDrone
    from labdrone.lab import default_lab_path, load_lab

    lab = load_lab(default_lab_path())
    lab = replace(lab, sim=replace(lab.sim, wind=replace(lab.sim.wind, gust_std_m_s=0.0)))
    drone = SimDrone(lab, seed=seed)
    ap = Autopilot()
    drone.takeoff()
    ts, zs = [], []
    for k in range(int((_STEP_AT_S + 7.0) / _TICK_S)):
        t = k * _TICK_S
        drone.step_to(t)
        drone.poll_navdata()
        if t < 3.0:  # take-off
            continue
        goal = z0 if t < _STEP_AT_S else z1
        if ap.target is None or ap.target.z != goal:
            ap.set_target(Setpoint(0.0, 0.0, goal, 0.0))
        s = drone.truth.at(t)
        x = np.r_[s.position, s.velocity, s.roll, s.pitch, s.yaw, s.yaw_rate]
        command = ap.update(StateEstimate(t=t, x=x, P=np.eye(10) * 1e-4, source="world"), t, metric=True)
        drone.send(command)
        if t >= _STEP_AT_S:
            ts.append(t - _STEP_AT_S)
            zs.append(s.position[2])
    return step_figures(np.array(ts), np.array(zs), start=z0, goal=z1, settle_band=0.1), \
        lab.sim.dynamics.descent_gain


def test_simulated_step_down_runs_at_the_gain_the_model_predicts():
    """A 0.3 m step down rises (10-90 %) slower than the same step up by the ratio model/sim descent
    gain (2 / 1.7): the controller divides descending gaz by the model's 2, the simulated firmware
    descends at 1.7x; with a symmetric firmware (the old sim) the ratio was 1.9."""
    up, _ = _z_step(1.0, 1.3)
    down, sim_gain = _z_step(1.3, 1.0)
    assert sim_gain != PredictionParams().descend_gain  # the sim's truth is not the model's
    expected = PredictionParams().descend_gain / sim_gain
    # 8 %: the rise time is read on the 30 Hz tick grid (1/30 s of ~3 s) plus the climb lag's share
    assert down["rise_time_s"] / up["rise_time_s"] == pytest.approx(expected, rel=0.08)
    assert down["overshoot_pct"] < 10.0 and up["overshoot_pct"] < 10.0
