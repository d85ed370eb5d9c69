"""PredictionParams.for_firmware: command gains from the configured firmware limits, lags kept."""

import dataclasses
import math

import numpy as np
import pytest

from labdrone.drone.sim.config import BatteryConfig, CommandLinkConfig, DynamicsConfig
from labdrone.drone.sim.firmware import Firmware
from labdrone.drone.types import Command, ControlState
from labdrone.estimation.model import PITCH, ROLL, VZ, YAW_RATE, predict_state
from labdrone.drone.types import FirmwareLimits
from labdrone.estimation.params import PredictionParams

LAB = FirmwareLimits()  # the lab's control:* keys: 0.21 rad, 0.7 m/s, 1.75 rad/s


def _steady_state(params, u, seconds=8.0, dt=0.005):
    """The model state after holding command ``u`` for ``seconds`` from rest (10,)."""
    x = np.zeros(10)
    for _ in range(int(round(seconds / dt))):
        x = predict_state(x, u, dt, params)
    return x


def _firmware_setpoints(limits, command):
    """The simulated firmware's inner-loop set-points for a progressive command."""
    fw = Firmware(DynamicsConfig(), limits, BatteryConfig(), CommandLinkConfig())
    fw.control_state = ControlState.FLYING
    fw.on_pcmd(command, 0.0)
    return fw.setpoints(0.0, clearance=1.0, velocity_estimate=np.zeros(2))


def test_gains_follow_the_lab_limits_and_lags_are_kept():
    """c4, c6, c8 become the limits per unit command (12.03 deg, 100.27 deg/s, 0.7 m/s); the lags,
    c2, the descend gain and the command age are tum's."""
    base = PredictionParams()
    p = PredictionParams.for_firmware(LAB)
    assert p.c4 == pytest.approx(math.degrees(0.21), rel=1e-12)
    assert p.c6 == pytest.approx(math.degrees(1.75), rel=1e-12)
    assert p.c8 == 0.7
    assert p.tilt_command_clip == 1.0
    for name in ("c1", "c2", "c3", "c5", "c7", "descend_gain", "max_command_age_s"):
        assert getattr(p, name) == getattr(base, name), name
    assert p.tilt_per_command == pytest.approx(0.21, rel=1e-12)
    assert p.yaw_rate_per_command == pytest.approx(1.75, rel=1e-12)


def test_base_lags_are_kept_from_a_custom_model():
    """A refitted base keeps its own lags; only the command gains and the clip change."""
    base = PredictionParams(c1=0.4, c3=5.0, c5=20.0, c7=1.1, c2=15.0, descend_gain=1.7)
    p = PredictionParams.for_firmware(FirmwareLimits(0.35, 1.2, 3.0), base)
    assert dataclasses.replace(p, c4=base.c4, c6=base.c6, c8=base.c8,
                               tilt_command_clip=base.tilt_command_clip) == base
    assert (p.c4, p.c6, p.c8) == pytest.approx((math.degrees(0.35), math.degrees(3.0), 1.2))


@pytest.mark.parametrize("u", [(0.3, 0.0, 0.0, 0.0), (0.0, -0.8, 0.0, 0.0), (0.0, 0.0, 0.4, 0.0),
                               (0.0, 0.0, 0.0, -0.6), (0.0, 1.0, 0.0, 0.0)],
                         ids=["roll", "pitch_large", "climb", "yaw", "pitch_full"])
def test_model_steady_state_is_the_firmware_setpoint(u):
    """Holding a command, the scaled model settles on the simulated firmware's set-point for it
    (tilt, climb rate, yaw rate; 8 s is > 10 time constants of the slowest lag, 1/c7 = 1.25 s,
    so the lag residue is < 1e-3 relative)."""
    sp = _firmware_setpoints(LAB, Command(roll=u[0], pitch=u[1], gaz=u[2], yaw=u[3]))
    x = _steady_state(PredictionParams.for_firmware(LAB), u)
    np.testing.assert_allclose([x[ROLL], x[PITCH], x[VZ], x[YAW_RATE]],
                               [sp.roll, sp.pitch, sp.vz, sp.yaw_rate], rtol=2e-3, atol=1e-6)


def test_tum_constants_disagree_with_the_lab_firmware():
    """The reason for the scaling: with tum's constants a 0.3 roll command settles at twice the
    firmware's tilt, a 0.6 yaw command 10% slow and a 0.5 climb command 14% slow."""
    u = (0.3, 0.0, 0.5, 0.6)
    sp = _firmware_setpoints(LAB, Command(roll=u[0], gaz=u[2], yaw=u[3]))
    x = _steady_state(PredictionParams(), u)
    assert x[ROLL] / sp.roll == pytest.approx(24.0 / math.degrees(0.21), rel=2e-3)  # 1.995
    assert x[YAW_RATE] / sp.yaw_rate == pytest.approx(90.0 / math.degrees(1.75), rel=2e-3)  # 0.898
    assert x[VZ] / sp.vz == pytest.approx(0.6 / 0.7, rel=2e-3)  # 0.857


@pytest.mark.parametrize("field,value", [("euler_angle_max", 0.0), ("control_vz_max", -0.7),
                                         ("control_yaw", math.nan), ("euler_angle_max", 12.0)])
def test_bad_limits_are_rejected_naming_the_field(field, value):
    """A non-positive, non-finite or degrees-for-radians limit raises ValueError naming it."""
    with pytest.raises(ValueError, match=field):
        PredictionParams.for_firmware(dataclasses.replace(LAB, **{field: value}))
    with pytest.raises(TypeError, match="FirmwareLimits"):
        PredictionParams.for_firmware({"euler_angle_max": 0.21})
