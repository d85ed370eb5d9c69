"""Synthetic flights with known truth, for the estimator's tests and benchmarks (not a simulator).

The truth follows the same command model as the filter (`model.predict_state`) driven by a simple
pilot (a PD law on the true state towards scripted set-points) plus process noise drawn from a
`ProcessNoise`, plus scripted disturbances: vertical kicks (a real displacement, seen by the
accelerometer) and tables (the floor under the drone rises, the drone does not move). Sensor streams
carry capture and arrival times with the tum default delays: navdata 200 Hz (40 ms), ultrasound
refreshed at 25 Hz, visual poses 30 Hz in a map frame rotated, offset and scaled by ``map_scale``
(75 ms), commands 30 Hz acting 100 ms after they are sent. `replay` feeds an `Estimator` in
arrival order, as the executive's tick loop would.

The drone simulator proper is ``labdrone.drone.sim``; this generator exists so that the filter can be
checked against exactly known noise (NEES needs the truth's noise to be the filter's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from ..drone.types import Command, ControlState, NavdataSample, StateBit, VisualPose
from labdrone.geometry import (FRONT_CAMERA_TO_BODY_ROTATION, camera_to_body, euler_to_matrix,
                     invert_transform, make_transform, rot_x, rot_z, wrap_angle)
from .model import PITCH, ROLL, STATE_DIM, VX, VY, VZ, YAW, Z, ProcessNoise, predict_state, process_noise
from .navdata_model import GRAVITY
from .noise import MeasurementNoise
from .params import PredictionParams

__all__ = ["Kick", "Table", "SensorNoise", "FlightScript", "SyntheticFlight", "ReplayResult",
           "generate_flight", "replay"]


@dataclass(frozen=True)
class Kick:
    """A vertical push: the drone is displaced by ``dz`` (m) over ``duration`` (s) from ``t``."""

    t: float
    dz: float
    duration: float = 0.2


@dataclass(frozen=True)
class Table:
    """A box of height ``height`` (m) on the floor, x in [x0, x1], y in [y0, y1] (m, world)."""

    x0: float
    x1: float
    y0: float
    y1: float
    height: float


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the synthetic sensors (SI; visual ones in metres before scaling)."""

    nav_velocity: float = 0.2
    nav_tilt: float = math.radians(1.0)
    nav_yaw: float = math.radians(0.1)  # the firmware's yaw is gyro-integrated: smooth
    nav_yaw_drift: float = 0.0  # rad/s, the navdata yaw's drift
    altitude: float = 0.02
    accel: float = 0.05
    visual_xy: float = 0.2
    visual_z: float = 0.08
    visual_angle: float = math.radians(3.0)

    def measurement_noise(self) -> MeasurementNoise:
        """The filter noise matching these sensors."""
        return MeasurementNoise(nav_velocity=self.nav_velocity, nav_tilt=self.nav_tilt,
                                nav_yaw=self.nav_yaw, nav_yaw_drift=max(abs(self.nav_yaw_drift), 1e-4),
                                altitude=self.altitude,
                                visual_xy=self.visual_xy, visual_z=self.visual_z,
                                visual_angle=self.visual_angle)


@dataclass(frozen=True)
class FlightScript:
    """What happens in a synthetic flight.

    ``setpoints``: (t_from s, (x, y, z m, yaw rad)) the pilot flies to, in time order.
    ``visual_lost``: (t0, t1) windows without visual tracking.
    """

    duration: float = 30.0
    setpoints: tuple[tuple[float, tuple[float, float, float, float]], ...] = (
        (0.0, (0.0, 0.0, 1.0, 0.0)), (5.0, (1.5, 0.5, 1.2, 0.5)), (12.0, (0.0, 1.5, 0.8, -0.6)),
        (20.0, (-1.0, -0.5, 1.4, 2.5)), (26.0, (0.0, 0.0, 1.0, 0.0)))
    start: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)
    kicks: tuple[Kick, ...] = ()
    tables: tuple[Table, ...] = ()
    visual_lost: tuple[tuple[float, float], ...] = ()
    visual_outliers: tuple[float, ...] = ()  # capture times of poses replaced by a 1.5 m error
    navdata_rate_hz: float = 200.0
    altitude_rate_hz: float = 25.0
    visual_rate_hz: float = 30.0
    command_rate_hz: float = 30.0
    navdata_delay_s: float = 0.04
    video_delay_s: float = 0.075
    control_delay_s: float = 0.1
    map_scale: float = 2.5  # map units per metre (thesis eq. 3.8)
    map_yaw: float = 0.7  # rad, map frame rotation about the world vertical
    map_tilt: float = 0.0  # rad, map frame rotation about the world x axis
    map_offset: tuple[float, float, float] = (0.3, -1.2, 0.4)  # map units
    pilot_gains: tuple[float, float, float, float] = (0.35, 0.35, 0.8, 0.7)  # kp xy, kd xy, kp z, kp yaw
    # A landmark (instrument) at (x, y, z m, yaw rad) in the world; object poses are generated at
    # the visual rate when set, with noise (position m, rotation rad) in the landmark frame.
    landmark: tuple[float, float, float, float] | None = None
    object_noise: tuple[float, float] = (0.03, math.radians(2.0))


@dataclass(frozen=True, eq=False)
class SyntheticFlight:
    """Truth and sensor streams of one flight (see `generate_flight`)."""

    script: FlightScript
    sensor_noise: SensorNoise
    t: NDArray[np.float64] = field(repr=False)  # (N,) truth times (s)
    truth: NDArray[np.float64] = field(repr=False)  # (N, 10) true states
    navdata: tuple[NavdataSample, ...] = field(repr=False)
    visual: tuple[tuple[float, VisualPose], ...] = field(repr=False)  # (t_received, pose)
    commands: tuple[tuple[float, Command], ...] = field(repr=False)  # (t_sent, command)
    # (t_received, t_capture, camera_to_object (4, 4), object_to_world (4, 4), covariance (6, 6))
    objects: tuple[tuple[float, float, NDArray, NDArray, NDArray], ...] = field(repr=False, default=())

    def truth_at(self, t: float) -> NDArray[np.float64]:
        """True state (10,) at the truth sample nearest ``t``."""
        i = int(np.clip(np.searchsorted(self.t, t), 0, len(self.t) - 1))
        if i > 0 and abs(self.t[i - 1] - t) < abs(self.t[i] - t):
            i -= 1
        return self.truth[i]


def _kick_offset(kicks: tuple[Kick, ...], t: float) -> float:
    dz = 0.0
    for k in kicks:
        s = min(max((t - k.t) / k.duration, 0.0), 1.0)
        dz += k.dz * s * s * (3.0 - 2.0 * s)  # smoothstep: a push, then the drone stays there
    return dz


def _floor(tables: tuple[Table, ...], x: float, y: float) -> float:
    h = 0.0
    for tb in tables:
        if tb.x0 <= x <= tb.x1 and tb.y0 <= y <= tb.y1:
            h = max(h, tb.height)
    return h


def _pilot(state: NDArray[np.float64], target: tuple[float, float, float, float],
           gains: tuple[float, float, float, float]) -> Command:
    kp, kd, kz, kyaw = gains
    yaw = state[YAW]
    c, s = math.cos(yaw), math.sin(yaw)
    ex, ey = target[0] - state[0], target[1] - state[1]
    e_fwd, e_left = c * ex + s * ey, -s * ex + c * ey
    v_fwd, v_left = c * state[VX] + s * state[VY], -s * state[VX] + c * state[VY]
    clip = lambda v: max(-1.0, min(1.0, v))  # noqa: E731
    return Command(roll=clip(-(kp * e_left - kd * v_left)), pitch=clip(kp * e_fwd - kd * v_fwd),
                   gaz=clip(kz * (target[2] - state[Z])),
                   yaw=clip(kyaw * float(wrap_angle(target[3] - yaw))))


def generate_flight(script: FlightScript | None = None, *, seed: int = 0,
                    sensor_noise: SensorNoise | None = None,
                    process_noise_truth: ProcessNoise | None = None,
                    params: PredictionParams | None = None,
                    front_camera_to_body: NDArray[np.float64] | None = None) -> SyntheticFlight:
    """Simulate one flight and its sensor streams (seeded, deterministic)."""
    script = script or FlightScript()
    noise = sensor_noise or SensorNoise()
    q = process_noise_truth or ProcessNoise()
    params = params or PredictionParams()
    c2b = front_camera_to_body if front_camera_to_body is not None else camera_to_body(
        FRONT_CAMERA_TO_BODY_ROTATION, np.array([0.2, 0.0, 0.0]))
    rng = np.random.default_rng(seed)
    dt = 1.0 / script.navdata_rate_hz
    n = int(round(script.duration / dt)) + 1
    q_chol = np.linalg.cholesky(process_noise(dt, q) + 1e-15 * np.eye(STATE_DIM))
    world_to_map_rot = rot_z(script.map_yaw) @ rot_x(script.map_tilt)
    offset = np.asarray(script.map_offset, dtype=float)

    x = np.zeros(STATE_DIM)
    x[0:3] = script.start[0:3]
    x[YAW] = script.start[3]
    cmd_period = 1.0 / script.command_rate_hz
    vis_period = 1.0 / script.visual_rate_hz
    alt_every = max(1, int(round(script.navdata_rate_hz / script.altitude_rate_hz)))
    commands: list[tuple[float, Command]] = []
    navdata: list[NavdataSample] = []
    visual: list[tuple[float, VisualPose]] = []
    objects: list[tuple[float, float, NDArray, NDArray, NDArray]] = []
    if script.landmark is not None:
        lx, ly, lz, lyaw = script.landmark
        o2w = make_transform(rot_z(lyaw), np.array([lx, ly, lz]))
        w2o = invert_transform(o2w)
        s_t, s_r = script.object_noise
        obj_cov = np.diag([s_t**2] * 3 + [s_r**2] * 3)
    times = np.arange(n) * dt
    truth = np.zeros((n, STATE_DIM))
    next_cmd, next_vis = 0.0, 0.0
    altitude = 0.0
    yaw_nav_offset = 1.1  # the navdata yaw has its own origin
    prev_v_total = None
    active_u = None
    cmd_queue: list[tuple[float, tuple[float, float, float, float]]] = []
    sp_index = 0
    for k in range(n):
        t = times[k]
        kick_z = _kick_offset(script.kicks, t)
        kick_vz = (_kick_offset(script.kicks, t + 1e-4) - _kick_offset(script.kicks, t - 1e-4)) / 2e-4
        total = x.copy()
        total[Z] += kick_z
        total[VZ] += kick_vz
        truth[k] = total
        # Pilot: commands at 30 Hz from the true state; they act control_delay_s later.
        while sp_index + 1 < len(script.setpoints) and script.setpoints[sp_index + 1][0] <= t:
            sp_index += 1
        if t >= next_cmd - 1e-9:
            cmd = _pilot(total, script.setpoints[sp_index][1], script.pilot_gains)
            commands.append((t, cmd))
            cmd_queue.append((t + script.control_delay_s, (cmd.roll, cmd.pitch, cmd.gaz, cmd.yaw)))
            next_cmd += cmd_period
        while cmd_queue and cmd_queue[0][0] <= t + 1e-9:
            active_u = cmd_queue.pop(0)[1]
        # Sensors at t.
        r_b2w = euler_to_matrix(total[ROLL], total[PITCH], total[YAW])
        v_total = total[VX:VZ + 1]
        a_world = np.zeros(3) if prev_v_total is None else (v_total - prev_v_total) / dt
        prev_v_total = v_total.copy()
        f_body = r_b2w.T @ (a_world + np.array([0.0, 0.0, GRAVITY])) + rng.normal(0.0, noise.accel, 3)
        cy, sy = math.cos(total[YAW]), math.sin(total[YAW])
        if k % alt_every == 0:
            altitude = total[Z] - _floor(script.tables, total[0], total[1]) + rng.normal(0.0, noise.altitude)
        navdata.append(NavdataSample(
            t_capture=t, t_received=t + script.navdata_delay_s, seq=k, state=StateBit.FLYING | StateBit.VISION,
            control_state=ControlState.FLYING, battery=0.8,
            roll=total[ROLL] + rng.normal(0.0, noise.nav_tilt),
            pitch=total[PITCH] + rng.normal(0.0, noise.nav_tilt),
            yaw=float(wrap_angle(total[YAW] + yaw_nav_offset + noise.nav_yaw_drift * t
                                 + rng.normal(0.0, noise.nav_yaw))),
            altitude=float(altitude),
            vx=cy * v_total[0] + sy * v_total[1] + rng.normal(0.0, noise.nav_velocity),
            vy=-sy * v_total[0] + cy * v_total[1] + rng.normal(0.0, noise.nav_velocity),
            vz=float(v_total[2]), ax=float(f_body[0]), ay=float(f_body[1]), az=float(f_body[2])))
        if t >= next_vis - 1e-9:
            next_vis += vis_period
            tracking = not any(a <= t <= b for a, b in script.visual_lost)
            # Perturb the body pose by the visual noise, then express the camera in the map.
            p_noisy = total[0:3] + rng.normal(0.0, [noise.visual_xy, noise.visual_xy, noise.visual_z])
            if any(abs(t - to) < 0.5 * vis_period for to in script.visual_outliers):
                p_noisy = p_noisy + np.array([1.5, -1.0, 0.5])
            ang = rng.normal(0.0, noise.visual_angle, 3)
            r_noisy = euler_to_matrix(total[ROLL] + ang[0], total[PITCH] + ang[1], total[YAW] + ang[2])
            b2w = make_transform(r_noisy, p_noisy)
            c2w = b2w @ c2b
            p_map = script.map_scale * (world_to_map_rot @ c2w[:3, 3]) + offset
            r_c2m = world_to_map_rot @ c2w[:3, :3]
            visual.append((t + script.video_delay_s, VisualPose(
                t_capture=t, position_map=p_map, camera_to_map=r_c2m, tracking=tracking,
                quality=1.0 if tracking else 0.0, source="synthetic")))
            if script.landmark is not None and tracking:
                c2o = w2o @ make_transform(r_b2w, total[0:3]) @ c2b
                d_t = rng.normal(0.0, s_t, 3)
                d_r = rng.normal(0.0, s_r, 3)
                c2o_noisy = make_transform(_exp_so3(d_r) @ c2o[:3, :3], c2o[:3, 3] + d_t)
                objects.append((t + script.video_delay_s, t, c2o_noisy, o2w, obj_cov))
        # Truth step with the command in effect and process noise.
        x = predict_state(x, active_u, dt, params) + q_chol @ rng.standard_normal(STATE_DIM)
        x[YAW] = float(wrap_angle(x[YAW]))
    return SyntheticFlight(script, noise, times, truth, tuple(navdata), tuple(visual), tuple(commands),
                           tuple(objects))


def _exp_so3(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix of a rotation vector (rad), Rodrigues."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * kx @ kx


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """Per-tick estimates of a replay: tick times (N,), the state the autopilot gets (N, 10) at
    ``t + control_delay``, its covariance (N, 10, 10), and the filter's own latest state (N, 10)."""

    t: NDArray[np.float64]
    predicted: NDArray[np.float64]
    predicted_P: NDArray[np.float64]
    latest: NDArray[np.float64]
    latest_t: NDArray[np.float64]


def replay(flight: SyntheticFlight, estimator, *, tick_rate_hz: float = 30.0,
           compensate_delays: bool = True, lookahead_s: float | None = None,
           source: str = "world") -> ReplayResult:
    """Feed ``estimator`` the streams of ``flight`` in arrival order, ticking at ``tick_rate_hz``.

    With ``compensate_delays=False`` every sample is stamped with its arrival time and commands are
    fed as acting at once (the estimator should then be built with a zero control delay): the same
    filter without delay compensation. At each tick the estimate at ``tick + lookahead_s`` (default
    the script's control delay, when compensating; 0 otherwise) is recorded. ``source`` picks the
    pose stream: "world" (visual map poses), "object" (landmark-relative poses) or "none".
    """
    if source not in ("world", "object", "none"):
        raise ValueError(f"replay: source must be 'world', 'object' or 'none'; got {source!r}")
    s = flight.script
    if lookahead_s is None:
        lookahead_s = s.control_delay_s if compensate_delays else 0.0
    arrivals: list[tuple[float, int, object]] = []
    for nav in flight.navdata:
        arrivals.append((nav.t_received, 0, nav if compensate_delays
                         else replace(nav, t_capture=nav.t_received)))
    for t_rx, pose in (flight.visual if source == "world" else ()):
        arrivals.append((t_rx, 1, pose if compensate_delays else VisualPose(
            t_capture=t_rx, position_map=pose.position_map, camera_to_map=pose.camera_to_map,
            tracking=pose.tracking, quality=pose.quality, source=pose.source)))
    for obj in (flight.objects if source == "object" else ()):
        t_rx, t_cap = obj[0], obj[1]
        arrivals.append((t_rx, 3, (t_cap if compensate_delays else t_rx, *obj[2:])))
    for t_sent, cmd in flight.commands:
        arrivals.append((t_sent, 2, cmd))
    arrivals.sort(key=lambda a: (a[0], a[1]))
    tick_period = 1.0 / tick_rate_hz
    ticks = np.arange(tick_period, s.duration, tick_period)
    out_pred = np.zeros((len(ticks), STATE_DIM))
    out_P = np.zeros((len(ticks), STATE_DIM, STATE_DIM))
    out_latest = np.zeros((len(ticks), STATE_DIM))
    out_latest_t = np.zeros(len(ticks))
    j = 0
    for i, t_tick in enumerate(ticks):
        while j < len(arrivals) and arrivals[j][0] <= t_tick:
            t_rx, kind, item = arrivals[j]
            if kind == 0:
                estimator.add_navdata(item)
            elif kind == 1:
                estimator.add_visual_pose(item)
            elif kind == 3:
                estimator.add_object_pose(*item)
            else:
                estimator.add_command(t_rx, item)
            j += 1
        est = estimator.predict(t_tick + lookahead_s)
        out_pred[i], out_P[i] = est.x, est.P
        latest = estimator.state()
        out_latest[i], out_latest_t[i] = latest.x, latest.t
    return ReplayResult(ticks, out_pred, out_P, out_latest, out_latest_t)
