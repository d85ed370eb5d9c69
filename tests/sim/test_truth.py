"""GroundTruth: compact storage with the same query API (at, as_arrays, frames[...], navdata_sent, events)."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from labdrone.drone.sim.dynamics import PlantState
from labdrone.drone.sim.truth import GroundTruth
from labdrone.drone.types import CameraId, Command, ControlState, NavdataSample, StateBit, VisualPose


def _fill(truth: GroundTruth, seconds: float) -> None:
    """What a flight of ``seconds`` records: 200 Hz states and navdata, 30 fps frames."""
    n = int(seconds * 200)
    for k in range(n):
        t = k * 0.005
        s = PlantState(t=t, position=np.array([0.1 * t, 0.0, 1.0]), velocity=np.array([0.1, 0.0, 0.0]), roll=0.0,
                       pitch=0.01, yaw=math.remainder(0.3 * t, 2 * math.pi), yaw_rate=0.3, accel=np.zeros(3))
        truth.record_state(s, ControlState.FLYING, 1.0 - t / 900.0)
        sample = NavdataSample(t_capture=t, t_received=t + 0.03, seq=k + 1, state=StateBit(0),
                               control_state=ControlState.FLYING, battery=0.9, roll=0.0, pitch=0.0, yaw=0.0,
                               altitude=1.0, vx=0.1, vy=0.0, vz=0.0, ax=0.0, ay=0.0, az=9.81)
        truth.record_navdata(sample, delivered=k % 100 != 0)
        if k % 7 == 0:  # ~30 fps
            pose = np.eye(4)
            pose[0, 3] = 0.1 * t
            truth.record_frame(t, None if k % 49 == 0 else t + 0.1, CameraId.FRONT if k % 2 else CameraId.BOTTOM,
                               k // 7 + 1, pose)


def test_ninety_seconds_of_truth_take_under_three_and_a_half_megabytes():
    """90 s (18000 states and navdata packets, ~2600 frames) used ~9.5 MB as objects; as numpy
    columns it is ~2.3 MB of data, under 3.5 MB allocated with the spare capacity (<= 25 %)."""
    truth = GroundTruth()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        _fill(truth, 90.0)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert len(truth) == 18000
    assert grown < 3.5e6, f"{grown / 1e6:.2f} MB"
    assert truth.nbytes < 3.5e6


def test_compact_truth_answers_the_same_queries():
    """at(t) interpolates (yaw the short way), frames[...] and navdata_sent give records, as_arrays
    has every column, and the views are read-only."""
    truth = GroundTruth()
    _fill(truth, 2.0)
    s = truth.at(1.0025)  # halfway between two records
    np.testing.assert_allclose(s.position, [0.10025, 0.0, 1.0], atol=1e-12)
    assert s.yaw == pytest.approx(0.3 * 1.0025, abs=1e-12) and s.control_state == ControlState.FLYING
    frames = truth.frames
    assert len(frames) == len(range(0, 400, 7))
    assert frames[0].t_received is None and frames[0].camera == CameraId.BOTTOM  # k = 0: dropped
    assert frames[-1].seq == len(frames) and frames[-1].camera_to_world[0, 3] == pytest.approx(0.1 * 399 * 0.005)  # k = 399 = 7 * 57, the last frame
    assert [f.seq for f in frames[1:3]] == [2, 3]
    with pytest.raises(IndexError):
        frames[len(frames)]
    sent = truth.navdata_sent
    assert len(sent) == 400 and sum(1 for _, ok in sent if not ok) == 4
    rec, ok = sent[1]
    assert ok and (rec.t_capture, rec.seq) == (0.005, 2) and rec.t_received == pytest.approx(0.035, abs=1e-15)
    arrays = truth.as_arrays()
    assert arrays["state"].shape == (400, 10) and arrays["navdata_seq"].shape == (400,)
    assert np.isnan(arrays["frame_t_received"][0]) and arrays["frame_camera"][0] == "bottom"
    assert not arrays["navdata_delivered"][0] and arrays["frame_camera_to_world"].shape == (len(frames), 4, 4)
    with pytest.raises(ValueError):
        truth.states[0, 0] = 5.0  # a view into the record, not a copy to scribble on


def test_poses_and_commands_round_trip_through_the_columns():
    """A VisualPose and a Command recorded come back equal (arrays compared, source name kept)."""
    truth = GroundTruth()
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    pose = VisualPose(t_capture=1.25, position_map=np.array([0.1, -0.2, 0.3]), camera_to_map=rot, tracking=True,
                      quality=0.8, source="sim_slam_sensor", map_id=2)
    truth.record_visual_pose(pose, 1.4)
    truth.record_command(1.3, Command(roll=0.1, pitch=-0.2, gaz=0.3, yaw=-0.4))
    truth.record_command(1.33, Command.hover_command())
    back, arrival = truth.visual_poses_sent[0]
    assert arrival == 1.4 and (back.t_capture, back.tracking, back.quality, back.source, back.map_id) == (
        1.25, True, 0.8, "sim_slam_sensor", 2)
    np.testing.assert_array_equal(back.position_map, pose.position_map)
    np.testing.assert_array_equal(back.camera_to_map, rot)
    (t0, c0), (t1, c1) = truth.commands_applied
    assert (t0, c0.roll, c0.pitch, c0.gaz, c0.yaw, c0.hover) == (1.3, 0.1, -0.2, 0.3, -0.4, False)
    assert t1 == 1.33 and c1.hover
