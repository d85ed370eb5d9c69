"""Closed-loop simulation of the autopilot on the prediction model, with a true command delay.

Used by the tests (a setpoint is reached at several yaws, across ±180 deg, with the delay) and
by ``tune_command`` (the nonlinear step figures beside the linear ones). This is *not* the
simulator (``labdrone.drone.sim``): it steps the estimator's own prediction model,
`labdrone.estimation.model.predict_state` (thesis eq. 3.2-3.6, tum_ardrone
``DroneKalmanFilter::predictInternal`` in SI and our z-up conventions), with no sensors and a
perfect state estimate, so the control law is checked against the very model the EKF predicts with:

- roll, pitch:  d(phi)/dt = c3 (c4 clip(u, ±0.5) - phi)   (pitch command -> pitch, roll -> roll)
- yaw rate:     d(psidot)/dt = c5 (c6 u_yaw - psidot)
- horizontal:   dv/dt = c1 (c2 f - v), f = horizontal part of the thrust axis R(phi, theta, psi) e_z
- vertical:     dvz/dt = c7 (c8 k u_gaz - vz), k = 2 when u_gaz < 0

A command sent at ``t`` acts from ``t + delay``; the hover command acts as zero commands (the
firmware's own position hold is not modelled). With ``predict_delay`` the state handed to the
autopilot is the truth predicted through the commands still in flight to ``t + delay`` — what
the estimator's delay compensation gives it; without, the autopilot sees the full delay.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from labdrone.autopilot.controller import Autopilot
from labdrone.estimation.model import command_vector, predict_state
from labdrone.estimation.params import PredictionParams
from labdrone.estimation.state import StateEstimate

__all__ = ["ClosedLoopRun", "simulate_closed_loop", "step_figures"]


def _integrate(
    x: NDArray[np.float64], u: tuple[float, float, float, float], duration: float, dt: float,
    params: PredictionParams, wind: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The estimator's own model (`labdrone.estimation.model.predict_state`, thesis eq. 3.2-3.6)
    over ``duration`` s in steps <= ``dt`` (tum predicts in <= 10 ms steps), plus a constant world
    acceleration ``wind`` (m/s^2) added per step as ``dv = a h``, ``dp = a h^2 / 2``."""
    if duration <= 0.0:
        return x
    n = max(1, math.ceil(duration / dt - 1e-9))
    h = duration / n
    for _ in range(n):
        x = predict_state(x, u, h, params)
        x[0:3] += 0.5 * h * h * wind
        x[3:6] += h * wind
    return x


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """The trajectory of one closed-loop run, sampled at the control ticks.

    Attributes
    ----------
    t : ndarray (N,)
        Tick times (s).
    x : ndarray (N, 10)
        True state at each tick (world, SI).
    u : ndarray (N, 4)
        Command sent at each tick (roll, pitch, gaz, yaw; hover as zeros).
    reached : ndarray (N,) of bool
        ``autopilot.reached(t)`` after each tick.
    """

    t: NDArray[np.float64] = field(repr=False)
    x: NDArray[np.float64] = field(repr=False)
    u: NDArray[np.float64] = field(repr=False)
    reached: NDArray[np.bool_] = field(repr=False)

    @property
    def first_reached_s(self) -> float:
        """First tick time at which the target counted as reached (nan if never)."""
        idx = np.flatnonzero(self.reached)
        return float(self.t[idx[0]]) if idx.size else math.nan


def simulate_closed_loop(
    autopilot: Autopilot,
    initial_state: NDArray[np.float64],
    *,
    duration_s: float,
    delay_s: float = 0.1,
    rate_hz: float = 30.0,
    params: PredictionParams = PredictionParams(),
    predict_delay: bool = False,
    wind_accel: NDArray[np.float64] | None = None,
    dt_sim: float = 0.005,
    source: str = "world",
    scale_error: float = 0.0,
) -> ClosedLoopRun:
    """Fly ``autopilot`` (its target already set) on the model from ``initial_state``.

    Parameters
    ----------
    autopilot : Autopilot
        The controller under test, with a target.
    initial_state : ndarray (10,)
        Start state (world, SI).
    duration_s, delay_s, rate_hz : float
        Run length, command delay and control rate.
    params : PredictionParams
        Model constants of the simulated plant.
    predict_delay : bool
        Hand the autopilot the state predicted to ``t + delay_s`` (delay compensation).
    wind_accel : ndarray (3,), optional
        Constant world acceleration disturbance (m/s^2).
    dt_sim : float
        Integration step (s).
    source : str
        ``StateEstimate.source`` reported ("none" makes the autopilot fly with reduced gains).
    scale_error : float
        Relative map-scale error handed to ``Autopilot.update`` (0: the model's metres are exact,
        full gains; ``math.inf``: unknown, reduced gains).
    """
    x = np.asarray(initial_state, dtype=float).copy()
    if x.shape != (10,):
        raise ValueError(f"initial_state must have shape (10,); got {x.shape}")
    if rate_hz <= 0.0 or duration_s <= 0.0 or delay_s < 0.0:
        raise ValueError(
            f"need rate_hz > 0, duration_s > 0, delay_s >= 0; got {rate_hz!r}, {duration_s!r}, {delay_s!r}"
        )
    wind = np.zeros(3) if wind_accel is None else np.asarray(wind_accel, dtype=float)
    period = 1.0 / rate_hz
    n_ticks = int(round(duration_s * rate_hz))
    in_flight: deque[tuple[float, tuple[float, float, float, float]]] = deque()  # (t_apply, u), sorted
    u_active = (0.0, 0.0, 0.0, 0.0)
    ts = np.empty(n_ticks)
    xs = np.empty((n_ticks, 10))
    us = np.empty((n_ticks, 4))
    reached = np.zeros(n_ticks, dtype=bool)
    cov = np.eye(10) * 1e-4
    t = 0.0
    for k in range(n_ticks):
        t = k * period
        if predict_delay and delay_s > 0.0:
            xp, tp, up = x.copy(), t, u_active
            for t_apply, u_next in in_flight:
                xp = _integrate(xp, up, t_apply - tp, dt_sim, params, wind)
                tp, up = t_apply, u_next
            xp = _integrate(xp, up, t + delay_s - tp, dt_sim, params, wind)
            estimate = StateEstimate(t=t + delay_s, x=xp, P=cov, source=source)
        else:
            estimate = StateEstimate(t=t, x=x.copy(), P=cov, source=source)
        command = autopilot.update(estimate, t, scale_error=scale_error)
        u = command_vector(command)  # the hover command acts as the zero command
        ts[k], xs[k], us[k] = t, x, u
        reached[k] = autopilot.reached(t)
        in_flight.append((t + delay_s, u))
        # advance the plant to the next tick, switching commands as they arrive
        t_next, tc = t + period, t
        while in_flight and in_flight[0][0] <= t_next:
            t_apply, u_next = in_flight.popleft()
            x = _integrate(x, u_active, t_apply - tc, dt_sim, params, wind)
            tc, u_active = max(tc, t_apply), u_next
        x = _integrate(x, u_active, t_next - tc, dt_sim, params, wind)
    return ClosedLoopRun(t=ts, x=xs, u=us, reached=reached)


def step_figures(t: NDArray[np.float64], y: NDArray[np.float64], *, start: float, goal: float,
                 settle_band: float = 0.02) -> dict[str, float]:
    """Rise time (10-90 %), overshoot (% of the step) and settling time (``settle_band`` of the step)
    of a sampled response ``y(t)`` going from ``start`` to ``goal``; nan where not reached."""
    t = np.asarray(t, dtype=float)
    step = float(goal) - float(start)
    if step == 0.0:
        raise ValueError("step_figures: start and goal are equal; there is no step to measure")
    frac = (np.asarray(y, dtype=float) - start) / step
    above10, above90 = np.flatnonzero(frac >= 0.1), np.flatnonzero(frac >= 0.9)
    rise = float(t[above90[0]] - t[above10[0]]) if above90.size and above10.size else math.nan
    overshoot = max(0.0, float(frac.max()) - 1.0) * 100.0
    outside = np.flatnonzero(np.abs(frac - 1.0) > settle_band)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    return {"rise_time_s": rise, "overshoot_pct": overshoot, "settling_time_s": settling}
