"""The true plant: an AR.Drone 2.0 body under its own on-board attitude, yaw-rate and climb loops.

The estimator's prediction model (tum_ardrone, thesis eq. 3.2-3.6) treats the on-board loops as
first-order lags and the horizontal motion as a linear drag law. The simulator's truth is a
different, richer model, so that the estimator is tested against something it does not contain:

- roll/pitch follow their set-points with lag ``tilt_time_constant_s`` (exact discretisation);
- the yaw rate follows with lag ``yaw_rate_time_constant_s``;
- the climb loop sets the vertical acceleration ``a_z* = (vz* - vz) / climb_time_constant_s``
  and a collective thrust ``T = (g + a_z*) (c / cos(tilt) + 1 - c)`` where ``c`` is
  ``tilt_thrust_compensation``: with c < 1 the drone sinks a little while tilted (unmodelled);
- the commanded climb rate loses ``climb_loss_per_m_s`` of itself per m/s of airspeed
  (climb/horizontal coupling, unmodelled);
- the specific force is ``T * R e_z`` (the thrust axis, ``R = body_to_world``), so horizontal
  acceleration is ``T`` times the thrust axis' horizontal part, not tum's ``c2 * f``;
- aerodynamic drag is linear plus quadratic in the airspeed (ground velocity minus wind);
- kicks change the velocity or yaw rate instantly, or displace/turn the body at once, or carry
  it by ``delta`` over ``duration_s`` (a hand push: `Plant.push`, seen by the accelerometer,
  the gyro and the ultrasound like real motion, the on-board loops not fighting the hand);
  walls, ceiling and bench sides are collisions: the horizontal motion stops at them, the
  vertical goes on (a guard scraping down a side, a cut-motor body falling past it);
- a rotor guard's rim that comes down on a bench top's edge while the centre is beside the bench
  rests on it, but the centre of mass is outside that support: the body tips off, sliding away
  from the bench with ``g h / (r + d)`` (the slope of a hull of radius ``r`` lying on the edge at
  height ``h`` above the surface below, ``d`` from its centre; friction neglected), then lands on
  the surface below. A centre over the top lands on the top.

State is SI in the world frame (z up); angles in rad (``labdrone.geometry``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from labdrone.geometry import euler_to_matrix, wrap_angle

from .config import DynamicsConfig

__all__ = ["GRAVITY", "PlantState", "PlantInput", "StepResult", "Plant", "interpolate_state"]

GRAVITY = 9.81  # m/s^2


@dataclass(frozen=True)
class PlantInput:
    """Set-points the firmware hands its inner loops (already scaled to SI).

    ``motors`` False means the rotors are stopped (landed, or emergency: the body falls).
    ``on_ground`` True holds the body on the surface below it (landed, motors idle).
    """

    roll: float = 0.0  # rad
    pitch: float = 0.0  # rad
    vz: float = 0.0  # m/s, world up
    yaw_rate: float = 0.0  # rad/s
    motors: bool = False
    on_ground: bool = True


@dataclass(frozen=True, eq=False)
class PlantState:
    """The true state of the body at time ``t`` (s).

    Attributes
    ----------
    position, velocity : ndarray (3,)
        World frame, m and m/s.
    roll, pitch, yaw, yaw_rate : float
        rad, rad/s (yaw rate is d(yaw)/dt).
    roll_rate, pitch_rate : float
        d(roll)/dt, d(pitch)/dt over the last step (rad/s).
    accel : ndarray (3,)
        World acceleration over the last step (m/s^2), for the accelerometer model.
    """

    t: float
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    roll: float
    pitch: float
    yaw: float
    yaw_rate: float
    accel: NDArray[np.float64]
    roll_rate: float = 0.0
    pitch_rate: float = 0.0

    @property
    def body_to_world(self) -> NDArray[np.float64]:
        """Rotation (3, 3) of the body axes in the world."""
        return euler_to_matrix(self.roll, self.pitch, self.yaw)

    @property
    def body_to_world_transform(self) -> NDArray[np.float64]:
        """``body_to_world`` (4, 4)."""
        t = np.eye(4)
        t[:3, :3] = self.body_to_world
        t[:3, 3] = self.position
        return t


def interpolate_state(before: PlantState, after: PlantState, t: float) -> PlantState:
    """The state at ``t`` (s) within the step ``[before.t, after.t]``: a sample on its own clock.

    Position, velocity, roll, pitch and yaw rate are linear in time, yaw goes the short way; the
    rates and the acceleration are those of the step (constant over it). ``t`` outside the step
    is refused: this interpolates, it does not predict.
    """
    span = after.t - before.t
    if not (before.t - 1e-9 <= t <= after.t + 1e-9) or span <= 0.0:
        raise ValueError(f"interpolate_state: t must lie in the step [{before.t:.6f}, {after.t:.6f}] s; got {t!r}")
    a = min(1.0, max(0.0, (t - before.t) / span))
    if a == 1.0:
        return after
    dyaw = float(wrap_angle(after.yaw - before.yaw))
    return PlantState(
        t=t, position=before.position + a * (after.position - before.position),
        velocity=before.velocity + a * (after.velocity - before.velocity),
        roll=before.roll + a * (after.roll - before.roll), pitch=before.pitch + a * (after.pitch - before.pitch),
        yaw=float(wrap_angle(before.yaw + a * dyaw)), yaw_rate=before.yaw_rate + a * (after.yaw_rate - before.yaw_rate),
        accel=after.accel, roll_rate=after.roll_rate, pitch_rate=after.pitch_rate,
    )


@dataclass(frozen=True)
class StepResult:
    """What happened during a step: ``collision`` names what was hit (None if nothing),
    ``touchdown_speed`` is the vertical speed (m/s, > 0) if the body reached the ground;
    ``edge`` names the bench whose top edge the rim rests on (not a collision: it tips off)."""

    collision: str | None = None
    touchdown_speed: float | None = None
    edge: str | None = None


class Plant:
    """Integrates the body; see the module docstring for the model.

    Parameters
    ----------
    config : DynamicsConfig
        True plant parameters.
    ground_height : callable
        ``(x, y) -> height (m)`` of the surface below a point (floor 0, bench tops).
    obstacle : callable
        ``(p_world (3,), radius) -> name or None``: what a sphere at ``p_world`` touches.
    edge_support : callable or None
        ``(x, y, radius) -> EdgeSupport or None`` (`labdrone.drone.sim.world.Scene.edge_support`):
        a raised top's edge under the rim while the centre is beside it. None: no raised tops.
    position, yaw : initial pose on the ground (m, rad).
    """

    def __init__(self, config: DynamicsConfig, *, ground_height, obstacle, position: NDArray[np.float64],
                 yaw: float = 0.0, t: float = 0.0, edge_support=None) -> None:
        self.config = config
        self._ground_height = ground_height
        self._obstacle = obstacle
        self._edge_support = edge_support
        p = np.asarray(position, dtype=float).copy()
        p[2] = max(p[2], ground_height(p[0], p[1]))
        self.state = PlantState(t=t, position=p, velocity=np.zeros(3), roll=0.0, pitch=0.0, yaw=yaw,
                                yaw_rate=0.0, accel=np.zeros(3))
        self._pushes: list[tuple[str, float, float, float]] = []  # axis, delta (m or rad), t0, duration

    def kick(self, axis: str, delta: float, *, kind: str = "velocity") -> str | None:
        """Disturb the body now (`labdrone.drone.sim.config.KickConfig`).

        ``kind`` "velocity": ``delta`` m/s along world ``axis`` x/y/z, or deg/s of yaw rate.
        ``kind`` "displacement": moved ``delta`` m along world x/y/z, or turned ``delta`` deg
        about the vertical (a hand pushing or turning it), velocity and rates kept. A push into
        a wall, bench or the floor stops at it: the body is left where it was and the name of
        the obstacle is returned (None otherwise).
        """
        s = self.state
        if kind == "velocity":
            if axis == "yaw":
                self.state = replace(s, yaw_rate=s.yaw_rate + math.radians(delta))
                return None
            v = s.velocity.copy()
            v["xyz".index(axis)] += delta
            self.state = replace(s, velocity=v)
            return None
        if kind != "displacement":
            raise ValueError(f"Plant.kick: kind must be 'velocity' or 'displacement'; got {kind!r}")
        if axis == "yaw":
            self.state = replace(s, yaw=float(wrap_angle(s.yaw + math.radians(delta))))
            return None
        p = s.position.copy()
        p["xyz".index(axis)] += delta
        hit = self._obstacle(p, self.config.drone_radius_m)
        if hit is None and p[2] < self._ground_height(p[0], p[1]):
            hit = "floor"
        if hit is not None:
            return hit
        self.state = replace(s, position=p)
        return None

    def push(self, axis: str, delta: float, duration_s: float) -> None:
        """A hand carries the body by ``delta`` (m along world ``axis`` x/y/z, or deg about the
        vertical for ``yaw``) over ``duration_s`` (s) from now, on a smooth profile
        ``s(u) = u - sin(2 pi u) / (2 pi)``, ``u = tau / duration``: the hand's velocity
        ``delta (1 - cos 2 pi u) / duration`` is zero at both ends (it lets go at rest), so the
        accelerometer, the gyro, the optical flow and the ultrasound see the push as the motion it
        is. The on-board loops act on the body's own motion (the state minus the hand's): they do
        not fight the hand, which wins (a person holding a 420 g drone). Walls and benches stop it."""
        if not duration_s > 0.0:
            raise ValueError(f"Plant.push: duration_s must be > 0; got {duration_s!r}")
        self._pushes.append((axis, math.radians(delta) if axis == "yaw" else float(delta), self.state.t,
                             float(duration_s)))

    def _hand(self, t: float) -> tuple[NDArray[np.float64], float, NDArray[np.float64], float]:
        """The pushing hand at ``t`` (s): velocity (3,) m/s, yaw rate rad/s, displacement (3,) m
        and turn (rad) since each push began (finished pushes contribute their whole stroke)."""
        v, p = np.zeros(3), np.zeros(3)
        w = yaw = 0.0
        for axis, delta, t0, duration in self._pushes:
            u = min(max((t - t0) / duration, 0.0), 1.0)
            frac = u - math.sin(2.0 * math.pi * u) / (2.0 * math.pi)
            rate = delta * (1.0 - math.cos(2.0 * math.pi * u)) / duration if 0.0 < u < 1.0 else 0.0
            if axis == "yaw":
                yaw += delta * frac
                w += rate
            else:
                j = "xyz".index(axis)
                p[j] += delta * frac
                v[j] += rate
        return v, w, p, yaw

    def _drop_finished_pushes(self, t: float) -> None:
        """Forget the pushes over by ``t`` (their stroke is in the position already)."""
        self._pushes = [q for q in self._pushes if t < q[2] + q[3]]

    def step(self, dt: float, u: PlantInput, wind: NDArray[np.float64]) -> StepResult:
        """Advance by ``dt`` (s) under set-points ``u`` and horizontal wind (2,) (m/s, world)."""
        cfg = self.config
        s = self.state
        p, v = s.position, s.velocity
        ground = self._ground_height(p[0], p[1])

        if u.on_ground and p[2] <= ground + 1e-3:
            # resting on the surface: no motion, attitude levels out
            self.state = PlantState(t=s.t + dt, position=np.array([p[0], p[1], ground]), velocity=np.zeros(3),
                                    roll=0.0, pitch=0.0, yaw=s.yaw, yaw_rate=0.0, accel=np.zeros(3))
            return StepResult()

        # a hand push in progress: the body's own motion is the state minus the hand's
        hand_v0, hand_w0, hand_p0, hand_yaw0 = self._hand(s.t)
        hand_v1, hand_w1, hand_p1, hand_yaw1 = self._hand(s.t + dt)
        v = v - hand_v0
        own_yaw_rate = s.yaw_rate - hand_w0
        a_tilt = math.exp(-dt / cfg.tilt_time_constant_s)
        a_yaw = math.exp(-dt / cfg.yaw_rate_time_constant_s)
        if u.motors:
            roll = u.roll + (s.roll - u.roll) * a_tilt
            pitch = u.pitch + (s.pitch - u.pitch) * a_tilt
            yaw_rate = u.yaw_rate + (own_yaw_rate - u.yaw_rate) * a_yaw
        else:  # tumbling without control: keep the attitude, spin down
            roll, pitch, yaw_rate = s.roll, s.pitch, own_yaw_rate * a_yaw
        yaw = float(wrap_angle(s.yaw + 0.5 * (own_yaw_rate + yaw_rate) * dt + hand_yaw1 - hand_yaw0))

        air = v - np.array([wind[0], wind[1], 0.0])
        air_h = math.hypot(air[0], air[1])
        if u.motors:
            vz_target = u.vz
            if vz_target > 0.0:  # climb/horizontal coupling: fast flight climbs worse
                vz_target *= max(0.0, 1.0 - cfg.climb_loss_per_m_s * air_h)
            if p[2] - ground >= cfg.altitude_max_m and vz_target > 0.0:
                vz_target = 0.0
            az_wanted = (vz_target - v[2]) / cfg.climb_time_constant_s
            c = math.cos(roll) * math.cos(pitch)
            comp = cfg.tilt_thrust_compensation
            thrust = max(0.0, (GRAVITY + az_wanted) * (comp / max(c, 0.2) + (1.0 - comp)))
            axis = euler_to_matrix(roll, pitch, yaw)[:, 2]  # thrust direction in the world
            acc = thrust * axis - np.array([0.0, 0.0, GRAVITY])
        else:
            acc = np.array([0.0, 0.0, -GRAVITY])
        drag = cfg.drag_linear_per_s + cfg.drag_quadratic_per_m * air_h
        acc[0] -= drag * air[0]
        acc[1] -= drag * air[1]
        if not u.motors:
            acc[2] -= (cfg.drag_linear_per_s + cfg.drag_quadratic_per_m * abs(air[2])) * air[2]

        v_new = v + acc * dt
        p_new = p + 0.5 * (v + v_new) * dt + (hand_p1 - hand_p0)
        v_new = v_new + hand_v1
        yaw_rate += hand_w1
        v = s.velocity  # the acceleration below is the total one, the hand's included
        r = cfg.drone_radius_m
        edge = None
        support = self._edge_support(p_new[0], p_new[1], r) if self._edge_support is not None else None
        if support is not None and p_new[2] < support.height_m <= p[2] + 0.01:
            # the rim came down on (or rests on) the top's edge: held up there, tipping off it
            edge = support.bench
            p_new[2] = support.height_m
            v_new[2] = max(v_new[2], 0.0)
            slope = (support.height_m - ground) / (r + support.centre_distance_m)
            v_new[0] += GRAVITY * slope * support.outward[0] * dt
            v_new[1] += GRAVITY * slope * support.outward[1] * dt
            p_new[:2] = p[:2] + 0.5 * (v[:2] + v_new[:2]) * dt
        collision = self._obstacle(p_new, r)
        if collision is not None:
            # a rotor guard touched a side: the horizontal motion stops there and bounces back,
            # the vertical goes on along the side if that is free (else the body stays put)
            v_new[:2] = -0.2 * v_new[:2]
            down = np.array([p[0], p[1], p_new[2]])
            if self._obstacle(down, r) is None:
                p_new = down
            else:
                p_new = p.copy()
                v_new[2] = min(v_new[2], 0.0)
        touchdown = None
        ground_new = self._ground_height(p_new[0], p_new[1])
        if p_new[2] <= ground_new:
            touchdown = max(0.0, -float(v_new[2]))
            p_new[2] = ground_new
            v_new = np.zeros(3)
            roll = pitch = yaw_rate = 0.0
        self._drop_finished_pushes(s.t + dt)
        result = StepResult(collision=collision, touchdown_speed=touchdown, edge=edge)
        self.state = PlantState(t=s.t + dt, position=p_new, velocity=v_new, roll=roll, pitch=pitch, yaw=yaw,
                                yaw_rate=yaw_rate, accel=(v_new - v) / dt, roll_rate=(roll - s.roll) / dt,
                                pitch_rate=(pitch - s.pitch) / dt)
        return result

    def ground_clearance(self) -> float:
        """Height (m) of the body above the surface below it."""
        p = self.state.position
        return float(p[2] - self._ground_height(p[0], p[1]))
