"""The mission scorer on constructed trajectories: `view_errors`, `summarise`'s ground-truth
figures and `verdict` (the thesis' criteria: completed, landed within 10 cm of the pad centre,
held centred — 5 cm in 3-D and 5 deg of the stand-off view — for >= 90 % of the inspection).

The truth is built from the camera pose wanted: the true front camera at the stand-off view of
the real lab's oscilloscope, offset by a known amount in the panel plane (lateral), along the
panel normal (depth) or turned about its own vertical axis (angle); the body pose follows through
the real camera mount. The context is the handful of attributes `summarise` reads.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from labdrone.autopilot import fronto_parallel_camera_to_object
from labdrone.drone.types import CameraId, ControlState
from labdrone.executive.mission import MissionLog
from labdrone.executive.mission_record import summarise, verdict, view_errors
from labdrone.geometry import (
    invert_transform,
    make_transform,
    pose_to_transform,
    rot_y,
    transform_to_pose,
)
from labdrone.lab import default_lab_path, load_lab
from labdrone.lab.overrides import lab_with_overrides

INSTRUMENT = "oscilloscope"
T_START, T_END, T_STOP = 10.0, 30.0, 32.0  # inspection [10, 30] s; the record ends at 32 s
DT = 0.005  # the simulator's truth period (s)


class FakeTruth:
    """What the scorer reads of `labdrone.drone.sim.truth.GroundTruth`."""

    def __init__(self, t, states, final_state: ControlState) -> None:
        self.t, self.states = np.asarray(t), np.asarray(states)
        self.control_states = [ControlState.FLYING] * (len(t) - 1) + [final_state]

    def __len__(self) -> int:
        return len(self.t)


@pytest.fixture(scope="module")
def lab():
    return load_lab(default_lab_path())


def _context(lab, *, standoff: float | None = None):
    standoff = lab.mission.instrument_standoff_m if standoff is None else standoff
    log = MissionLog()
    log.events += [(T_START, "inspect_start", {"instrument": INSTRUMENT, "standoff": standoff}),
                   (T_END, "inspect_end", {"status": "SUCCESS"})]
    return SimpleNamespace(
        lab=lab, log=log, instrument=INSTRUMENT, camera_to_body={CameraId.FRONT: lab.front_camera.camera_to_body},
        stage_log=[(0.0, "IDLE"), (1.0, "INSPECT"), (T_END, "LAND")], navdata=SimpleNamespace(latest=None),
        failsafe="", last_failure="", track_losses=0, switch=SimpleNamespace(events=[]),
        drone=SimpleNamespace())  # not simulated: no ``truth`` of its own


def _truth(lab, camera_offset, *, landing=(0.0, 0.0), final_state=ControlState.LANDED):
    """Truth every 5 ms on [0, T_STOP]: during the inspection the camera at the stand-off view
    moved by ``camera_offset(t)`` -> (4, 4) (left-multiplied in the panel frame, right-multiplied
    when it is a ``("turn", deg)`` about the camera's own y axis); the last sample on the floor at
    ``landing`` (x, y) m from the pad centre."""
    inst = lab.instrument(INSTRUMENT)
    desired = fronto_parallel_camera_to_object(lab.mission.instrument_standoff_m)
    c2b = lab.front_camera.camera_to_body
    t = np.arange(0.0, T_STOP + DT / 2, DT)
    states = np.zeros((len(t), 10))
    for i, ti in enumerate(t):
        panel, turn = camera_offset(ti)
        c2w = inst.plane_to_world(ti) @ panel @ desired @ make_transform(rot_y(math.radians(turn)), np.zeros(3))
        b2w = c2w @ invert_transform(c2b)
        pos, roll, pitch, yaw = transform_to_pose(b2w)
        states[i, 0:3], states[i, 6:9] = pos, (roll, pitch, yaw)
    pad = np.asarray(lab.pad.center_m, dtype=float)
    states[-1, 0:3] = (pad[0] + landing[0], pad[1] + landing[1], 0.0)
    states[-1, 6:9] = 0.0
    return FakeTruth(t, states, final_state)


def _shift(dx=0.0, dz=0.0, turn=0.0, *, during=(T_START, T_END)):
    """A constant offset in the panel frame (x in the plane, z along the normal) and a turn (deg),
    applied for ``during``; the exact stand-off view otherwise."""
    def offset(t):
        if during[0] <= t <= during[1]:
            return make_transform(np.eye(3), np.array([dx, 0.0, dz])), turn
        return np.eye(4), 0.0
    return offset


def _score(lab, offset, **truth_kw):
    context = _context(lab)
    truth = _truth(lab, offset, **truth_kw)
    s = summarise(context, outcome="completed", reason="done", t_end=T_STOP, truth=truth)
    return s, verdict(s)


def test_constructed_truth_round_trips_through_the_camera_mount(lab):
    """Precondition: the body pose stored in the truth puts the camera where it was built (1e-9 m)."""
    truth = _truth(lab, _shift())
    inst = lab.instrument(INSTRUMENT)
    s = truth.states[int(T_START / DT) + 10]
    c2w = pose_to_transform(s[0:3], s[6], s[7], s[8]) @ lab.front_camera.camera_to_body
    want = inst.plane_to_world(0.0) @ fronto_parallel_camera_to_object(lab.mission.instrument_standoff_m)
    assert np.allclose(c2w, want, atol=1e-9)


def test_view_errors_measure_lateral_depth_and_angle(lab):
    """Each column is what was built: 3 cm sideways + 4 cm back -> lateral 3, 3-D 5 cm; a 2 deg
    turn -> 2 deg (1e-6: only float round-off), sampled every 30 ms over the interval."""
    context = _context(lab)
    err = view_errors(context, _truth(lab, _shift(dx=0.03, dz=-0.04)), T_START, T_END)
    assert err.shape[1] == 4
    assert abs(len(err) - (T_END - T_START) / 0.03) <= 1
    assert np.allclose(np.diff(err[:, 0]), 0.03, atol=1e-9)
    assert np.allclose(err[:, 1], 0.03, atol=1e-6) and np.allclose(err[:, 3], 0.05, atol=1e-6)
    assert np.allclose(err[:, 2], 0.0, atol=1e-6)
    turned = view_errors(context, _truth(lab, _shift(turn=2.0)), T_START, T_END, every_s=0.1)
    assert np.allclose(turned[:, 2], 2.0, atol=1e-6) and np.allclose(turned[:, 3], 0.0, atol=1e-6)
    assert abs(len(turned) - (T_END - T_START) / 0.1) <= 1


@pytest.mark.parametrize("dx, ok", [(0.04, True), (0.06, False)])
def test_lateral_4_cm_is_centred_6_cm_is_not(lab, dx, ok):
    s, (success, why) = _score(lab, _shift(dx=dx))
    assert s.centred_fraction == (1.0 if ok else 0.0)
    assert s.median_centre_error_m == pytest.approx(dx, abs=1e-6)
    assert success is ok, why


@pytest.mark.parametrize("turn, ok", [(4.0, True), (6.0, False)])
def test_angle_4_deg_is_centred_6_deg_is_not(lab, turn, ok):
    s, (success, why) = _score(lab, _shift(turn=turn))
    assert s.median_centre_error_deg == pytest.approx(turn, abs=1e-6)
    assert success is ok, why
    if not ok:
        assert "held centred 0 %" in why


def test_a_stand_off_error_alone_of_6_cm_fails(lab):
    """6 cm too far back, square on and on the axis: lateral 0, yet not centred in 3-D."""
    s, (success, why) = _score(lab, _shift(dz=-0.06))
    assert s.median_centre_error_m == pytest.approx(0.0, abs=1e-6)
    assert s.median_standoff_error_m == pytest.approx(0.06, abs=1e-6)
    assert s.max_standoff_error_m == pytest.approx(0.06, abs=1e-6)
    assert s.median_error_3d_m == pytest.approx(0.06, abs=1e-6)
    assert s.centred_fraction == 0.0
    assert not success and "held centred 0 % of the inspection" in why


def test_lateral_and_depth_within_5_cm_each_but_not_together_fail(lab):
    """4 cm sideways and 4 cm back: 5.7 cm in 3-D, not centred, though each alone would be."""
    s, (success, _) = _score(lab, _shift(dx=0.04, dz=0.04))
    assert s.median_error_3d_m == pytest.approx(math.hypot(0.04, 0.04), abs=1e-6)
    assert s.centred_fraction == 0.0 and not success


@pytest.mark.parametrize("bad_s, ok", [(1.5, True), (3.0, False)])
def test_held_centred_90_percent_of_the_inspection(lab, bad_s, ok):
    """6 cm off for 1.5 s of the 20 s inspection: 92.5 % centred, a success; for 3 s: 85 %, not.
    The fraction is of 30 ms samples: within one sample (0.15 %)."""
    s, (success, why) = _score(lab, _shift(dx=0.06, during=(12.0, 12.0 + bad_s)))
    assert s.centred_fraction == pytest.approx(1.0 - bad_s / (T_END - T_START), abs=0.0016)
    assert s.max_error_3d_m == pytest.approx(0.06, abs=1e-6)
    assert s.median_error_3d_m == pytest.approx(0.0, abs=1e-6)
    assert s.centred_s == pytest.approx(T_END - T_START - bad_s, abs=0.06)
    assert success is ok, why


@pytest.mark.parametrize("landing, final, ok", [((0.06, -0.05), ControlState.LANDED, True),
                                                ((0.0, 0.12), ControlState.LANDED, False),
                                                ((0.0, 0.0), ControlState.HOVERING, False)])
def test_landing_error_and_landed(lab, landing, final, ok):
    """7.8 cm from the pad centre landed: success; 12 cm: fails; on the centre but not landed: fails."""
    s, (success, why) = _score(lab, _shift(), landing=landing, final_state=final)
    assert s.landing_error_m == pytest.approx(math.hypot(*landing), abs=1e-9)
    assert s.landed is (final == ControlState.LANDED)
    assert success is ok, why
    if not ok:
        assert ("12.0 cm from the pad centre" in why) if landing[1] else ("not landed" in why)


def test_a_failed_tree_fails_whatever_the_figures(lab):
    context = _context(lab)
    s = summarise(context, outcome="failed", reason="Land timed out", t_end=T_STOP, truth=_truth(lab, _shift()))
    success, why = verdict(s)
    assert s.centred_fraction == 1.0 and s.landing_error_m < 1e-9
    assert not success and why.startswith("tree failed: Land timed out")


def test_no_ground_truth_is_no_success(lab):
    s = summarise(_context(lab), outcome="completed", reason="done", t_end=T_STOP, truth=None)
    assert math.isnan(s.centred_fraction)
    assert verdict(s) == (False, "no ground truth")


def test_the_view_follows_a_moving_instrument(lab, tmp_path):
    """The instrument carried 0.5 m along the bench during the inspection: a camera that follows
    it is centred throughout; one left at the start pose is off by the distance moved."""
    inst = lab.instrument(INSTRUMENT)
    c = list(inst.center_m)
    path = [{"t_s": 0.0, "center_m": c, "facing_deg": inst.facing_deg},
            {"t_s": 15.0, "center_m": c, "facing_deg": inst.facing_deg},
            {"t_s": 25.0, "center_m": [c[0], c[1] - 0.5, c[2]], "facing_deg": inst.facing_deg}]
    moving = load_lab(lab_with_overrides(default_lab_path(), {"instruments[0].path": path}, tmp_path))
    assert moving.instruments[0].name == INSTRUMENT  # precondition: the override moved the oscilloscope
    context = _context(moving)
    follows = view_errors(context, _truth(moving, _shift()), T_START, T_END)
    assert np.max(follows[:, 3]) < 1e-6
    stays = view_errors(context, _truth(lab, _shift()), T_START, T_END)  # built on the fixed instrument
    at_end = stays[stays[:, 0] >= 25.0]
    assert np.allclose(at_end[:, 3], 0.5, atol=1e-6)
