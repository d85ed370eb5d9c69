"""The estimator on the simulator's own streams (SimDrone + SimSlamSensor, its own dynamics)."""

import numpy as np
import pytest

from labdrone.drone.types import Command

pytestmark = pytest.mark.slow


def _fly_up_down(seed):
    """Take-off, hover to 4 s, then a slow climb/descent between 0.8 and 1.6 m every 4 s to 24 s,
    closed on the estimate (thesis §3.8.2 stage 1). Returns (lab, estimator, position errors
    (n, 3) of the newest estimate against the truth after 19 s)."""
    from labdrone.drone.sim import SimDrone
    from labdrone.estimation.estimator import Estimator
    from labdrone.lab import default_lab_path, load_lab

    lab = load_lab(default_lab_path())
    drone = SimDrone(lab, seed=seed)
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
        else:
            target = 1.6 if int((t - 4.0) / 4.0) % 2 == 0 else 0.8
            command = Command(gaz=float(np.clip(1.5 * (target - state.x[2]), -1.0, 1.0)))
        drone.send(command)
        est.add_command(t, command)
        if t > 19.0:
            latest = est.state()
            errors.append(latest.x[:3] - drone.truth.at(latest.t).position)
    return lab, est, np.array(errors)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_simulated_flight_scale_and_pose(seed):
    """An up/down manoeuvre recovers the unknown SLAM map scale (0.43) within 2% (issue 4) with a
    reported accuracy under 2%, the world source takes over, and the estimate stays within 15 cm
    (xy: navdata drift before the map is usable, then SLAM noise) and 5 cm (z) of the truth."""
    lab, est, errors = _fly_up_down(seed)
    # 2%: the bound of issue 4. What remains once the end points pair both streams at the same
    # instants is the SLAM sensor's drift (a random walk, 1 cm per sqrt(m) travelled): seeds
    # 1-20 give a mean error of +0.01%, RMS 0.69% (reported accuracies 0.50-0.94%), the largest
    # -1.84% (seed 3, 3.1 of its reported 0.59%); unpaired they gave a mean -0.66%, seed 3 -2.55%.
    assert est.map_scale.scale == pytest.approx(lab.sim.slam.scale, rel=0.02)
    assert est.map_scale.good and est.map_scale.accuracy < 0.02
    assert est.active_source == "world" and est.accepted["world"] > 200
    err = np.abs(errors)
    assert err[:, :2].max() < 0.15
    assert err[:, 2].max() < 0.05
