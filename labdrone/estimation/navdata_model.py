"""Navdata observation models (thesis eq. 3.7, tum ``observeIMU_XYZ``/``observeIMU_RPY``).

One navdata packet becomes one stacked measurement of state components (all rows are a selection
of the state once expressed in the world frame):

- body velocities (vx, vy) rotated to the world with the filter yaw (eq. 3.7; the thesis prints
  ``vx cos - vy sin`` twice, the second row is ``vx sin + vy cos``). The noise is isotropic, so the
  rotation leaves ``R`` unchanged;
- roll and pitch directly;
- yaw as increments, because the navdata yaw drifts and has an arbitrary origin. Without a pose
  source: ``yaw = yaw_filter(anchor) + (yaw_nav - yaw_nav(anchor))``, with variance ``sigma^2 +
  var(anchor) + (drift rate * time since the anchor)^2``; an innovation over 10 deg re-anchors
  instead of observing (tum). While a pose source tracks (it owns the absolute yaw): the yaw
  difference over a 50 ms window observes the yaw rate, variance ``2 sigma^2 / T^2 + drift^2``
  (thesis eq. 3.7: "yaw measurement differentiated and treated as observation of its velocity");
- altitude as increments against an anchor, ``z = z_anchor + (alt - alt_anchor)``, with the
  floor-step / vertical-kick discrimination of `AltitudeObserver`;
- on the ground (control state not airborne: landed, init, default) the drone does not move
  vertically: ``vz = 0`` is observed, and ``z`` = the anchored floor height when the ultrasound
  gives nothing (it reads 0 below its minimum range).

Departure from tum: while PTAM tracks, tum moves both anchors to the filter's own estimate on every
packet, and treats the anchor as exact. That observes the filter's past estimate as if it were
exact, 200 times a second, and makes the yaw and z covariances collapse (overconfident; a
drifting navdata yaw then wins over the visual yaw, whose poses get gated). Here the tracking
case observes the yaw rate instead (above), and the altitude anchor moves only at a floor step
or when a pose disagrees with the ultrasound by more than 3 sigma (`NavdataObserver.check_pose`).

The observers are small state machines whose state is a tuple (`snapshot`/`restore`) so the
estimator can re-filter from a checkpoint.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..drone.types import ControlState, NavdataSample, StateBit
from .model import PITCH, ROLL, VX, VY, VZ, YAW, YAW_RATE, Z
from .noise import MeasurementNoise

__all__ = ["GRAVITY", "AltitudeDecision", "AltitudeObserver", "NavMeasurement", "NavdataObserver"]

GRAVITY = 9.81  # m/s^2, the rest reading of NavdataSample.az
_LANDED_VZ_STD = 0.05  # m/s, vertical velocity of a drone standing on the floor
# Airborne without the VISION state bit the firmware has no optical flow (plain floor, out of
# ultrasound range) and reports inertial dead reckoning, whose error grows without bound (tenths
# of m/s within seconds): its velocities then carry no usable information and are observed with
# this standard deviation (which leaves them out of the estimate) instead of the flow's.
_NO_FLOW_VELOCITY_STD = 100.0  # m/s
# ControlState.airborne as a set (the property builds a tuple per call; this runs at 200 Hz)
_AIRBORNE = frozenset(s for s in ControlState if s.airborne)
# StateBit.VISION as a plain int: IntFlag's own `&` builds a new flag member in Python (~1.5 us)
_VISION_BIT = int(StateBit.VISION)
_TWO_PI = 2.0 * math.pi


class NavMeasurement(NamedTuple):
    """A stacked navdata measurement: ``z`` (m,) of the state components ``index`` (m,) with noise
    ``R`` (m, m); ``angle_rows`` are the rows whose residual is wrapped.

    The ultrasound height is not in the stack (a height the model did not predict must not
    gate away the velocities and angles of the packet): ``alt_z`` is the observed height (m, else
    nan) with standard deviation ``alt_std``, applied on its own; with ``alt_dv`` > 0 (real vertical
    motion the model missed, see `AltitudeObserver`) the variance of ``vz`` is first raised by
    ``alt_dv**2`` and the height is applied without the gate.
    """

    z: NDArray[np.float64]
    index: NDArray[np.intp]
    R: NDArray[np.float64]
    angle_rows: tuple[int, ...]
    alt_z: float = math.nan
    alt_std: float = 0.0
    alt_dv: float = 0.0


class AltitudeDecision:
    """What `AltitudeObserver.observe` decided for one altitude reading (string constants)."""

    NONE = "none"  # no new reading, or an invalid one
    NORMAL = "normal"  # consistent with the predicted vertical velocity (within 3 sigma)
    MOTION = "motion"  # off the prediction but below a floor step: the drone moved, unmodelled
    KICK = "kick"  # a jump explained by the accelerometer: real vertical motion, observed
    FLOOR_STEP = "floor_step"  # a jump nothing explains: the floor changed, re-anchored


class AltitudeObserver:
    """Ultrasound altitude as increments, telling a floor step from a real vertical displacement.

    tum treats any altitude jump over ~0.11-0.15 m between packets as a floor step and re-anchors;
    that is why the thesis could not recover from vertical kicks (§3.8.1). Here a jump is judged
    against what could explain it as real motion of the drone:

    - the predicted vertical velocity (the filter's ``vz``, i.e. the command model and the
      previous observations), within ``step_threshold`` plus 3 sigma of ``vz`` over the interval;
    - the accelerometer: the world-vertical specific force minus g, integrated with a leak
      (time constant ``accel_leak_s``, which forgets the bias) gives the recent velocity change the
      filter has not seen yet. A kick accelerates the drone; a table sliding under it does not.

    A change within 3 sigma of the prediction is a normal reading (gated like any measurement).
    A larger one below ``step_threshold`` is real motion the model missed (a floor is flat or
    steps); one above it that the accelerometer explains is a kick (counted, per reading). Both
    are observed outside the Mahalanobis gate after the variance of ``vz`` is raised by the
    unexplained velocity: the model did not see the push, and without this the gate would reject
    the very readings that show it.

    A jump nothing explains is held for one reading: if the next reading is back where the drone
    was predicted to be, the jump was an outlier of one reading and is ignored; if it stays, it is
    a floor step and the anchor moves under the new floor (from the second reading, so one noisy
    reading does not become a bias). When a pose source corrects ``z`` (the visual z) and
    disagrees with the ultrasound height by more than 3 sigma, the estimator calls `reanchor` so
    the ultrasound continues from the corrected height: a wrong decision is undone by the poses.

    Parameters
    ----------
    step_threshold : float
        Unexplained altitude change (m) between two readings above which a floor step is declared
        (tum: 0.11 m without a pose source).
    accel_leak_s : float
        Leak time constant of the accelerometer velocity (s).
    kick_min_speed : float
        Smallest accelerometer velocity change (m/s) that can explain a jump (``inf``: tum's rule).
    repeat_packets : int
        An unchanged altitude is still observed every this many packets (tum: 8).
    max_range : float
        Readings outside (0, max_range] m are ignored (0: below the ultrasound's minimum range).
    """

    def __init__(self, *, step_threshold: float = 0.11, accel_leak_s: float = 0.5,
                 kick_min_speed: float = 0.3, repeat_packets: int = 8,
                 max_range: float = 6.0) -> None:
        self.step_threshold = step_threshold
        self.accel_leak_s = accel_leak_s
        self.kick_min_speed = kick_min_speed
        self.repeat_packets = repeat_packets
        self.max_range = max_range
        self.reset()

    def reset(self) -> None:
        """Forget the anchor and the accelerometer history."""
        self.alt_ref = math.nan  # ultrasound reading at the anchor (m)
        self.z_ref = math.nan  # filter z at the anchor (m, world)
        self.alt_prev = math.nan
        self.t_prev = math.nan
        self.seq_prev = -1
        self.v_acc = 0.0  # leaky-integrated vertical velocity change from the accelerometer (m/s)
        self.t_acc = math.nan
        self.floor_steps = 0
        self.kicks = 0
        self.outliers = 0
        self.pending = math.nan  # the last consistent reading before an unexplained jump (m)

    def snapshot(self) -> tuple:
        return (self.alt_ref, self.z_ref, self.alt_prev, self.t_prev, self.seq_prev, self.v_acc,
                self.t_acc, self.floor_steps, self.kicks, self.outliers, self.pending)

    def restore(self, state: tuple) -> None:
        (self.alt_ref, self.z_ref, self.alt_prev, self.t_prev, self.seq_prev, self.v_acc,
         self.t_acc, self.floor_steps, self.kicks, self.outliers, self.pending) = state

    def reanchor(self, z_filter: float) -> None:
        """Continue the increments from ``z_filter`` (m): called after a pose corrected z."""
        if not math.isnan(self.alt_prev):
            self.alt_ref = self.alt_prev
            self.z_ref = z_filter

    def floor_height(self) -> float:
        """World height (m) of the floor under the anchor, or nan before the first reading."""
        return self.z_ref - self.alt_ref

    def height(self) -> float:
        """The height (m, world) the ultrasound implies at its newest reading, or nan."""
        return self.z_ref + (self.alt_prev - self.alt_ref)

    def _integrate_accel(self, sample: NavdataSample) -> None:
        t = sample.t_capture
        if not math.isnan(self.t_acc):
            dt = min(max(t - self.t_acc, 0.0), 0.1)
            cr, sr = math.cos(sample.roll), math.sin(sample.roll)
            cp, sp = math.cos(sample.pitch), math.sin(sample.pitch)
            # World-vertical component of the body specific force: row 3 of body_to_world.
            a_up = -sp * sample.ax + cp * sr * sample.ay + cp * cr * sample.az - GRAVITY
            self.v_acc = (self.v_acc + a_up * dt) * max(0.0, 1.0 - dt / self.accel_leak_s)
        self.t_acc = t

    def observe(self, sample: NavdataSample, z_pred: float, vz_pred: float, vz_std: float,
                alt_std: float) -> tuple[str, float, float]:
        """Decide on the altitude of ``sample`` given the predicted ``z`` (m) and ``vz`` (m/s),
        the standard deviations of ``vz`` and of one reading (m).

        Returns (decision, observed z in m or nan, dv): ``dv`` (m/s) is the vertical velocity
        change the model missed, non-zero for MOTION and KICK.
        """
        self._integrate_accel(sample)
        alt = sample.altitude
        if not 0.0 < alt <= self.max_range:
            return AltitudeDecision.NONE, math.nan, 0.0
        if math.isnan(self.alt_prev):
            self.alt_ref, self.z_ref = alt, z_pred
            self.alt_prev, self.t_prev, self.seq_prev = alt, sample.t_capture, sample.seq
            return AltitudeDecision.NONE, math.nan, 0.0
        if alt == self.alt_prev and sample.seq - self.seq_prev < self.repeat_packets:
            return AltitudeDecision.NONE, math.nan, 0.0
        dt = max(sample.t_capture - self.t_prev, 1e-3)
        limit = self.step_threshold + 3.0 * vz_std * dt
        if not math.isnan(self.pending):
            # Second reading after an unexplained jump (t_prev is still the last good reading's).
            before, self.pending = self.pending, math.nan
            self.alt_prev, self.t_prev, self.seq_prev = alt, sample.t_capture, sample.seq
            if abs(alt - before - vz_pred * dt) <= limit:
                self.outliers += 1
                return AltitudeDecision.NORMAL, self.z_ref + (alt - self.alt_ref), 0.0
            self.floor_steps += 1
            self.alt_ref, self.z_ref = alt, z_pred
            return AltitudeDecision.FLOOR_STEP, math.nan, 0.0
        jump = alt - self.alt_prev
        residual = jump - vz_pred * dt
        z_obs = self.z_ref + (alt - self.alt_ref)
        expected = 3.0 * math.sqrt((vz_std * dt) ** 2 + 2.0 * alt_std * alt_std)
        if abs(residual) <= max(expected, 0.0) or abs(residual) <= limit:
            self.alt_prev, self.t_prev, self.seq_prev = alt, sample.t_capture, sample.seq
            if abs(residual) <= expected:
                return AltitudeDecision.NORMAL, z_obs, 0.0
            # Off the prediction, but less than a floor step: the drone moved in a way the model
            # did not predict (wind, a slow push, the end of a kick).
            return AltitudeDecision.MOTION, z_obs, residual / dt
        v_acc = self.v_acc
        if abs(v_acc) >= self.kick_min_speed and (
            abs(jump - (vz_pred + v_acc) * dt) <= limit or abs(jump - v_acc * dt) <= limit
        ):
            self.alt_prev, self.t_prev, self.seq_prev = alt, sample.t_capture, sample.seq
            self.kicks += 1
            return AltitudeDecision.KICK, z_obs, residual / dt
        # Unexplained: hold it, the next reading tells an outlier from a floor step.
        self.pending = self.alt_prev
        self.alt_prev, self.seq_prev = alt, sample.seq  # t_prev stays the last good reading's
        return AltitudeDecision.NONE, math.nan, 0.0


class NavdataObserver:
    """Turns a navdata packet into a stacked EKF measurement (see the module docstring).

    Parameters
    ----------
    noise : MeasurementNoise
        Standard deviations.
    altitude : AltitudeObserver, optional
        The floor-step logic (its options).
    yaw_reanchor : float
        Yaw innovation (rad) above which the yaw anchor is reset instead of observed (tum: 10 deg).
    yaw_rate_window_s : float
        Window (s) over which the navdata yaw is differentiated while a pose source tracks.
    """

    def __init__(self, noise: MeasurementNoise, *, altitude: AltitudeObserver | None = None,
                 yaw_reanchor: float = math.radians(10.0), yaw_rate_window_s: float = 0.05) -> None:
        self.noise = noise
        self.altitude = altitude or AltitudeObserver()
        self.yaw_reanchor = yaw_reanchor
        self.yaw_nav_ref = math.nan
        self.yaw_filter_ref = math.nan
        self.yaw_var_ref = 0.0  # variance of yaw_filter_ref (rad^2)
        self.t_yaw_ref = 0.0  # when the anchor was taken (s)
        self.yaw_rate_window_s = yaw_rate_window_s
        self.yaw_rate_ref = math.nan  # navdata yaw at the start of the rate window (rad)
        self.t_rate_ref = math.nan
        self._yaw_nav_last = math.nan
        self.reanchors_by_pose = 0
        self.last_altitude_decision = AltitudeDecision.NONE
        self._layouts: dict[tuple[bool, bool, bool], tuple[NDArray[np.intp], NDArray[np.float64],
                                                          tuple[int, ...]]] = {}

    def reset(self) -> None:
        self.altitude.reset()
        self.yaw_nav_ref = self.yaw_filter_ref = self._yaw_nav_last = math.nan
        self.yaw_rate_ref = self.t_rate_ref = math.nan
        self.yaw_var_ref = self.t_yaw_ref = 0.0

    def snapshot(self) -> tuple:
        return (self.altitude.snapshot(), self.yaw_nav_ref, self.yaw_filter_ref, self.yaw_var_ref,
                self.t_yaw_ref, self._yaw_nav_last, self.yaw_rate_ref, self.t_rate_ref)

    def restore(self, state: tuple) -> None:
        (alt_state, self.yaw_nav_ref, self.yaw_filter_ref, self.yaw_var_ref, self.t_yaw_ref,
         self._yaw_nav_last, self.yaw_rate_ref, self.t_rate_ref) = state
        self.altitude.restore(alt_state)

    def _anchor_yaw(self, yaw_nav: float, yaw_filter: float, yaw_var: float, t: float) -> None:
        self.yaw_nav_ref, self.yaw_filter_ref, self.yaw_var_ref, self.t_yaw_ref = (
            yaw_nav, yaw_filter, yaw_var, t)

    def check_pose(self, z_pose: float, z_var: float, z_filter: float) -> None:
        """After a pose correction: move the altitude anchor to the corrected ``z_filter`` (m) if
        the pose's ``z_pose`` (m, variance ``z_var``) disagrees with the ultrasound height by more
        than 3 sigma (a wrong floor-step decision)."""
        h = self.altitude.height()
        if not math.isnan(h) and abs(h - z_pose) > 3.0 * math.sqrt(z_var + self.noise.altitude**2):
            self.altitude.reanchor(z_filter)
            self.reanchors_by_pose += 1

    def _layout(self, tracking: bool, yaw_row: int, has_z: bool, landed: bool, flow: bool = True):
        key = (tracking, yaw_row, has_z, landed, flow)
        layout = self._layouts.get(key)
        if layout is None:
            n = self.noise
            v_var = n.nav_velocity**2 * (n.nav_velocity_tracking_factor if tracking else 1.0)
            if not flow:
                v_var = max(v_var, _NO_FLOW_VELOCITY_STD**2)
            index = [VX, VY, ROLL, PITCH]
            var = [v_var, v_var, n.nav_tilt**2, n.nav_tilt**2]
            angle_rows: tuple[int, ...] = ()
            if yaw_row == YAW:
                angle_rows = (len(index),)
            if yaw_row:
                index.append(yaw_row)
                var.append(0.0)  # set per packet (anchor age, rate window)
            if has_z:  # only the floor height of a landed drone
                index.append(Z)
                var.append(n.altitude**2)
            if landed:
                index.append(VZ)
                var.append(_LANDED_VZ_STD**2)
            layout = (np.array(index, dtype=np.intp), np.diag(var), angle_rows)
            self._layouts[key] = layout
        return layout

    def measure(self, sample: NavdataSample, x: NDArray[np.float64], vz_std: float, yaw_var: float,
                *, tracking: bool) -> NavMeasurement:
        """The measurement of ``sample`` against the predicted state ``x`` (10,) at its capture time.

        ``vz_std`` is the predicted standard deviation of ``vz`` (m/s), ``yaw_var`` the predicted
        variance of yaw (rad^2); ``tracking`` is True while
        a pose source is correcting the filter (the velocity variance is then multiplied by
        ``noise.nav_velocity_tracking_factor``, as tum does).
        """
        yaw = float(x[YAW])
        c, s = math.cos(yaw), math.sin(yaw)
        # Body horizontal velocity to the world with the filter yaw (eq. 3.7).
        values = [c * sample.vx - s * sample.vy, s * sample.vx + c * sample.vy,
                  sample.roll, sample.pitch]
        t = sample.t_capture
        n = self.noise
        yaw_row, yaw_row_var = 0, 0.0
        if tracking:
            # A pose source owns the absolute yaw: the navdata yaw, differentiated over a window,
            # observes the yaw rate (thesis eq. 3.7).
            self.yaw_nav_ref = math.nan
            if math.isnan(self.t_rate_ref) or t < self.t_rate_ref:
                self.yaw_rate_ref, self.t_rate_ref = sample.yaw, t
            elif t - self.t_rate_ref >= self.yaw_rate_window_s:
                span = t - self.t_rate_ref
                values.append(math.remainder(sample.yaw - self.yaw_rate_ref, _TWO_PI) / span)
                yaw_row = YAW_RATE
                yaw_row_var = 2.0 * n.nav_yaw**2 / (span * span) + n.nav_yaw_drift**2
                self.yaw_rate_ref, self.t_rate_ref = sample.yaw, t
        else:
            # Yaw as an increment from the anchor (tum without PTAM).
            self.t_rate_ref = math.nan
            if math.isnan(self.yaw_nav_ref):
                self._anchor_yaw(sample.yaw, yaw, yaw_var, t)
            yaw_obs = self.yaw_filter_ref + math.remainder(sample.yaw - self.yaw_nav_ref, _TWO_PI)
            if abs(math.remainder(yaw_obs - yaw, _TWO_PI)) < self.yaw_reanchor:
                values.append(yaw_obs)
                yaw_row = YAW
                # the anchor's own uncertainty and the drift since it was taken
                drift = n.nav_yaw_drift * (t - self.t_yaw_ref)
                yaw_row_var = n.nav_yaw**2 + self.yaw_var_ref + drift * drift
            else:
                self._anchor_yaw(sample.yaw, yaw, yaw_var, t)
        self._yaw_nav_last = sample.yaw
        decision, alt_z, alt_dv = self.altitude.observe(sample, float(x[Z]), float(x[VZ]), vz_std,
                                                        self.noise.altitude)
        self.last_altitude_decision = decision
        landed = sample.control_state not in _AIRBORNE
        has_z = False
        if landed:
            # On the floor: vz = 0, and z = the floor when the ultrasound is below its range.
            if math.isnan(alt_z):
                floor = self.altitude.floor_height()
                has_z = not math.isnan(floor)
                if has_z:
                    values.append(floor)
            values.append(0.0)
        flow = landed or bool(int(sample.state) & _VISION_BIT)
        index, R, angle_rows = self._layout(tracking, yaw_row, has_z, landed, flow)
        if yaw_row:
            R = R.copy()
            R[4, 4] = yaw_row_var
        # tuple.__new__: NavMeasurement(...) without namedtuple's Python-level __new__ (200 Hz)
        return tuple.__new__(NavMeasurement, (np.array(values), index, R, angle_rows, alt_z,
                                              self.noise.altitude, alt_dv))
