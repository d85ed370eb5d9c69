"""The estimator on the simulator's own streams (SimDrone + SimSlamSensor, its own dynamics)."""

import numpy as np
import pytest

from labdrone.drone.types import Command

pytestmark = pytest.mark.slow


def test_simulated_flight_scale_and_pose():
    """Take-off, then up/down between 0.8 and 1.6 m on the estimate: the unknown SLAM map scale
    (0.43) is recovered with a reported accuracy under 2% that covers its error, the world source takes over, and the estimate stays within
    15 cm (xy: navdata drift before the map is usable, then SLAM noise) and 5 cm (z) of the truth."""
    from labdrone.drone.sim import SimDrone
    from labdrone.estimation.estimator import Estimator
    from labdrone.lab import default_lab_path, load_lab

    lab = load_lab(default_lab_path())
    drone = SimDrone(lab, seed=3)
    est = Estimator()
    drone.takeoff()
    dt = 1.0 / 30.0
    errors = []
    for k in range(int(24.0 / dt)):
        t = k * dt
        drone.step_to(t)
        for sample in drone.poll_navdata():
            est.add_navdata(sample)
        for pose in drone.poll_visual_poses():
            est.add_visual_pose(pose)
        state = est.predict(t + est.config.control_delay_s)
        if t < 4.0:
            command = Command.hover_command()
        else:  # a slow climb/descent every 4 s, closed on the estimate (thesis §3.8.2 stage 1)
            target = 1.6 if int((t - 4.0) / 4.0) % 2 == 0 else 0.8
            command = Command(gaz=float(np.clip(1.5 * (target - state.x[2]), -1.0, 1.0)))
        drone.send(command)
        est.add_command(t, command)
        if t > 19.0:
            latest = est.state()
            errors.append(latest.x[:3] - drone.truth.at(latest.t).position)
    # The scale's error is within 3 of its own reported standard errors, and that is under 2%
    # (seeds 1-4 of the simulator's present streams: -0.01%, -0.53%, -2.55% +- 1.51%, -0.41%).
    rel_error = est.map_scale.scale / lab.sim.slam.scale - 1.0
    assert est.map_scale.good and est.map_scale.accuracy < 0.02
    assert abs(rel_error) < 3.0 * est.map_scale.accuracy
    assert est.active_source == "world" and est.accepted["world"] > 200
    err = np.abs(np.array(errors))
    assert err[:, :2].max() < 0.15
    assert err[:, 2].max() < 0.05
