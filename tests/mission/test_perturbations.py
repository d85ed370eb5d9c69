"""Thesis §3.8.1's perturbation experiments during the inspection, and an instrument carried
across the room: the drone recovers the stand-off view each time.

One flight with four velocity kicks (x, y, yaw, z — the thesis could not recover from z, whose
ultrasound jump looked like a floor step) and one with the oscilloscope carried 0.5 m along the
bench at 2.5 cm/s, both on ``data/inspect_then_land.xml`` (the first three stages, then land).
The errors are the true camera's against the true instrument (ground truth).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.autopilot import fronto_parallel_camera_to_object
from labdrone.drone.types import CameraId
from labdrone.geometry import invert_transform, pose_to_transform, rotation_angle
from labdrone.executive.mission_run import fly_mission
from labdrone.executive.mission_session import MissionSetup

from .conftest import INSPECT_THEN_LAND, lab_variant

pytestmark = pytest.mark.slow

KICKS = (("x", 32.0, 0.8), ("y", 38.0, 0.8), ("yaw", 44.0, 120.0), ("z", 50.0, 0.6))  # axis, t (s), delta
RECOVERY_S = 5.0
RECOVERED_M = 0.05  # back in the hold: the centring criterion itself (5 cm), as for the inspection
# the height loop descends at half its climb gain (the model's doubled descent, see Autopilot):
# back from a 16 cm push up takes ~7 s
RECOVERY_Z_S = 9.0
# The inspection starts ~20-24 s into these flights; it must outlast the last kick plus its recovery
# (50 + 9 s) and the carried instrument's path (42-62 s), and leave the follower 5 s to settle after
# the stop (the settled check looks at the inspection's last second).
INSPECT_S = 50.0


def _view_errors(run, t_from: float, t_to: float):
    """(t, lateral error m, angle deg, 3-D error m) of the true camera against the stand-off view
    of the true instrument, every 30 ms in [t_from, t_to]."""
    mission, truth = run.mission, run.drone.truth
    inst = mission.lab.instrument("oscilloscope")
    desired = fronto_parallel_camera_to_object(mission.lab.mission.instrument_standoff_m)
    c2b = mission.camera_to_body[CameraId.FRONT]
    out = []
    for i in np.nonzero((truth.t >= t_from) & (truth.t <= t_to))[0][::6]:
        s = truth.states[i]
        c2w = pose_to_transform(s[0:3], s[6], s[7], s[8]) @ c2b
        c2o = invert_transform(inst.plane_to_world(float(truth.t[i]))) @ c2w
        err = c2o[:3, 3] - desired[:3, 3]
        angle = math.degrees(rotation_angle(desired[:3, :3].T @ c2o[:3, :3]))
        out.append((truth.t[i], math.hypot(err[0], err[1]), angle, float(np.linalg.norm(err))))
    return np.array(out)


def _inspection(run):
    events = run.mission.log.events
    start = next(t for t, k, _ in events if k == "inspect_start")
    end = next(t for t, k, d in events if k == "inspect_end")
    return start, end


@pytest.fixture(scope="module")
def kicked(lab_dir):
    kicks = "".join(f'\n[[sim.kicks]]\nt_s = {t}\naxis = "{axis}"\ndelta = {d}\n' for axis, t, d in KICKS)
    (lab_dir / "kicks").mkdir()
    lab = lab_variant(lab_dir / "kicks", kicks)
    return fly_mission(INSPECT_THEN_LAND, seed=2, lab_path=lab, setup=MissionSetup(inspect_s=INSPECT_S))


def test_kicks_happen_during_the_inspection(kicked):
    """Precondition: every kick hits while the drone inspects, and the inspection completes."""
    start, end = _inspection(kicked)
    assert all(start < t < end - (RECOVERY_Z_S if a == "z" else RECOVERY_S) for a, t, _ in KICKS), (start, end)
    assert kicked.result.ok, kicked.summary.reason
    assert len(kicked.drone.truth.events_of("kick")) == len(KICKS)


@pytest.mark.parametrize("axis,t_kick,delta", KICKS)
def test_recovers_from_each_kick(kicked, axis, t_kick, delta):
    """Each kick pushes the camera off the stand-off view (> 10 cm or > 5 deg, so it really was a
    kick); within 5 s (z: 9 s) the drone is back in the centred view (lateral < 5 cm and angle
    < 5 deg, the inspection's own criterion) for 1 s."""
    window = RECOVERY_Z_S if axis == "z" else RECOVERY_S
    err = _view_errors(kicked, t_kick, t_kick + window + 1.0)
    assert np.max(err[:, 3]) > 0.10 or np.max(err[:, 2]) > 5.0
    ok = (err[:, 1] < RECOVERED_M) & (err[:, 2] < 5.0)
    hold = 34  # samples of 30 ms: 1 s
    settled = [k for k in range(len(err) - hold) if ok[k:k + hold].all()]
    assert settled and err[settled[0], 0] - t_kick <= window, f"{axis} kick not recovered"


def test_z_kick_is_told_from_a_floor_step(kicked):
    """The vertical kick was taken as motion, not as a floor step: it really moved the drone
    (> 10 cm up), the true height came back within 5 cm of where it was, and the estimated
    height agrees with the truth within 5 cm (a floor-step reading would have shifted it)."""
    t_z = KICKS[3][1]
    truth = kicked.drone.truth
    before = truth.at(t_z - 0.5).position[2]
    peak = max(truth.at(t_z + 0.1 * k).position[2] for k in range(20))
    after = truth.at(t_z + RECOVERY_Z_S).position[2]
    assert peak - before > 0.10
    assert abs(after - before) < 0.05
    rows = kicked.mission.log.rows
    est_z = next(r[3] for r in rows if r[0] >= t_z + RECOVERY_Z_S)
    assert abs(est_z - after) < 0.05


@pytest.fixture(scope="module")
def carried(lab_dir):
    moving = lab_dir / "moving"
    moving.mkdir()
    path = ('\n[[instruments.path]]\nt_s = 0.0\ncenter_m = [5.55, 0.9, 1.05]\nfacing_deg = 180.0\n'
            '[[instruments.path]]\nt_s = 42.0\ncenter_m = [5.55, 0.9, 1.05]\nfacing_deg = 180.0\n'
            '[[instruments.path]]\nt_s = 62.0\ncenter_m = [5.55, 0.4, 1.05]\nfacing_deg = 180.0\n')
    # the keyframes go right after the oscilloscope's own keys (TOML: sub-tables of the last [[instruments]])
    lab = lab_variant(moving, replace={r'(screen_px = \[40, 40, 300, 230\].*\n)': r'\1' + path.replace('\\', '\\\\')})
    return fly_mission(INSPECT_THEN_LAND, seed=4, lab_path=lab, setup=MissionSetup(inspect_s=INSPECT_S))


def test_carried_instrument_is_followed(carried):
    """While the oscilloscope is carried 0.5 m along the bench (2.5 cm/s), the drone follows it:
    lateral error under 5 cm for at least 90 % of the time it moves, and the camera ends 0.5 m
    (+-10 cm) further along y, centred again (5 cm) on the instrument's new place."""
    assert carried.result.ok, carried.summary.reason
    start, end = _inspection(carried)
    assert start < 42.0 and end > 64.5, (start, end)
    err = _view_errors(carried, 42.0, 62.0)
    assert np.mean((err[:, 1] < 0.05) & (err[:, 2] < 5.0)) >= 0.90
    truth = carried.drone.truth
    c2b = carried.mission.camera_to_body[CameraId.FRONT]

    def camera_y(t: float) -> float:
        s = truth.at(t)
        return float((pose_to_transform(s.position, s.roll, s.pitch, s.yaw) @ c2b)[1, 3])

    # each end is within the 5 cm centring band: the displacement within twice that
    # the integral taken up while following overshoots 5-6 cm after the stop, then settles: judged
    # over the last second of the inspection (>= 2.5 s after the stop), within the 5 cm
    settled = _view_errors(carried, max(64.5, end - 1.5), end - 0.5)
    assert len(settled) > 10 and np.all(settled[:, 1] < RECOVERED_M)
    assert camera_y(end - 1.0) - camera_y(41.0) == pytest.approx(-0.5, abs=0.10)
