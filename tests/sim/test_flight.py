"""The scripted flight of issue 3: take off, hover, 1 m forward, yaw 90 deg, land — physically plausible."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labdrone.drone.interface import SteppedDrone
from labdrone.drone.sim.dynamics import GRAVITY
from labdrone.drone.types import CameraId, Command, ControlState, StateBit
from labdrone.geometry import angle_diff


def _forward_controller(drone, x_goal):
    """Test-only P-D on the *truth* in the heading frame: the plant, not an estimator, is under test."""

    def command(t):
        s = drone.truth.at(drone.t)
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        ex = c * (x_goal[0] - s.position[0]) + sn * (x_goal[1] - s.position[1])
        vx = c * s.velocity[0] + sn * s.velocity[1]
        return Command(pitch=float(np.clip(0.6 * ex - 0.9 * vx, -0.5, 0.5)))

    return command


def test_sim_drone_is_a_stepped_drone(make_drone):
    """SimDrone satisfies the SteppedDrone protocol the executive is written against."""
    assert isinstance(make_drone(), SteppedDrone)


def test_scripted_flight_is_physically_plausible(make_drone, flight):
    """Take off, hover, 1 m forward, yaw 90 deg, land: states, altitudes, tilt, speeds and yaw as physics allows."""
    drone = make_drone(seed=5)
    f = flight(drone)
    lim = drone.lab.firmware
    f.run(0.5)
    assert drone.truth.at(0.5).control_state == ControlState.LANDED
    f.takeoff(5.0)
    s = drone.truth.at(5.0)
    assert s.control_state == ControlState.HOVERING
    assert 0.75 <= s.position[2] <= 1.1  # the firmware's ~0.85 m take-off, small overshoot
    start = s.position.copy()

    f.run(8.0, Command.hover_command())  # hover: the flow-bias drift stays small
    drift = np.linalg.norm(drone.truth.at(8.0).position[:2] - start[:2])
    assert drift < 0.25, drift

    goal = drone.truth.at(8.0).position[:2] + np.array([1.0, 0.0])
    f.run(16.0, _forward_controller(drone, goal))
    s = drone.truth.at(16.0)
    assert np.linalg.norm(s.position[:2] - goal) < 0.12
    assert s.control_state == ControlState.FLYING

    f.run(17.0, Command.hover_command())
    yaw0 = drone.truth.at(17.0).yaw
    u_yaw = 0.5
    pulse = (math.pi / 2) / (u_yaw * lim.control_yaw)
    f.run(17.0 + pulse, Command(yaw=u_yaw))
    f.run(20.0, Command.hover_command())
    # a first-order rate loop turns by exactly rate x duration once it has settled
    assert math.degrees(angle_diff(drone.truth.at(20.0).yaw, yaw0)) == pytest.approx(90.0, abs=1.5)

    drone.land()
    f.run(25.0, Command.hover_command())
    s = drone.truth.at(25.0)
    assert s.control_state == ControlState.LANDED and s.position[2] == pytest.approx(0.0, abs=1e-9)
    assert not f.navdata[-1].flying and not f.navdata[-1].emergency

    x = drone.truth.states
    tilt = np.hypot(x[:, 6], x[:, 7])
    assert tilt.max() <= lim.euler_angle_max + 1e-9  # the firmware saturates the combined tilt
    v_h = np.hypot(x[:, 3], x[:, 4])
    assert v_h.max() < 1.5  # a gentle 1 m move
    airborne = (drone.truth.t > 5.0) & (drone.truth.t < 20.0)  # ground contact stops the body at once
    a_h = np.hypot(*np.gradient(x[:, 3:5], drone.truth.t, axis=0).T)
    assert a_h[airborne].max() < GRAVITY * math.tan(lim.euler_angle_max) * 1.3  # thrust tilt bounds it
    assert x[airborne, 2].min() > 0.6 and x[:, 5].max() < lim.control_vz_max + 0.05
    assert not drone.truth.events_of("collision")
    kinds = [e.detail.split(" ")[0] for e in drone.truth.events_of("state")]
    assert kinds[:2] == ["TAKING_OFF", "HOVERING"] and kinds[-2:] == ["LANDING", "LANDED"]


def test_pitch_command_accelerates_forward_and_roll_to_the_right(make_drone, flight):
    """Positive pitch (nose down) moves the drone along +x, positive roll along -y (frames.py conventions)."""
    drone = make_drone(seed=2, wind={"gust_std_m_s": 0.0})
    f = flight(drone)
    f.takeoff(4.0)
    p0 = drone.truth.at(4.0).position.copy()
    f.run(5.5, Command(pitch=0.4))
    p1 = drone.truth.at(5.5).position.copy()
    f.run(7.5, Command.hover_command())
    f.run(9.0, Command(roll=0.4))
    p2 = drone.truth.at(9.0).position.copy()
    # 0.4 x 0.21 rad gives ~0.8 m/s^2; after the 0.1 s delay and the tilt lag ~0.4 m in 1.5 s
    assert p1[0] - p0[0] > 0.25 and abs(p1[1] - p0[1]) < 0.1
    assert p2[1] - drone.truth.at(7.5).position[1] < -0.25


def test_steady_tilt_speed_follows_thrust_and_drag(make_drone, flight):
    """Held tilt gives the terminal speed where g tan(tilt) * thrust factor balances linear + quadratic drag."""
    # high drag so the speed settles (tau ~ 1 / (k1 + 2 k2 v) ~ 0.6 s) well before the bench
    drone = make_drone(seed=3, wind={"gust_std_m_s": 0.0},
                       dynamics={"tilt_thrust_compensation": 1.0, "drag_linear_per_s": 1.5, "drag_quadratic_per_m": 0.3})
    f = flight(drone)
    f.takeoff(4.0)
    f.run(9.0, Command(pitch=0.25))
    s = drone.truth.at(9.0)
    cfg = drone.lab.sim.dynamics
    tilt = 0.25 * drone.lab.firmware.euler_angle_max
    a = GRAVITY * math.tan(tilt)  # full compensation: vertical thrust = g, horizontal = g tan(tilt)
    # k1 v + k2 v^2 = a
    v_term = (-cfg.drag_linear_per_s + math.sqrt(cfg.drag_linear_per_s ** 2 + 4 * cfg.drag_quadratic_per_m * a)) / (
        2 * cfg.drag_quadratic_per_m)
    # settled after 5 s = 8 time constants; what remains is the flow-belief-free open loop: exact law
    assert s.velocity[0] == pytest.approx(v_term, rel=0.01)


def test_tilt_without_compensation_sinks(make_drone, flight):
    """With no tilt compensation, a tilted drone loses height (the unmodelled tilt thrust loss)."""
    sink = {}
    for comp in (1.0, 0.0):
        drone = make_drone(seed=3, wind={"gust_std_m_s": 0.0}, dynamics={"tilt_thrust_compensation": comp})
        f = flight(drone)
        f.takeoff(4.0)
        z0 = drone.truth.at(4.0).position[2]
        f.run(6.0, Command(pitch=1.0))
        sink[comp] = z0 - drone.truth.at(6.0).position[2]
    assert abs(sink[1.0]) < 0.01 and sink[0.0] > 0.01


def test_wall_collision_is_an_emergency(make_drone, flight):
    """Flying into the front wall cuts the motors: collision event, EMERGENCY bit, the drone ends on the floor."""
    drone = make_drone(seed=4)
    f = flight(drone)
    f.takeoff(4.0)
    # turn to face -x (home is 1.5 m from the back wall) and fly into it
    f.run(4.5, Command(pitch=-1.0))
    f.run(9.0, Command(pitch=-1.0))
    assert drone.truth.events_of("collision")[0].detail == "wall_back"
    s = drone.truth.at(9.0)
    assert s.control_state == ControlState.LANDED and s.position[2] == pytest.approx(0.0, abs=1e-9)
    assert f.navdata[-1].emergency and not f.navdata[-1].flying
    drone.takeoff()
    f.run(10.0)
    assert drone.truth.at(10.0).control_state == ControlState.LANDED  # refused until the emergency is reset
    drone.reset_emergency()
    f.run(10.5)
    drone.takeoff()
    f.run(12.0)
    assert drone.truth.at(12.0).control_state in (ControlState.TAKING_OFF, ControlState.HOVERING)


def test_user_emergency_drops_the_drone(make_drone, flight):
    """emergency() in flight: motors cut after the command delay, free fall to the floor."""
    drone = make_drone(seed=6)
    f = flight(drone)
    f.takeoff(4.0)
    drone.emergency()
    f.run(5.0)
    s = drone.truth.at(5.0)
    assert s.position[2] == pytest.approx(0.0, abs=1e-9)
    assert f.navdata[-1].state & StateBit.USER_EMERGENCY
    fall = [e.t for e in drone.truth.events_of("state") if "LANDED" in e.detail][-1]
    # from ~0.9 m a free fall (with drag) takes ~0.45 s after the ~0.1 s command delay
    assert 4.4 < fall < 4.8


def test_kicks_change_velocity_at_their_time(make_drone, flight):
    """A scheduled z kick moves the drone up and leaves it there (the climb loop holds rate, not height)."""
    from labdrone.drone.sim.config import KickConfig

    drone = make_drone(seed=8, kicks=(KickConfig(t_s=6.0, axis="z", delta=1.0), KickConfig(t_s=9.0, axis="yaw", delta=90.0)))
    f = flight(drone)
    f.takeoff(5.5)
    z0 = drone.truth.at(5.99).position[2]
    f.run(8.5, Command.hover_command())
    assert drone.truth.at(6.0 + 0.01).velocity[2] > 0.8
    assert drone.truth.at(8.5).position[2] - z0 > 0.2  # pushed up ~tau * dv = 0.35 m and stays
    yaw0 = drone.truth.at(8.99).yaw
    f.run(10.0, Command.hover_command())
    # the yaw-rate loop damps a 90 deg/s kick with tau 0.07 s: ~6.3 deg of turn
    assert math.degrees(angle_diff(drone.truth.at(10.0).yaw, yaw0)) == pytest.approx(90 * 0.07, abs=1.0)
    assert [e.kind for e in drone.truth.events_of("kick")] == ["kick", "kick"]


def test_com_outage_sets_watchdog_then_lands(make_drone, flight):
    """During a command outage the COM_WATCHDOG bit rises; after lost_s the drone lands by itself."""
    from labdrone.drone.sim.config import OutageConfig

    drone = make_drone(seed=9, command={"outages": (OutageConfig(t_s=6.0, duration_s=5.0),)})
    f = flight(drone)
    f.takeoff(6.0)
    f.run(7.0, Command.hover_command())
    late = [n for n in f.navdata if 6.3 < n.t_capture < 6.9]
    assert late and all(n.state & StateBit.COM_WATCHDOG for n in late)
    f.run(12.0, Command.hover_command())
    landing = [e for e in drone.truth.events_of("state") if "LANDING" in e.detail]
    assert landing and 8.0 < landing[0].t < 8.4  # 6.0 + 0.1 delay (last command) + 2 s
    assert drone.truth.at(12.0).control_state == ControlState.LANDED
    assert any(n.state & StateBit.COM_LOST for n in f.navdata)


def test_only_the_selected_camera_streams(make_drone, flight):
    """Frames come from the selected camera only, at its rate and size; a switch takes the command delay."""
    drone = make_drone(seed=10, video={"drop_probability": 0.0})
    f = flight(drone)
    f.keep_frames = True
    f.run(1.0)
    drone.select_camera(CameraId.BOTTOM)
    f.run(3.0)
    rec = drone.truth.frames
    front = [r for r in rec if r.camera == CameraId.FRONT]
    bottom = [r for r in rec if r.camera == CameraId.BOTTOM]
    assert front[-1].t_capture < 1.2 < bottom[0].t_capture  # switch after ~0.1 s command delay + restart
    rate = (len(bottom) - 1) / (bottom[-1].t_capture - bottom[0].t_capture)
    assert rate == pytest.approx(drone.lab.bottom_camera.rate_hz, rel=0.05)
    shapes = {(fr.camera, fr.image.shape) for fr in f.frames}
    assert shapes == {(CameraId.FRONT, (360, 640)), (CameraId.BOTTOM, (240, 320))}
    assert drone.camera == CameraId.BOTTOM


def test_same_seed_same_flight_and_another_seed_differs(make_drone, flight):
    """Two drones from one seed fly identically (navdata, truth); another seed does not."""

    def fly(seed):
        d = make_drone(seed=seed)
        f = flight(d)
        f.takeoff(4.0)
        f.run(6.0, Command(pitch=0.2, yaw=0.1))
        return d, f

    (a, fa), (b, fb), (c, fc) = fly(1), fly(1), fly(2)
    np.testing.assert_array_equal(a.truth.states, b.truth.states)
    assert [n.vx for n in fa.navdata] == [n.vx for n in fb.navdata]
    assert not np.array_equal(a.truth.states[-1], c.truth.states[-1])


def test_battery_drains_over_the_configured_flight_time(make_drone, flight):
    """The battery loses 1/flight_time per second of flight, nothing while landed; low flag below low_fraction."""
    drone = make_drone(seed=12, battery={"initial_fraction": 0.205, "flight_time_s": 900.0, "low_fraction": 0.2})
    f = flight(drone)
    f.run(2.0)
    assert f.navdata[-1].battery == pytest.approx(0.205)
    f.takeoff(10.0)
    flying = [e.t for e in drone.truth.events_of("state") if e.detail.startswith("TAKING_OFF")][0]
    assert f.navdata[-1].battery == pytest.approx(0.205 - (f.navdata[-1].t_capture - flying) / 900.0, abs=2e-5)
    f.run(12.0, Command.hover_command())
    low = [n.t_capture for n in f.navdata if n.low_battery]
    # 0.005 of charge lasts 4.5 s
    assert low and low[0] - flying == pytest.approx(4.5, abs=0.05)


def test_hard_downward_kick_crashes_and_gentle_descent_touches_down(make_drone, flight):
    """Hitting the floor faster than crash_vz_m_s is an emergency; a gaz = -1 descent (0.7 m/s) just lands."""
    from labdrone.drone.sim.config import KickConfig

    gentle = make_drone(seed=13)
    f = flight(gentle)
    f.takeoff(4.0)
    f.run(7.0, Command(gaz=-1.0))
    assert gentle.truth.at(7.0).control_state == ControlState.LANDED and not f.navdata[-1].emergency

    # the climb loop brakes a kick over tau: -6 m/s from 0.9 m still meets the floor at ~3.4 m/s
    hard = make_drone(seed=13, kicks=(KickConfig(t_s=5.0, axis="z", delta=-6.0),))
    f = flight(hard)
    f.takeoff(4.0)
    f.run(6.0, Command.hover_command())
    assert f.navdata[-1].emergency
    assert any("crash" in e.detail for e in hard.truth.events_of("state"))


def test_close_stops_the_link_and_the_drone_lands_by_itself(make_drone, flight):
    """After close() no command reaches the drone: com watchdog, then the firmware lands it."""
    drone = make_drone(seed=14)
    f = flight(drone)
    f.takeoff(5.0)
    drone.close()
    f.run(10.0)
    assert drone.truth.at(10.0).control_state == ControlState.LANDED
    assert any("com lost" in e.detail for e in drone.truth.events_of("state"))


def test_ground_truth_interpolates_between_records(make_drone, flight):
    """GroundTruth.at is linear between the 5 ms records and takes yaw the short way round."""
    from labdrone.drone.sim.dynamics import PlantState
    from labdrone.drone.sim.truth import GroundTruth

    truth = GroundTruth()
    for t, x, yaw in ((0.0, 0.0, 3.1), (0.01, 1.0, -3.1)):
        truth.record_state(PlantState(t, np.array([x, 0, 1.0]), np.zeros(3), 0.0, 0.0, yaw, 0.0, np.zeros(3)),
                           ControlState.FLYING, 0.5)
    s = truth.at(0.005)
    assert s.position[0] == pytest.approx(0.5)
    assert abs(angle_diff(s.yaw, math.pi)) < 1e-9  # through +-pi, not through 0
    assert truth.at(-1.0).position[0] == 0.0 and truth.at(5.0).position[0] == 1.0


def test_ground_truth_exports_as_arrays(make_drone, flight, tmp_path):
    """as_arrays round-trips through numpy.savez with consistent lengths."""
    drone = make_drone(seed=15)
    f = flight(drone)
    f.takeoff(3.0)
    arrays = drone.truth.as_arrays()
    np.savez(tmp_path / "truth.npz", **arrays)
    back = np.load(tmp_path / "truth.npz")
    assert back["state"].shape == (len(drone.truth), 10) and len(back["t"]) == len(drone.truth)
    assert len(back["frame_seq"]) == len(drone.truth.frames) == back["frame_camera_to_world"].shape[0]
    assert "state" in set(back["event_kind"]) and back["frame_camera"][0] == "front"
    np.testing.assert_array_equal(back["state"], drone.truth.states)


def test_fetching_frames_or_not_changes_nothing_else(make_drone, flight):
    """Frames are developed lazily with their randomness fixed at capture: fetching them or not leaves
    truth, navdata and SLAM poses identical."""

    def fly(keep):
        d = make_drone(seed=16)
        f = flight(d)
        f.keep_frames = keep
        f.takeoff(3.0)
        f.run(5.0, Command(pitch=0.2, yaw=0.3))
        return d, f

    (a, fa), (b, fb) = fly(True), fly(False)
    assert fa.frames and not fb.frames
    np.testing.assert_array_equal(a.truth.states, b.truth.states)
    assert [(n.seq, n.vx, n.yaw) for n in fa.navdata] == [(n.seq, n.vx, n.yaw) for n in fb.navdata]
    assert [(p.t_capture, p.tracking, tuple(p.position_map)) for p in fa.poses] == \
        [(p.t_capture, p.tracking, tuple(p.position_map)) for p in fb.poses]
