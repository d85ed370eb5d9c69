"""SimDrone's clocks: step_to's boundary checks, and samples on their own clocks (navdata 200 / n Hz,
camera frames at exactly k / rate_hz with the pose of that instant)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labdrone.config_reader import LabConfigError, TableReader
from labdrone.drone.sim import STEP_S
from labdrone.drone.sim.config import check_navdata_rate, parse_sim_config
from labdrone.drone.sim.drone import MAX_STEP_TO_S
from labdrone.drone.types import CameraId, Command
from labdrone.geometry import concat, euler_to_matrix


@pytest.mark.parametrize("bad", [math.inf, math.nan, -math.inf])
def test_step_to_refuses_non_finite_times_naming_the_value(make_drone, bad):
    """step_to(inf) used to loop forever and step_to(nan) did nothing silently: both raise, naming t."""
    drone = make_drone()
    with pytest.raises(ValueError, match=rf"finite time \(s\); got {bad!r}"):
        drone.step_to(bad)
    assert drone.t == 0.0


def test_step_to_refuses_a_runaway_span_and_non_numbers(make_drone):
    """One call may advance at most MAX_STEP_TO_S; a string is a TypeError; going back is refused."""
    drone = make_drone()
    with pytest.raises(ValueError, match="at most 600 s per call"):
        drone.step_to(MAX_STEP_TO_S + 1.0)
    with pytest.raises(TypeError, match="number of seconds"):
        drone.step_to("1.0")  # type: ignore[arg-type]
    drone.step_to(0.5)
    assert drone.t == pytest.approx(0.5, abs=1e-12)
    with pytest.raises(ValueError, match="must not decrease"):
        drone.step_to(0.2)


def test_navdata_at_100_hz_is_every_other_step(make_drone):
    """A 100 Hz navdata stream is sent every 10 ms exactly (capture times counted, not summed)."""
    drone = make_drone(navdata={"rate_hz": 100.0, "loss": 0.0})
    for k in range(1, 61):
        drone.step_to(k / 30.0)
    t_cap = np.array([s.t_capture for s, _ in drone.truth.navdata_sent])
    assert len(t_cap) == 200  # 2 s at 100 Hz
    np.testing.assert_allclose(np.diff(t_cap), 0.01, atol=1e-9)  # 1e-9: float rounding of k * 5 ms


@pytest.mark.parametrize("rate", [400.0, 60.0, 1000.0])
def test_navdata_rates_the_firmware_cannot_send_are_refused_naming_the_key(rate, make_drone):
    """400 Hz used to give 200 Hz silently: a rate that is not 200 Hz / n is refused, in the lab file
    (naming sim.navdata.rate_hz) and in a SimConfig built in code."""
    with pytest.raises(LabConfigError, match=r"lab\.toml: sim\.navdata\.rate_hz: expected (200 Hz / n|a number in \[5.0, 200.0\])"):
        parse_sim_config(TableReader({"navdata": {"rate_hz": rate}}, file=Path("lab.toml"), path="sim"))
    with pytest.raises(ValueError, match="sim.navdata.rate_hz"):
        make_drone(navdata={"rate_hz": rate})
    assert check_navdata_rate(200.0 / 3) == pytest.approx(66.6667, rel=1e-5)


def test_bottom_camera_at_60_fps_is_spaced_by_its_own_clock_with_the_pose_of_that_instant(make_drone, lab):
    """60 fps came out as 15/20 ms intervals on the 5 ms grid: now every 1/60 s exactly, and each frame's
    true camera pose is the body's pose at its capture time (between two physics steps)."""
    assert lab.bottom_camera.rate_hz == 60.0
    drone = make_drone(video={"drop_probability": 0.0})
    drone.select_camera(CameraId.BOTTOM)
    drone.takeoff()
    t = 0.0
    while t < 4.0:
        t += 1.0 / 30.0
        drone.send(Command(roll=0.1, pitch=0.2, yaw=0.5) if t > 2.5 else Command.hover_command())
        drone.step_to(t)
    rec = [r for r in drone.truth.frames if r.camera == CameraId.BOTTOM]
    t_cap = np.array([r.t_capture for r in rec])
    assert len(rec) > 200
    np.testing.assert_allclose(np.diff(t_cap), 1.0 / 60.0, atol=1e-9)
    assert np.any(np.abs(t_cap / STEP_S - np.round(t_cap / STEP_S)) > 0.1)  # off the physics grid
    cam_to_body = lab.bottom_camera.camera_to_body
    for r in rec[::17]:
        s = drone.truth.at(r.t_capture)  # truth interpolates its 5 ms records linearly, as the camera does
        body = np.eye(4)
        body[:3, :3] = euler_to_matrix(s.roll, s.pitch, s.yaw)
        body[:3, 3] = s.position
        # 1e-9: both sides are the same linear interpolation; only float rounding differs
        np.testing.assert_allclose(r.camera_to_world, concat(cam_to_body, body), atol=1e-9)
