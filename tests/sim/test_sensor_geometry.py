"""Sensor geometry: the ultrasound along the body's -z axis, the rolling shutter's fixed middle row."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from labdrone.drone.sim.config import NavdataConfig, VideoConfig
from labdrone.drone.sim.dynamics import PlantState
from labdrone.drone.sim.navdata import NavdataModel

_BENCH_TOP = 0.9  # a bench for x > 1 m


def _ground(x: float, y: float) -> float:
    return _BENCH_TOP if x > 1.0 else 0.0


def _state(x: float, z: float, *, pitch: float) -> PlantState:
    return PlantState(t=1.0, position=np.array([x, 0.0, z]), velocity=np.zeros(3), roll=0.0, pitch=pitch,
                      yaw=0.0, yaw_rate=0.0, accel=np.zeros(3))


def test_ultrasound_follows_the_tilted_body_axis_onto_a_bench_top():
    """Centre over the floor at x = 0.9 m, nose up 0.2 rad: body -z meets the bench top at
    x = 0.9 + 0.6 tan(0.2) = 1.02 m, range 0.6 / cos(0.2) = 0.612 m (the old model: floor under the
    centre / cos(tilt) = 1.531 m); tilted the other way the ray meets the floor at 1.5 / cos(0.2)."""
    cfg = replace(NavdataConfig(), altitude_noise_m=0.0)
    model = NavdataModel(cfg, np.random.default_rng(0), ground_contrast=lambda x, y: 20.0, ground_height=_ground,
                         surface_heights=(_BENCH_TOP,))
    # negative pitch = nose up: the thrust axis leans back (-x), body -z points forward (+x)
    towards = model.measure(_state(0.9, 1.5, pitch=-0.2), dt=0.005, landed=False)
    assert towards.altitude == pytest.approx(0.6 / math.cos(0.2), abs=1e-9)  # exact: no noise
    away = model.measure(_state(0.9, 1.5, pitch=0.2), dt=0.005, landed=False)
    assert away.altitude == pytest.approx(1.5 / math.cos(0.2), abs=1e-9)
    # over the bench, tilted so the ray lands beyond its near edge on the floor: 1.5 / cos
    over_edge = model.measure(_state(1.05, 1.5, pitch=0.2), dt=0.005, landed=False)
    assert over_edge.altitude == pytest.approx(1.5 / math.cos(0.2), abs=1e-9)


def test_rolling_shutter_leaves_the_middle_row_in_place(lab):
    """The shear is centred on the middle row v = H/2 (read at t_capture), not on cy: a point there is
    not moved, and the top row is displaced by -f w_y * rolling_shutter_s / 2."""
    from labdrone.drone.sim.camera import CameraPipeline

    cam = lab.front_camera
    assert cam.cy != cam.height / 2.0  # the case the old code got wrong (cy = 135.9, H/2 = 180)
    pipe = CameraPipeline(cam, VideoConfig(), renderer=None, rng=np.random.default_rng(0))  # type: ignore[arg-type]
    omega = np.array([0.0, 0.8, 0.0])  # rad/s about camera y: a yaw of the drone
    A = pipe.rolling_shutter_affine(omega)
    mid = A @ np.array([100.0, cam.height / 2.0, 1.0])
    np.testing.assert_allclose(mid, [100.0, cam.height / 2.0], atol=1e-12)
    top = A @ np.array([100.0, 0.0, 1.0])
    tr = VideoConfig().rolling_shutter_s
    assert top[0] - 100.0 == pytest.approx(cam.fx * 0.8 * tr / 2.0, rel=1e-12)
