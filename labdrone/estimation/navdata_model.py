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
- a turn the model did not predict (a hand turning the drone, thesis §3.8.1's yaw kicks): the
  navdata yaw is the gyro's integral, good to a fraction of a degree over seconds, so a navdata
  yaw that moves continuously away from the filter's is the drone turning. Both rules above would
  lose it: in the stack its residual gates the whole packet away, and without a pose source the
  10 deg re-anchor freezes the filter's error (the altitude's floor-step trap, for yaw). When the
  residual is beyond 3 sigma and ``turn_min_deg`` (rate: ``turn_min_deg_s``) and the navdata yaw
  moved continuously (no packet-to-packet step above ``turn_max_rate_deg_s``), the yaw the
  gyro implies (the filter's yaw at the window's or anchor's start plus the navdata increment)
  is taken out of the stack (`NavMeasurement.turn_yaw`) and applied on its own after
  ``var(yaw)`` is raised by the squared residual, outside the gate, as a vertical kick's height is;
  a step of the navdata yaw itself still re-anchors (tum). When the pose source stops tracking,
  the yaw anchor is the filter's yaw after its last pose and the navdata yaw then
  (`NavdataObserver.note_pose`), not the filter's yaw at that moment: a turn under way when the
  pose source was lost (the yaw-rate row lags an unpredicted turn) is then not frozen into it;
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
or by a pose source's z (`NavdataObserver.check_pose`, below).

The ultrasound anchor is an estimate with a variance, calibrated by the pose sources.
An anchored height is the true height plus the anchor's error, a constant between floor steps, not
white noise; the EKF, told it is white, reads a constant disagreement with a tight pose source as
motion: the poses (delayed ~75 ms) put z at their level, the 200 Hz ultrasound readings after the
newest pose pull it back towards theirs, and with ``P[z, vz]`` large against ``P[z, z]`` each pull
lands mostly in ``vz``: a 4 cm offset against the pad's 1 mm poses, left uncalibrated, holds ``vz``
at -0.5 m/s over a hovering drone (tests/estimation/test_height_sources.py). So each accepted pose is a
measurement of the anchor, ``z_ref + (z_pose - height)``, in a scalar Kalman filter whose state is
``z_ref`` (variance ``var_ref``: the filter's ``var(z)`` when the anchor is taken, growing by
``anchor_drift**2`` per second; `AltitudeObserver.calibrate`). ``height`` is a smoothed reading
(an alpha filter, a ninth of one reading's variance) and the poses within a correlation time
(1 s) count as one measurement, because a source's z errors are biases of its own (a landmark
stored off, a map's scale) that averaging its poses does not remove. The two levels are then
weighted by their variances: a tight source (the pad's 1 mm) owns the anchor within a few poses
and the ultrasound continues at its level, so the two agree and ``vz`` stays unbiased; a loose one
(the up-to-scale world poses, 8 cm) moves it over tens of seconds. A pose beyond 3 sigma of the
anchor is not used (one bad pose must not move it), unless ``reanchor_after`` of them in a row
are off to the same side, or the pose re-locked the filter: then the anchor was wrong (a wrong
floor-step decision, a new source's level) and moves to the corrected ``z`` at once.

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
# Weight of a new reading in AltitudeObserver's smoothed reading: an alpha filter whose noise
# variance is w / (2 - w) = 1/9 of one reading's, with a lag of (1 - w) / w = 4 readings (20 ms
# at 200 Hz, the delay between two poses is 33 ms).
_AVG_WEIGHT = 0.2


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
    turn_yaw: float = math.nan  # a turn the model missed: the yaw (rad) the gyro implies, else nan
    turn_var: float = 0.0  # its variance (rad^2)
    turn_dv: float = 0.0  # its residual (rad): var(yaw) is raised by its square before it is applied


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
    reading does not become a bias). The anchor ``z_ref`` has a variance (``var_ref``: the
    filter's ``var(z)`` when it was taken, growing with ``anchor_drift``); a pose source that
    holds z calibrates it (`calibrate`, a scalar Kalman update), and one that shows it wrong moves
    it (`reanchor`; see the module docstring): a wrong decision is undone by the poses.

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
    anchor_drift : float
        Random-walk rate (m/sqrt(s)) of the anchor's error: the floor's unevenness under a moving
        drone, the slant range of a tilted one. It keeps the anchor's variance from collapsing
        under a long run of tight poses, so a later source still moves it (module docstring).
    reanchor_after : int
        Consecutive poses off the anchor by more than 3 sigma, to the same side, that move it.
    pose_correlation_s : float
        Time (s) over which a pose source's z errors are taken as one (`calibrate`).
    """

    def __init__(self, *, step_threshold: float = 0.11, accel_leak_s: float = 0.5,
                 kick_min_speed: float = 0.3, repeat_packets: int = 8,
                 max_range: float = 6.0, anchor_drift: float = 0.003,
                 reanchor_after: int = 3, pose_correlation_s: float = 1.0) -> None:
        self.step_threshold = step_threshold
        self.accel_leak_s = accel_leak_s
        self.kick_min_speed = kick_min_speed
        self.repeat_packets = repeat_packets
        self.max_range = max_range
        self.anchor_drift = anchor_drift
        self.reanchor_after = reanchor_after
        self.pose_correlation_s = pose_correlation_s
        self.reset()

    @classmethod
    def thesis_rule(cls, **options: float) -> AltitudeObserver:
        """The thesis' (and tum_ardrone's) rule, §3.8.1: an ultrasound change over the threshold
        between two readings is never motion, only a floor step (or a one-reading outlier); the
        accelerometer is not asked (``kick_min_speed = inf``). A vertical kick then shifts the
        anchor by the kick and the height estimate stays off by it (Figs. 3.23, 3.26).
        `labdrone experiment z-kick` flies a shadow estimator with it beside LabDrone's rule."""
        return cls(**{**options, "kick_min_speed": math.inf})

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
        self.var_ref = 0.0  # variance of z_ref (m^2) at t_ref (s)
        self.t_ref = math.nan
        self.off_streak = 0  # consecutive poses off the anchor by > 3 sigma; signed by the side
        self.alt_avg = math.nan  # smoothed reading at t_prev (m; see `observe`)
        self.var_avg = 0.0  # its variance (m^2)

    def snapshot(self) -> tuple:
        return (self.alt_ref, self.z_ref, self.alt_prev, self.t_prev, self.seq_prev, self.v_acc,
                self.t_acc, self.floor_steps, self.kicks, self.outliers, self.pending,
                self.var_ref, self.t_ref, self.off_streak, self.alt_avg, self.var_avg)

    def restore(self, state: tuple) -> None:
        (self.alt_ref, self.z_ref, self.alt_prev, self.t_prev, self.seq_prev, self.v_acc,
         self.t_acc, self.floor_steps, self.kicks, self.outliers, self.pending,
         self.var_ref, self.t_ref, self.off_streak, self.alt_avg, self.var_avg) = state

    def _anchor(self, alt: float, z: float, z_var: float, t: float) -> None:
        self.alt_ref, self.z_ref, self.var_ref, self.t_ref = alt, z, z_var, t

    def anchor_variance(self, t: float) -> float:
        """Variance (m^2) of the anchor at time ``t`` (s): ``var_ref`` plus the drift since."""
        if math.isnan(self.t_ref):
            return self.var_ref
        return self.var_ref + self.anchor_drift**2 * max(t - self.t_ref, 0.0)

    def reanchor(self, z_filter: float, z_var: float = 0.0, t: float = math.nan) -> None:
        """Continue the increments from ``z_filter`` (m, variance ``z_var``) at time ``t`` (s):
        called after a pose corrected z."""
        if not math.isnan(self.alt_prev):
            self._anchor(self.alt_prev, z_filter, z_var, self.t_ref if math.isnan(t) else t)
            self.off_streak = 0

    def calibrate(self, t: float, z_pose: float, z_var: float, vz: float) -> str:
        """Use a pose's ``z_pose`` (m, variance ``z_var``) at ``t`` (s) as a measurement of the
        anchor (module docstring), compared with the smoothed reading ``alt_avg`` (variance
        ``var_avg``, see `observe`) carried to ``t`` by ``vz`` (m/s).

        A pose source's z error is not white: a landmark stored off, a map's scale and
        alignment, are biases common to its poses. The poses within ``pose_correlation_s`` of
        each other count as one measurement: each one's variance is ``z_var`` times the number of
        poses in that time (from the interval since the previous calibration), so averaging a
        source's poses never makes the anchor surer than one of them within a correlation time,
        and the information per second does not depend on the pose rate. A tight source (the
        pad's 1 mm) still owns the anchor in a few poses; a loose one (the world's 8 cm) moves it
        over tens of seconds.

        Returns "none" (no reading to compare, or a jump held as pending), "update" (the anchor
        moved by the Kalman gain), "outlier" (beyond 3 sigma: not used) or "reanchor" (the
        ``reanchor_after``-th outlier in a row to the same side: the caller moves the anchor).
        """
        if math.isnan(self.alt_avg) or not math.isnan(self.pending):
            return "none"
        dt = t - self.t_prev
        implied = z_pose - (self.alt_avg + vz * dt - self.alt_ref)  # the anchor the pose implies
        var = self.anchor_variance(t)
        interval = t - self.t_ref if not math.isnan(self.t_ref) else math.inf
        n_corr = max(1.0, self.pose_correlation_s / max(interval, 1e-3))
        innovation = implied - self.z_ref
        if innovation * innovation > 9.0 * (var + z_var + self.var_avg):
            side = 1 if innovation > 0.0 else -1
            self.off_streak = self.off_streak + side if self.off_streak * side > 0 else side
            return "reanchor" if abs(self.off_streak) >= self.reanchor_after else "outlier"
        self.off_streak = 0
        s = var + z_var * n_corr + self.var_avg
        k = var / s
        self.z_ref += k * innovation
        self.var_ref, self.t_ref = (1.0 - k) * var, t
        return "update"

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
                alt_std: float, z_var: float = 0.0) -> tuple[str, float, float]:
        """Decide on the altitude of ``sample`` (`_decide`, same arguments and result) and keep
        the smoothed reading `calibrate` compares poses with.

        ``alt_avg`` is an alpha filter of the readings (weight ``_AVG_WEIGHT``), carried from one
        reading to the next by ``vz_pred``; ``var_avg`` its variance: the readings' noise, shrunk
        by the averaging, plus the carried ``vz``'s (``vz_std * dt``)^2. A reading that is not
        normal (motion, kick, floor step, the first) restarts it.
        """
        t_before = self.t_prev
        result = self._decide(sample, z_pred, vz_pred, vz_std, alt_std, z_var)
        decision = result[0]
        if decision == AltitudeDecision.NORMAL and not math.isnan(self.alt_avg):
            dt = max(self.t_prev - t_before, 0.0)
            w = _AVG_WEIGHT
            pred = self.alt_avg + vz_pred * dt
            var = self.var_avg + (vz_std * dt) ** 2
            self.alt_avg = pred + w * (self.alt_prev - pred)
            self.var_avg = (1.0 - w) ** 2 * var + w * w * alt_std * alt_std
        elif decision != AltitudeDecision.NONE or (
                math.isnan(self.alt_avg) and not math.isnan(self.alt_prev)):  # restart, or the first
            self.alt_avg, self.var_avg = self.alt_prev, alt_std * alt_std
        return result

    def _decide(self, sample: NavdataSample, z_pred: float, vz_pred: float, vz_std: float,
                alt_std: float, z_var: float = 0.0) -> tuple[str, float, float]:
        """Decide on the altitude of ``sample`` given the predicted ``z`` (m) and ``vz`` (m/s),
        the standard deviations of ``vz`` and of one reading (m); ``z_var`` (m^2) is the predicted
        variance of z, the anchor's variance when one is taken here.

        Returns (decision, observed z in m or nan, dv): ``dv`` (m/s) is the vertical velocity
        change the model missed, non-zero for MOTION and KICK.
        """
        self._integrate_accel(sample)
        alt = sample.altitude
        if not 0.0 < alt <= self.max_range:
            return AltitudeDecision.NONE, math.nan, 0.0
        if math.isnan(self.alt_prev):
            self._anchor(alt, z_pred, z_var, sample.t_capture)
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
            self._anchor(alt, z_pred, z_var, sample.t_capture)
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
    turn_min_deg, turn_min_deg_s : float
        Smallest yaw (deg) / yaw-rate (deg/s) residual taken as a turn the model missed (module
        docstring); below, the usual gate decides.
    turn_max_rate_deg_s : float
        A navdata yaw step between two packets faster than this is a jump of the navdata yaw
        itself (re-anchored), not a turn.
    """

    def __init__(self, noise: MeasurementNoise, *, altitude: AltitudeObserver | None = None,
                 yaw_reanchor: float = math.radians(10.0), yaw_rate_window_s: float = 0.05,
                 turn_min_deg: float = 3.0, turn_min_deg_s: float = 20.0,
                 turn_max_rate_deg_s: float = 720.0) -> None:
        self.turn_min = math.radians(turn_min_deg)
        self.turn_min_rate = math.radians(turn_min_deg_s)
        self.turn_max_rate = math.radians(turn_max_rate_deg_s)
        self.yaw_filter_rate_ref = math.nan  # filter yaw at the start of the rate window (rad)
        self._t_nav_last = math.nan
        self.turns = 0  # packets whose yaw was applied as a turn the model missed
        self.pose_anchor: tuple[float, float, float, float] | None = None  # (nav yaw, filter yaw, var, t) at the last pose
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
        self.last_anchor_decision = "none"
        self.last_altitude_decision = AltitudeDecision.NONE
        self._layouts: dict[tuple[bool, bool, bool], tuple[NDArray[np.intp], NDArray[np.float64],
                                                          tuple[int, ...]]] = {}

    def reset(self) -> None:
        self.altitude.reset()
        self.yaw_nav_ref = self.yaw_filter_ref = self._yaw_nav_last = math.nan
        self.yaw_rate_ref = self.t_rate_ref = math.nan
        self.yaw_var_ref = self.t_yaw_ref = 0.0
        self.yaw_filter_rate_ref = self._t_nav_last = math.nan
        self.turns = 0
        self.pose_anchor = None

    def snapshot(self) -> tuple:
        return (self.altitude.snapshot(), self.yaw_nav_ref, self.yaw_filter_ref, self.yaw_var_ref,
                self.t_yaw_ref, self._yaw_nav_last, self.yaw_rate_ref, self.t_rate_ref,
                self.yaw_filter_rate_ref, self._t_nav_last, self.turns, self.pose_anchor)

    def restore(self, state: tuple) -> None:
        (alt_state, self.yaw_nav_ref, self.yaw_filter_ref, self.yaw_var_ref, self.t_yaw_ref,
         self._yaw_nav_last, self.yaw_rate_ref, self.t_rate_ref,
         self.yaw_filter_rate_ref, self._t_nav_last, self.turns, self.pose_anchor) = state
        self.altitude.restore(alt_state)

    def note_pose(self, yaw_filter: float, yaw_var: float, t: float) -> None:
        """A pose corrected the filter at ``t`` (s) to ``yaw_filter`` (rad, variance ``yaw_var``): the
        yaw anchor to take once no pose source tracks (module docstring)."""
        if not math.isnan(self._yaw_nav_last):
            self.pose_anchor = (self._yaw_nav_last, yaw_filter, yaw_var, t)

    def _anchor_yaw(self, yaw_nav: float, yaw_filter: float, yaw_var: float, t: float) -> None:
        self.yaw_nav_ref, self.yaw_filter_ref, self.yaw_var_ref, self.t_yaw_ref = (
            yaw_nav, yaw_filter, yaw_var, t)

    def check_pose(self, z_pose: float, z_var: float, z_filter: float, *, t: float = math.nan,
                   vz: float = 0.0, z_filter_var: float = 0.0, confirmed: bool = False) -> str:
        """After a pose correction at ``t`` (s): calibrate the altitude anchor with the pose's
        ``z_pose`` (m, variance ``z_var``; `AltitudeObserver.calibrate`), or move it to the
        corrected ``z_filter`` (m, variance ``z_filter_var``) when the pose shows the anchor
        wrong: ``reanchor_after`` poses in a row off by more than 3 sigma to the same side, or
        one that re-locked the filter (``confirmed``). ``vz`` (m/s): the filter's, to carry the
        newest reading to ``t``.

        Returns the anchor's decision: "none", "update", "outlier" or "reanchor".
        """
        alt = self.altitude
        if math.isnan(t):
            t = alt.t_prev
        decision = alt.calibrate(t, z_pose, z_var, vz)
        if decision == "reanchor" or (confirmed and decision == "outlier"):
            alt.reanchor(z_filter, z_filter_var, t)
            self.reanchors_by_pose += 1
            decision = "reanchor"
        self.last_anchor_decision = decision
        return decision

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

    def _continuous(self, sample: NavdataSample) -> bool:
        """Whether the navdata yaw moved from the previous packet no faster than a turn can."""
        if math.isnan(self._yaw_nav_last) or math.isnan(self._t_nav_last):
            return False
        dt = max(sample.t_capture - self._t_nav_last, 1e-3)
        return abs(math.remainder(sample.yaw - self._yaw_nav_last, _TWO_PI)) <= self.turn_max_rate * dt

    def measure(self, sample: NavdataSample, x: NDArray[np.float64], vz_std: float, yaw_var: float,
                *, tracking: bool, z_var: float = 0.0, yaw_rate_var: float = 0.0) -> NavMeasurement:
        """The measurement of ``sample`` against the predicted state ``x`` (10,) at its capture time.

        ``vz_std`` is the predicted standard deviation of ``vz`` (m/s), ``yaw_var`` the predicted
        variance of yaw (rad^2); ``tracking`` is True while
        a pose source is correcting the filter (the velocity variance is then multiplied by
        ``noise.nav_velocity_tracking_factor``, as tum does); ``z_var`` the predicted variance of
        z (m^2), the variance of an altitude anchor taken at this packet; ``yaw_rate_var`` the
        predicted variance of the yaw rate ((rad/s)^2), for the unpredicted-turn test.
        """
        yaw = float(x[YAW])
        c, s = math.cos(yaw), math.sin(yaw)
        # Body horizontal velocity to the world with the filter yaw (eq. 3.7).
        values = [c * sample.vx - s * sample.vy, s * sample.vx + c * sample.vy,
                  sample.roll, sample.pitch]
        t = sample.t_capture
        n = self.noise
        yaw_row, yaw_row_var = 0, 0.0
        turn_yaw, turn_var, turn_dv = math.nan, 0.0, 0.0
        continuous = self._continuous(sample)
        if tracking:
            # A pose source owns the absolute yaw: the navdata yaw, differentiated over a window,
            # observes the yaw rate (thesis eq. 3.7).
            self.yaw_nav_ref = math.nan
            if math.isnan(self.t_rate_ref) or t < self.t_rate_ref:
                self.yaw_rate_ref, self.t_rate_ref, self.yaw_filter_rate_ref = sample.yaw, t, yaw
            elif t - self.t_rate_ref >= self.yaw_rate_window_s:
                span = t - self.t_rate_ref
                turned = math.remainder(sample.yaw - self.yaw_rate_ref, _TWO_PI)
                rate_var = 2.0 * n.nav_yaw**2 / (span * span) + n.nav_yaw_drift**2
                residual = turned / span - float(x[YAW_RATE])
                if (continuous and abs(residual) > self.turn_min_rate
                        and residual * residual > 9.0 * (rate_var + yaw_rate_var)):
                    # a turn the model missed: the yaw the gyro implies, applied on its own
                    turn_yaw = self.yaw_filter_rate_ref + turned
                    turn_var = 2.0 * n.nav_yaw**2
                    turn_dv = math.remainder(turn_yaw - yaw, _TWO_PI)
                else:
                    values.append(turned / span)
                    yaw_row = YAW_RATE
                    yaw_row_var = rate_var
                self.yaw_rate_ref, self.t_rate_ref = sample.yaw, t
                self.yaw_filter_rate_ref = yaw if math.isnan(turn_yaw) else turn_yaw
        else:
            # Yaw as an increment from the anchor (tum without PTAM).
            self.t_rate_ref = math.nan
            if math.isnan(self.yaw_nav_ref):
                if self.pose_anchor is not None:  # the filter's yaw after its last pose (docstring)
                    self._anchor_yaw(*self.pose_anchor)
                    self.pose_anchor = None
                else:
                    self._anchor_yaw(sample.yaw, yaw, yaw_var, t)
            yaw_obs = self.yaw_filter_ref + math.remainder(sample.yaw - self.yaw_nav_ref, _TWO_PI)
            residual = math.remainder(yaw_obs - yaw, _TWO_PI)
            # the anchor's own uncertainty and the drift since it was taken
            drift = n.nav_yaw_drift * (t - self.t_yaw_ref)
            obs_var = n.nav_yaw**2 + self.yaw_var_ref + drift * drift
            if continuous and abs(residual) > self.turn_min and residual * residual > 9.0 * (obs_var + yaw_var):
                turn_yaw, turn_var, turn_dv = yaw_obs, obs_var, residual  # a turn the model missed
            elif abs(residual) < self.yaw_reanchor:
                values.append(yaw_obs)
                yaw_row = YAW
                yaw_row_var = obs_var
            else:
                self._anchor_yaw(sample.yaw, yaw, yaw_var, t)
        if not math.isnan(turn_yaw):
            self.turns += 1
        self._yaw_nav_last, self._t_nav_last = sample.yaw, t
        decision, alt_z, alt_dv = self.altitude.observe(sample, float(x[Z]), float(x[VZ]), vz_std,
                                                        self.noise.altitude, z_var)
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
                                              self.noise.altitude, alt_dv, turn_yaw, turn_var, turn_dv))
