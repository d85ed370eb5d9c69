"""Loopback: a pymavlink ground station finds the vehicle and receives every stream at its rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.geometry import euler_to_matrix
from labdrone.telemetry import DEFAULT_RATES_HZ, DEFAULT_STAGES, LandedState, Stage
from labdrone.telemetry.streams import MSG

pytestmark = pytest.mark.network


def test_vehicle_is_found_with_identity_and_stage(harness):
    """HEARTBEAT from 1:1, quadrotor, generic autopilot, custom_mode = stage, armed flag when flying."""
    h = harness()
    h.tick()
    hb = h.of_type("HEARTBEAT")
    assert len(hb) == 1
    assert (hb[0].get_srcSystem(), hb[0].get_srcComponent()) == (1, 1)
    assert (hb[0].type, hb[0].autopilot) == (2, 0)
    assert hb[0].base_mode == 1 and hb[0].custom_mode == 0 and hb[0].system_status == 3
    h.fly(Stage(3, "INSPECT"))
    h.tick(31)
    hb = h.of_type("HEARTBEAT")[-1]
    assert hb.custom_mode == 3
    assert hb.base_mode == 1 | 128  # custom mode enabled + safety armed
    assert hb.system_status == 4  # ACTIVE


def test_every_stream_arrives_at_its_rate_within_20_percent(harness):
    """20 simulated seconds at 30 Hz ticks: each stream's sends per second is its default rate ±20%."""
    h = harness()
    h.extra = {"named_values": {"map_scale": 1.02, "trk_score": 0.9}}
    duration = 20.0
    h.tick(int(round(duration * 30)))
    for name, rate in DEFAULT_RATES_HZ.items():
        # One send = the messages of one tick (NAMED_VALUE_FLOAT: loc_src + the two named values;
        # CURRENT_MODE: the first stage announcement goes with the first scheduled one).
        sends = sorted({t for t, m in h.received if m.get_type() == name})
        # Rate over the first-to-last interval: a count over the window would depend on where
        # the window cuts (a stream may go out up to 0.1 s early, with a batch: StreamSchedule).
        measured = (len(sends) - 1) / (sends[-1] - sends[0])
        assert measured == pytest.approx(rate, rel=0.2), f"{name}: {len(sends)} sends, {measured:.3f} Hz, expected {rate} Hz"
        assert len(sends) >= rate * duration - 1  # and none missing at the start
    assert len(h.of_type("NAMED_VALUE_FLOAT")) == 3 * len({t for t, m in h.received if m.get_type() == "NAMED_VALUE_FLOAT"})
    # The stamps are the executive clock's: ATTITUDE every 100 ms (the 30 Hz tick quantises to 33 ms).
    stamps = np.array([m.time_boot_ms for m in h.of_type("ATTITUDE")])
    assert np.all(np.abs(np.diff(stamps) - 100) <= 34) and np.mean(np.diff(stamps)) == pytest.approx(100, abs=1)


def test_set_message_interval_changes_and_stops_a_stream(harness):
    """SET_MESSAGE_INTERVAL 50 ms -> ATTITUDE at 20 Hz; -1 -> off; 0 -> default again; 1 ms -> DENIED."""
    h = harness()
    h.tick()
    att = MSG["ATTITUDE"]
    acks = h.command(511, att, 50_000)
    assert [a.result for a in acks] == [0]
    start = len(h.of_type("ATTITUDE"))
    h.tick(300)  # 10 s
    assert len(h.of_type("ATTITUDE")) - start == pytest.approx(200, rel=0.2)
    assert [a.result for a in h.command(511, att, -1)] == [0]
    start = len(h.of_type("ATTITUDE"))
    h.tick(60)
    assert len(h.of_type("ATTITUDE")) == start
    assert [a.result for a in h.command(510, att)] == [0]
    assert h.of_type("MESSAGE_INTERVAL")[-1].interval_us == -1  # stopped
    assert [a.result for a in h.command(511, att, 0)] == [0]
    h.command(510, att)
    assert (h.of_type("MESSAGE_INTERVAL")[-1].message_id, h.of_type("MESSAGE_INTERVAL")[-1].interval_us) == (att, 100_000)
    assert h.bridge.stream_rate("ATTITUDE") == DEFAULT_RATES_HZ["ATTITUDE"]
    assert [a.result for a in h.command(511, att, 1000)] == [2]  # 1 kHz > the 30 Hz tick
    assert [a.result for a in h.command(511, 24, 100_000)] == [2]  # GPS_RAW_INT: not a stream of ours


def test_pose_streams_carry_the_frd_export_of_the_estimate(harness):
    """LOCAL_POSITION_NED/ATTITUDE/ODOMETRY: y, z, pitch, yaw negated; ODOMETRY frames FRD, VIO."""
    h = harness()
    h.x = np.array([1.0, 2.0, 1.5, 0.3, -0.2, 0.1, 0.05, 0.1, 0.7, 0.2])
    h.fly(Stage(2, "DETECT"))
    h.tick(10)
    lp = h.of_type("LOCAL_POSITION_NED")[-1]
    assert (lp.x, lp.y, lp.z) == pytest.approx((1.0, -2.0, -1.5), abs=1e-6)  # float32 on the wire
    assert (lp.vx, lp.vy, lp.vz) == pytest.approx((0.3, 0.2, -0.1), abs=1e-6)
    att = h.of_type("ATTITUDE")[-1]
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.05, -0.1, -0.7), abs=1e-6)
    odo = h.of_type("ODOMETRY")[-1]
    assert (odo.frame_id, odo.child_frame_id, odo.estimator_type) == (20, 12, 3)
    assert odo.pose_covariance[0] == pytest.approx(0.01, rel=1e-6)
    assert odo.pose_covariance[20] == pytest.approx(4e-4, rel=1e-6)  # yaw variance on the diagonal
    assert odo.quality == round(100 * (1 - math.sqrt(0.01 + 0.01)))  # 1-sigma horizontal, 100 at 0 m
    body_to_world = euler_to_matrix(0.05, 0.1, 0.7)
    v_body_frd = np.diag([1.0, -1.0, -1.0]) @ body_to_world.T @ np.array([0.3, -0.2, 0.1])
    assert (odo.vx, odo.vy, odo.vz) == pytest.approx(tuple(v_body_frd), abs=1e-6)
    gp = h.of_type("GLOBAL_POSITION_INT")[-1]
    assert gp.relative_alt == 1500
    hud = h.of_type("VFR_HUD")[-1]
    assert hud.groundspeed == pytest.approx(math.hypot(0.3, 0.2), abs=1e-6)
    assert h.of_type("EXTENDED_SYS_STATE")[-1].landed_state == int(LandedState.IN_AIR)


def test_stage_changes_failsafes_and_warnings_are_announced(harness):
    """STATUSTEXT on each stage change (INFO), failsafe (CRITICAL) and low battery (WARNING)."""
    h = harness()
    h.tick()
    h.fly(Stage(1, "INITIALISE"))
    h.tick()
    h.stage = Stage(4, "GO_HOME")
    h.extra = {"failsafe": "low battery", "battery": 0.12, "battery_low": True}
    h.tick()
    by_text = {m.text: m.severity for m in h.of_type("STATUSTEXT")}
    assert by_text["Stage IDLE (0)"] == 6
    assert by_text["Stage INITIALISE (1)"] == 6
    assert by_text["Stage GO_HOME (4)"] == 6
    assert by_text["Failsafe: low battery"] == 2
    assert by_text["Battery low (12%)"] == 4
    h.tick(31)  # BATTERY_STATUS is a 1 Hz stream
    assert h.of_type("BATTERY_STATUS")[-1].charge_state == 2  # LOW
    assert h.of_type("HEARTBEAT")[-1].system_status == 5  # CRITICAL while a failsafe is active
    modes = [m.custom_mode for m in h.of_type("CURRENT_MODE")]
    distinct = [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] != m]
    assert distinct == [0, 1, 4]  # sent on each change, not only at the 0.5 Hz stream rate
    assert len(modes) >= 4


def test_available_modes_and_autopilot_version_on_request(harness):
    """REQUEST_MESSAGE 435 lists every stage by name; 148 gives MAVLink 2 + C-cast params capability."""
    h = harness()
    h.tick()
    assert [a.result for a in h.command(512, 435, 0)] == [0]
    modes = h.of_type("AVAILABLE_MODES")
    assert {m.custom_mode: m.mode_name for m in modes} == dict(DEFAULT_STAGES)
    assert {m.mode_name: m.standard_mode for m in modes if m.standard_mode} == {"GO_HOME": 5, "LAND": 7}
    assert {m.mode_name for m in modes if m.properties & 2} == {"FAILSAFE", "EMERGENCY"}  # not selectable
    assert all(m.number_modes == len(DEFAULT_STAGES) for m in modes)
    assert [a.result for a in h.command(512, 148)] == [0]
    ver = h.of_type("AUTOPILOT_VERSION")[-1]
    assert ver.capabilities & 8192 and ver.capabilities & 131072
    assert [a.result for a in h.command(512, 24)] == [3]  # GPS_RAW_INT: UNSUPPORTED


def test_a_diverged_estimate_pauses_pose_streams_but_not_telemetry(harness):
    """NaN in the state: an ERROR STATUSTEXT, no ATTITUDE/ODOMETRY, HEARTBEAT and SYS_STATUS continue."""
    h = harness()
    h.fly(Stage(3, "INSPECT"))
    h.tick(3)
    h.x = np.full(10, np.nan)
    start = len(h.received)
    h.tick(60)
    kinds = [m.get_type() for _, m in h.received[start:]]
    assert "ATTITUDE" not in kinds and "ODOMETRY" not in kinds and "GLOBAL_POSITION_INT" not in kinds
    assert kinds.count("HEARTBEAT") == 2 and kinds.count("SYS_STATUS") == 2
    assert h.of_type("SYS_STATUS")[-1].onboard_control_sensors_health & 2097152 == 0  # AHRS unhealthy
    assert h.texts().count("Estimate not finite: pose streams paused") == 1
    assert [a.result for a in h.command(512, 33)] == [1]  # GLOBAL_POSITION_INT: not now (no pose)
    h.x = np.zeros(10)
    h.tick(4)
    assert "Estimate finite again" in h.texts() and h.of_type("ATTITUDE")


def test_request_message_retries_are_served_again(harness):
    """A REQUEST_MESSAGE resent with confirmation 1 (the answer was lost) gets the message again."""
    h = harness()
    h.tick()
    h.command(512, 148)
    h.command(512, 148, confirmation=1)
    assert len(h.of_type("AUTOPILOT_VERSION")) == 2


def test_sys_status_health_bits_follow_the_snapshot(harness):
    """navdata lost clears the IMU/flow/ultrasound health bits; a lost tracker in use clears its bit."""
    from labdrone.telemetry import Health

    h = harness()
    h.fly(Stage(3, "INSPECT"))
    h.extra = {"health": Health(navdata=False, vision=True, tracker=False, tracker_enabled=True)}
    h.tick()
    st = h.of_type("SYS_STATUS")[-1]
    gyro, flow, sonar, vision, xy = 1, 64, 256, 128, 16384
    assert st.onboard_control_sensors_present & (gyro | flow | sonar | vision | xy) == gyro | flow | sonar | vision | xy
    assert st.onboard_control_sensors_health & (gyro | flow | sonar) == 0
    assert st.onboard_control_sensors_health & vision == vision
    assert st.onboard_control_sensors_enabled & xy == xy and st.onboard_control_sensors_health & xy == 0
    assert "navdata lost" not in h.texts()  # first snapshot: nothing to compare with
    h.extra = {}
    h.tick(31)
    assert "navdata back" in h.texts()


def test_home_position_goes_out_when_the_pad_moves(harness):
    """A new home in the snapshot is sent at once, in local FRD and geodetic coordinates."""
    h = harness()
    h.tick()
    h.extra = {"home_world": (2.0, 1.0, 0.0)}
    start = len(h.received)
    h.tick()
    homes = [m for _, m in h.received[start:] if m.get_type() == "HOME_POSITION"]
    assert len(homes) == 1 and (homes[0].x, homes[0].y, homes[0].z) == pytest.approx((2.0, -1.0, 0.0))


def test_attitude_rates_track_a_constant_roll_rate(harness):
    """Roll growing at 0.3 rad/s (level otherwise): ATTITUDE rollspeed 0.3 once a 0.1 s history exists."""
    h = harness()
    h.fly(Stage(3, "INSPECT"))
    for _ in range(30):
        h.x = h.x.copy()
        h.x[6] = 0.3 * (h.clock.now() + 1 / 30 - 1000.0)  # roll at the next tick's time
        h.tick()
    att = h.of_type("ATTITUDE")
    assert math.isnan(att[0].rollspeed)  # first sample: no history to difference
    for m in att[2:]:
        assert m.rollspeed == pytest.approx(0.3, abs=1e-4)  # float32 angles over 0.1 s
        assert m.yawspeed == pytest.approx(0.0, abs=1e-6)
