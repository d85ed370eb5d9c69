"""The autopilot: four PID loops from a delay-compensated state estimate to a flight command.

Thesis §3.4.4 and §3.7.3; tum_ardrone ``DroneController``. Each tick the executive calls
``update(state, t)`` with the estimator's state at "now + command delay" and the clock time ``t``;
behaviours set the target and poll ``reached(t)`` / ``hold_time(t)`` / ``status``.

Per tick:

1. No target, no state, a stale state (older than ``max_state_age_s``, tum: 110 ms), one from the
   future beyond ``max_state_lead_s`` (a clock mismatch), a non-finite one, or one whose position
   standard deviation exceeds ``max_position_std_m``: the hover command (the firmware holds
   position on its own optical flow), integrators frozen, hold dropped. The last one answers
   tum's "drift until crash when tracking is poor": flying hard towards a target from a position
   the filter no longer knows is worse than the firmware's own hover.
2. Errors: ``e = target - estimate`` in the world, rotated into the level body frame by the
   estimated yaw, ``e_body = Rz(yaw)^T e_world``; the estimated world velocity likewise. The yaw
   error is wrapped to [-pi, pi), so the drone turns the short way and a target past ±180 deg
   completes.
3. Loops (``u = factor (kp e - kd v) + ki I``, `PidAxis`): forward error -> pitch (positive =
   nose down = accelerate +x body); left error -> minus roll (positive roll accelerates -y);
   height error -> gaz (descending commands divided by the model's descend gain 2); yaw error ->
   yaw (positive = turn left).
4. ``factor`` = ``lost_factor`` (0.75) while the localisation source is lost, times a factor from
   the map scale's relative error: 1 while it is good (<= 3 %), down to ``min_scale_factor``
   (0.5) when poor or unknown (tum multiplies by its scale accuracy in [0, 1], without a floor).
   The caller says which: ``scale_error=<relative std>`` for an up-to-scale source (``math.inf``
   while unknown), or ``metric=True`` for a metric one (marker board, homography of an object of
   known size). Saying neither (or ``scale_error=None``) is taken as *unknown*: reduced gains, the
   safe side for a map whose scale nobody vouched for.

Use, each tick at clock time ``t``::

    autopilot.set_target(Setpoint(x, y, z, yaw))          # or landmark_setpoint(...).setpoint
    state = estimator.predict(t + control_delay_s)        # delay-compensated estimate
    command = autopilot.update(state, t, scale_error=estimator.map_scale.accuracy)  # or metric=True
    drone.send(command); estimator.add_command(t, command)
    done = autopilot.reached(t)                           # poll from a behaviour
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from labdrone.autopilot.checks import check_finite, check_nonnegative, check_positive
from labdrone.autopilot.gains import AutopilotGains
from labdrone.autopilot.pid import PidAxis, PidTerms
from labdrone.autopilot.reached import ReachCriteria, ReachMonitor
from labdrone.autopilot.setpoint import Setpoint
from labdrone.drone.types import Command
from labdrone.geometry import angle_diff, rot_z
from labdrone.estimation.params import PredictionParams
from labdrone.estimation.state import StateEstimate

__all__ = ["Autopilot", "AutopilotStatus", "LOST_SOURCES"]

LOST_SOURCES: frozenset[str] = frozenset({"none", "lost"})


@dataclass(frozen=True, eq=False)
class AutopilotStatus:
    """What the autopilot did on its last ``update`` (for feedback messages and telemetry).

    Attributes
    ----------
    t : float
        Clock time of that update (s); nan before the first.
    mode : str
        "idle" (no target), "stale" (no fresh or valid state: hover sent) or "active".
    reason : str
        Why, in words (e.g. "state 0.35 s old > 0.11 s").
    target : Setpoint or None
        The target flown to.
    error_world : ndarray (3,)
        Target minus estimated position (m, world); zeros when not active.
    yaw_error : float
        Wrapped target minus estimated yaw (rad).
    distance : float
        Norm of ``error_world`` (m); nan when not active.
    factor : float
        Gain factor applied (lost localisation, map-scale error).
    terms : dict
        "x", "y", "z", "yaw" -> `PidTerms` of the last active update.
    command : Command
        The command returned.
    """

    t: float
    mode: str
    reason: str
    target: Setpoint | None
    error_world: NDArray[np.float64] = field(repr=False)
    yaw_error: float
    distance: float
    factor: float
    terms: dict[str, PidTerms] = field(repr=False)
    command: Command


_UNSET: float = object()  # type: ignore[assignment]  # scale_error not given: unknown


def _check_positive(name: str, value: float) -> float:
    return check_positive(f"Autopilot: {name}", value)


def _finite_time(t: float) -> float:
    return check_finite("Autopilot: the clock time t", t)


class Autopilot:
    """Four PID loops, a target and its reached rule.

    Parameters
    ----------
    gains : AutopilotGains
        Loop gains (defaults: the tuned ones, see ``docs/tuning.md``).
    criteria : ReachCriteria
        The reached rule (tum's 0.2 m / 5 deg, 0.5 m for 2 s).
    params : PredictionParams
        Model constants; the descend gain is inverted on the gaz output.
    max_state_age_s : float
        A state whose time is older than ``t - max_state_age_s`` is stale (tum: 110 ms).
    max_state_lead_s : float
        A state more than this ahead of ``t`` is rejected (the estimator predicts by the command
        delay, 0.05-0.2 s; far more means mixed clocks).
    max_position_std_m : float
        Largest position standard deviation (m, square root of the largest eigenvalue of the
        position block of ``P``) the autopilot flies on.
    retarget_distance, retarget_angle : float
        A `set_target` closer than these (m, rad) to the current target refines it (a landmark
        re-estimated each frame) and keeps the integrators and the hold; a farther one is a new
        target: integrators and the reached rule are reset.
    """

    def __init__(
        self,
        *,
        gains: AutopilotGains = AutopilotGains(),
        criteria: ReachCriteria = ReachCriteria(),
        params: PredictionParams = PredictionParams(),
        max_state_age_s: float = 0.11,
        max_state_lead_s: float = 0.5,
        max_position_std_m: float = 1.0,
        retarget_distance: float = 0.05,
        retarget_angle: float = math.radians(2.0),
    ) -> None:
        self.gains = gains
        self.criteria = criteria
        self.params = params
        self.max_state_age_s = _check_positive("max_state_age_s", max_state_age_s)
        self.max_state_lead_s = _check_positive("max_state_lead_s", max_state_lead_s)
        self.max_position_std_m = _check_positive("max_position_std_m", max_position_std_m)
        self.retarget_distance = _check_positive("retarget_distance", retarget_distance)
        self.retarget_angle = _check_positive("retarget_angle", retarget_angle)
        self._pid = {
            "x": PidAxis(gains.x, unwind_rate=gains.unwind_rate),
            "y": PidAxis(gains.y, unwind_rate=gains.unwind_rate),
            "z": PidAxis(gains.z, unwind_rate=gains.unwind_rate, negative_scale=1.0 / params.descend_gain),
            "yaw": PidAxis(gains.yaw, unwind_rate=gains.unwind_rate),
        }
        self._reach = ReachMonitor(criteria)
        self._target: Setpoint | None = None
        self._target_set_count = 0
        self._last_active_t: float | None = None
        self._status = self._idle_status(math.nan, "no target set")

    def set_gains(self, gains: AutopilotGains) -> None:
        """Retune in flight (e.g. a ground-station PARAM_SET); integrators are kept, re-clamped."""
        if not isinstance(gains, AutopilotGains):
            raise TypeError(f"Autopilot.set_gains expects AutopilotGains; got {type(gains).__name__}")
        self.gains = gains
        for axis, pid in self._pid.items():
            pid.set_gains(gains.axis(axis), unwind_rate=gains.unwind_rate)

    # ------------------------------------------------------------------ target
    @property
    def target(self) -> Setpoint | None:
        """The current target, or None."""
        return self._target

    @property
    def target_count(self) -> int:
        """How many distinct (non-refining) targets have been set; lets a behaviour see a change."""
        return self._target_set_count

    def set_target(self, setpoint: Setpoint, *, force_new: bool = False) -> bool:
        """Fly to ``setpoint``. Returns True if it counted as a new target (state reset).

        A setpoint within ``retarget_distance`` / ``retarget_angle`` of the current one only
        refines it (False): integrators, hold and reached state are kept (a landmark whose pose
        is re-estimated every frame moves its setpoint by millimetres). ``force_new`` resets even
        then (e.g. a new inspection at the same place restarts the hold).
        """
        if not isinstance(setpoint, Setpoint):
            raise TypeError(f"Autopilot.set_target expects a Setpoint; got {type(setpoint).__name__}")
        old = self._target
        self._target = setpoint
        if old is not None and not force_new:
            moved = float(np.linalg.norm(setpoint.position - old.position))
            turned = abs(angle_diff(setpoint.yaw, old.yaw))
            if moved <= self.retarget_distance and turned <= self.retarget_angle:
                return False
        for pid in self._pid.values():
            pid.reset()
        self._reach.reset()
        self._target_set_count += 1
        return True

    def clear_target(self) -> None:
        """No target: `update` returns the hover command."""
        self._target = None
        for pid in self._pid.values():
            pid.reset()
        self._reach.reset()

    # ------------------------------------------------------------------ reached
    def reached(self, t: float) -> bool:
        """True while the target is held within the stay region for at least ``stay_time``."""
        return self._target is not None and self._reach.reached(_finite_time(t))

    def hold_time(self, t: float) -> float:
        """Seconds the target has been held so far (0 when not within it)."""
        return self._reach.hold_time(_finite_time(t)) if self._target is not None else 0.0

    @property
    def completed_at(self) -> float | None:
        """First time the current target was reached (latched), else None."""
        return self._reach.completed_at

    @property
    def status(self) -> AutopilotStatus:
        """What the last `update` did."""
        return self._status

    # ------------------------------------------------------------------ control
    def gain_factor(self, *, lost: bool, scale_error: float | None = _UNSET, metric: bool = False) -> float:
        """The factor on every loop: ``lost_factor`` if lost, times ``gains.scale_factor(scale_error)``
        unless ``metric`` (a metric source has no scale error). ``scale_error`` not given, None, NaN
        or inf: unknown (reduced gains)."""
        f = self.gains.lost_factor if lost else 1.0
        if metric:
            if scale_error is not None and scale_error is not _UNSET and float(scale_error) != 0.0:
                raise ValueError(
                    f"Autopilot: metric=True says the source has no scale error; got scale_error={scale_error!r} too")
            return f
        if scale_error is None or scale_error is _UNSET or (isinstance(scale_error, float) and math.isnan(scale_error)):
            return f * self.gains.scale_factor(math.inf)  # unknown: the safe, reduced gains
        e = check_nonnegative("Autopilot: scale_error (relative standard error of the map scale; inf: unknown)",
                              scale_error, allow_inf=True)
        return f * self.gains.scale_factor(e)

    def _idle_status(self, t: float, reason: str, mode: str = "idle") -> AutopilotStatus:
        return AutopilotStatus(
            t=t, mode=mode, reason=reason, target=self._target, error_world=np.zeros(3),
            yaw_error=0.0, distance=math.nan, factor=0.0, terms={}, command=Command.hover_command(),
        )

    def _hover(self, t: float, reason: str, mode: str) -> Command:
        self._reach.invalidate()
        self._last_active_t = None  # the next active step does not integrate over the gap
        self._status = self._idle_status(t, reason, mode)
        return self._status.command

    def _check_state(self, state: StateEstimate | None, t: float) -> str | None:
        if state is None:
            return "no state estimate"
        x = np.asarray(state.x, dtype=float)
        if x.shape != (10,):
            return f"state vector has shape {x.shape}; expected (10,)"
        if not np.all(np.isfinite(x)):
            return "state vector is not finite"
        age = t - float(state.t)
        if age > self.max_state_age_s:
            return f"state {age:.3f} s old > {self.max_state_age_s:.3f} s"
        if -age > self.max_state_lead_s:
            return f"state {-age:.3f} s ahead of the clock > {self.max_state_lead_s:.3f} s"
        p_pos = np.asarray(state.P, dtype=float)[0:3, 0:3]
        if not np.all(np.isfinite(p_pos)):
            return "position covariance is not finite"
        std = math.sqrt(max(0.0, float(np.linalg.eigvalsh(0.5 * (p_pos + p_pos.T))[-1])))
        if std > self.max_position_std_m:
            return f"position std {std:.2f} m > {self.max_position_std_m:.2f} m"
        return None

    def update(
        self,
        state: StateEstimate | None,
        t: float,
        *,
        lost: bool | None = None,
        scale_error: float | None = _UNSET,  # type: ignore[assignment]
        metric: bool = False,
    ) -> Command:
        """The command for clock time ``t`` (s) from ``state`` (the estimate at now + delay).

        Parameters
        ----------
        state : StateEstimate or None
            World-frame state (x (10,): m, m/s, rad, rad/s). None: no estimate yet.
        t : float
            Clock time (s) of this tick; ``dt`` for the integral is taken between active ticks.
        lost : bool, optional
            True while the localisation source is lost (gains x ``lost_factor``). Default: lost
            when ``state.source`` is "none" (no source has corrected the pose).
        scale_error : float, optional
            Relative standard error of the map scale (the estimator's ``map_scale.accuracy``;
            ``math.inf`` while unknown) of an up-to-scale source. Not given, or None: unknown,
            so the gains are reduced to ``min_scale_factor`` (the safe default).
        metric : bool
            True for a metric source (marker board, object homography): no scale factor.
        """
        t = _finite_time(t)
        if self._target is None:
            self._status = self._idle_status(t, "no target set")
            return self._status.command
        problem = self._check_state(state, t)
        if problem is not None or state is None:
            return self._hover(t, problem or "no state estimate", "stale")
        target = self._target
        x = np.asarray(state.x, dtype=float)
        yaw = float(x[8])
        world_to_level = rot_z(yaw).T  # level body frame: rotate by the estimated yaw only
        e_world = target.position - x[0:3]
        e_body = world_to_level @ e_world
        v_body = world_to_level @ x[3:6]
        e_yaw = angle_diff(target.yaw, yaw)
        is_lost = (state.source in LOST_SOURCES) if lost is None else bool(lost)
        factor = self.gain_factor(lost=is_lost, scale_error=scale_error, metric=bool(metric))
        dt = 0.0 if self._last_active_t is None else t - self._last_active_t
        self._last_active_t = t
        forward = self._pid["x"].update(e_body[0], v_body[0], dt, factor=factor)
        left = self._pid["y"].update(e_body[1], v_body[1], dt, factor=factor)
        up = self._pid["z"].update(e_body[2], v_body[2], dt, factor=factor)
        turn = self._pid["yaw"].update(e_yaw, float(x[9]), dt, factor=factor)
        # positive pitch accelerates +x body; positive roll accelerates -y body (frames.py)
        command = Command(roll=-left, pitch=forward, gaz=up, yaw=turn)
        distance = float(np.linalg.norm(e_world))
        self._reach.update(distance, e_yaw, t)
        self._status = AutopilotStatus(
            t=t, mode="active", reason="lost: gains reduced" if is_lost else "tracking",
            target=target, error_world=e_world, yaw_error=e_yaw, distance=distance, factor=factor,
            terms={axis: pid.last for axis, pid in self._pid.items()}, command=command,
        )
        return command
