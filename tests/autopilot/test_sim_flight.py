"""The whole loop in the simulator: SimDrone (its own dynamics) -> Estimator -> Autopilot -> SimDrone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.autopilot import Autopilot, Setpoint
from labdrone.geometry import angle_diff

pytestmark = pytest.mark.slow


def _fly(targets, *, seed: int, t_max: float):
    """Fly the targets in order, each until reached; returns per-target records and the drone."""
    from labdrone.drone.sim import SimDrone
    from labdrone.estimation.estimator import Estimator
    from labdrone.lab import default_lab_path, load_lab

    lab = load_lab(default_lab_path())
    drone = SimDrone(lab, seed=seed)
    # the SLAM sensor's scale is taken as known: map-scale estimation is tested in tests/estimation
    est = Estimator(known_map_scale=lab.sim.slam.scale)
    ap = Autopilot()
    drone.takeoff()
    pending = list(targets)
    records = []
    current = None
    dt = 1.0 / 30.0
    for k in range(int(t_max / dt) + 1):
        t = k * dt
        drone.step_to(t)
        for sample in drone.poll_navdata():
            est.add_navdata(sample)
        for pose in drone.poll_visual_poses():
            est.add_visual_pose(pose)
        if current is None and t >= 3.0 and pending:  # after the take-off
            current = {"target": pending.pop(0), "set_at": t, "reached_at": None, "yaw": [], "modes": set()}
            ap.set_target(current["target"])
        if current is None:
            continue
        command = ap.update(est.predict(t + est.config.control_delay_s), t, metric=True)  # scale given as known
        drone.send(command)
        est.add_command(t, command)
        current["yaw"].append(drone.truth.at(t).yaw)
        current["modes"].add(ap.status.mode)
        if ap.reached(t):
            current["reached_at"] = t
            records.append(current)
            current = None
            if not pending:
                break
    return records, drone, ap, t


def test_goto_and_yaw_across_180_in_the_simulator():
    """Two gotos (yaw 150 deg, then 210 deg = -150 deg, through ±180) complete in the simulator, the
    second turning the short way; the true pose ends within 0.25 m and 3 deg of the target."""
    first = Setpoint(1.0, 0.5, 1.2, math.radians(150.0))
    second = Setpoint(1.0, 0.5, 1.2, math.radians(210.0))
    records, drone, ap, t_end = _fly([first, second], seed=5, t_max=40.0)
    assert len(records) == 2, "a target was not reached within 40 s"
    for rec in records:
        assert rec["modes"] == {"active"}  # never fell back to hover: the estimate stayed fresh
        assert rec["reached_at"] - rec["set_at"] < 15.0
    yaw = np.array(records[1]["yaw"])
    # short way from 150 to 210: through 180, never back through 0 (|yaw| stays above 140 deg)
    assert np.all(np.abs(yaw) > math.radians(140.0))
    assert np.any(yaw < 0.0) and np.any(yaw > 0.0)
    truth = drone.truth.at(t_end)
    # 0.25 m: the estimate's own error against the truth is ~0.1 m here (map alignment, SLAM noise)
    assert np.linalg.norm(truth.position - second.position) < 0.25
    assert abs(angle_diff(truth.yaw, second.yaw)) < math.radians(3.0)
