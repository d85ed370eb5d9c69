"""The estimator service the executive drives each tick: EKF + delay compensation (thesis §3.4.2).

Every sensor sample carries its capture time; commands take effect ``control_delay_s`` after they
are sent. The estimator keeps, for the last ``horizon_s`` seconds, every measurement it applied
(navdata packets, world visual poses, object poses) in capture-time order, each with a checkpoint
of the filter after it. A measurement that arrives late (a visual pose is ~75 ms old, navdata
~40 ms) is inserted at its capture time: the filter is restored from the checkpoint before it and
the later measurements are re-filtered (the thesis' "reapplying the Kalman prediction and
observation step", tum's equivalent of running the main filter behind real time). Measurements
are applied lazily, when the state is asked for (`state`, `predict`, the statistics): the packets
that arrived in a tick are then filtered once, after that tick's visual pose is in place, and
only those already applied at an earlier tick are filtered again. Between
measurements the filter predicts with the commands that were in effect, in steps of at most
``max_step_s`` (tum: 10 ms). `predict` then gives the state at "now + command delay" for the
autopilot by pure prediction from the newest measurement, without touching the filter.

Defined behaviour at the limits:
- buffers are bounded: measurements older than ``horizon_s`` before the newest are forgotten (their
  checkpoint becomes the base); a measurement arriving more than ``horizon_s`` older than the
  newest one (or older than the base) is dropped and counted (``late_dropped``);
- if `predict` is asked for a time more than ``max_lag_s`` beyond the filter (navdata stopped, or
  the caller fell behind), the filter itself is pushed forward by prediction to that time minus
  the command delay, and everything before is dropped (tum pushes its filter forward past 500 ms);
  counted in ``pushed_forward``.

Localisation sources (thesis §3.7.3): "world" (the visual map, after alignment and once the map
scale is good, or at once with a known metric scale), "object" (instrument/pad by homography),
"face" (PnP) or any label the caller gives. `corrections` records which source corrected the filter
when; `active_source` is the source of the newest accepted pose if it is younger than
``tracking_timeout_s``. A source whose poses are gated ``relock_after`` times in a row is accepted
ungated on the next one if that pose and the ``relock_after`` before it agree with each other (their
innovations show one common offset: `Estimator._relock_consistent`), after the covariance of the
pose components is opened by the squared innovation (the filter was overconfident): it re-locks the
filter, e.g. after a wrong floor-step decision, a fast-drifting navdata yaw, or when the executive
switches sources whose frames disagree by a landmark error. A burst of outliers, however long,
does not agree with itself and stays gated.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..drone.types import Command, NavdataSample, VisualPose
from .ekf import DroneEkf, gate_threshold
from labdrone.geometry import (BOTTOM_CAMERA_TO_BODY_ROTATION, FRONT_CAMERA_TO_BODY_ROTATION, Mat4,
                     camera_to_body, pose_to_transform)
from .map_alignment import MapAlignment
from .model import PITCH, ROLL, STATE_DIM, VZ, YAW, YAW_RATE, Z, ProcessNoise, command_vector
from .navdata_model import AltitudeObserver, NavdataObserver
from .noise import MeasurementNoise
from .object_pose import object_pose_observation
from .params import PredictionParams
from .scale import MapScaleEstimator
from .state import StateEstimate

__all__ = ["Correction", "EstimatorConfig", "Estimator", "check_time"]

_POSE_INDEX = np.array([0, 1, 2, ROLL, PITCH, YAW], dtype=np.intp)
_POSE_ANGLE_ROWS = (3, 4, 5)
_POSE_INDEX.setflags(write=False)
_NAV, _POSE = 0, 1


@dataclass(frozen=True)
class EstimatorConfig:
    """Timing and robustness options of `Estimator` (s unless stated)."""

    control_delay_s: float = 0.1  # tum default; command sent -> command acting on the drone
    max_step_s: float = 0.01  # longest prediction step between measurements (tum: 10 ms)
    lookahead_step_s: float = 0.05  # longest step of the blind look-ahead in `Estimator.predict`
    horizon_s: float = 0.5  # how late a measurement may arrive and still be applied
    max_lag_s: float = 0.5  # filter pushed forward when `predict` asks further ahead than this
    tracking_timeout_s: float = 0.5  # a pose source "tracks" while it corrected within this
    relock_after: int = 5  # gated poses of one source in a row -> next one re-locks, if they agree
    gate_probability: float = 0.9999
    max_commands: int = 512
    max_pending: int = 400  # measurements held unapplied before the filter catches up anyway


@dataclass(frozen=True)
class Correction:
    """One pose correction: when (capture time, s), which source, and whether it was applied."""

    t: float
    source: str
    accepted: bool
    mahalanobis2: float


def check_time(where: str, t: float) -> float:
    """A finite time (s) as float, or ValueError naming ``where``."""
    value = float(t)
    if not math.isfinite(value):
        raise ValueError(f"{where}: time must be a finite number of seconds; got {t!r}")
    return value


def _check_type(where: str, value: object, kind: type) -> None:
    if not isinstance(value, kind):
        raise TypeError(f"{where}: expected a {kind.__module__}.{kind.__name__}; got {type(value).__name__}")


def _initial_covariance() -> NDArray[np.float64]:
    # Position and yaw define the world frame at start (pad centre, initial heading): known well.
    return np.diag([0.01**2, 0.01**2, 0.05**2, 0.1**2, 0.1**2, 0.1**2,
                    0.05**2, 0.05**2, 0.01**2, 0.05**2])


class Estimator:
    """EKF with delay compensation, map alignment and map-scale estimation.

    Parameters (keyword-only)
    ----------
    params : PredictionParams
        Command-model constants.
    process_noise : ProcessNoise
    noise : MeasurementNoise
        Per-source measurement noise (navdata and world visual pose; object poses bring theirs).
    front_camera_to_body, bottom_camera_to_body : ndarray (4, 4)
        Camera extrinsics. Defaults: front camera 0.2 m ahead of the body centre with
        FRONT_CAMERA_TO_BODY_ROTATION, bottom camera under the centre with
        BOTTOM_CAMERA_TO_BODY_ROTATION.
    world_camera : str
        Camera of the world visual source ("front" or "bottom").
    map_scale : MapScaleEstimator
        The scale estimator (options); ``known_map_scale`` fixes the scale instead (a metric
        source such as a marker board: 1.0).
    altitude : AltitudeObserver
        Floor-step / kick logic (options).
    frames_to_align : int
        Consecutive tracked frames that build the map alignment (tum: 3; more average its noise).
    config : EstimatorConfig
    """

    def __init__(self, *, params: PredictionParams | None = None,
                 process_noise: ProcessNoise | None = None, noise: MeasurementNoise | None = None,
                 front_camera_to_body: Mat4 | None = None, bottom_camera_to_body: Mat4 | None = None,
                 world_camera: str = "front", map_scale: MapScaleEstimator | None = None,
                 known_map_scale: float | None = None, altitude: AltitudeObserver | None = None,
                 frames_to_align: int = 3, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.noise = noise or MeasurementNoise()
        self.ekf = DroneEkf(params=params, noise=process_noise,
                            gate_probability=self.config.gate_probability)
        self.camera_to_body = {
            "front": np.asarray(front_camera_to_body, dtype=float) if front_camera_to_body is not None
            else camera_to_body(FRONT_CAMERA_TO_BODY_ROTATION, np.array([0.2, 0.0, 0.0])),
            "bottom": np.asarray(bottom_camera_to_body, dtype=float) if bottom_camera_to_body is not None
            else camera_to_body(BOTTOM_CAMERA_TO_BODY_ROTATION, np.zeros(3)),
        }
        for name, t in self.camera_to_body.items():
            if t.shape != (4, 4):
                raise ValueError(f"Estimator: {name}_camera_to_body must be (4, 4); got {t.shape}")
        if world_camera not in self.camera_to_body:
            raise ValueError(f"Estimator: world_camera must be 'front' or 'bottom'; got {world_camera!r}")
        if known_map_scale is not None and not known_map_scale > 0.0:
            raise ValueError(f"Estimator: known_map_scale must be > 0; got {known_map_scale!r}")
        self.world_camera = world_camera
        self.known_map_scale = known_map_scale
        self.map_scale = map_scale or MapScaleEstimator()
        self.alignment = MapAlignment(self.camera_to_body[world_camera], frames_to_align=frames_to_align)
        self.navdata_observer = NavdataObserver(self.noise, altitude=altitude)
        self._relock_thresholds: dict[int, float] = {}
        self._visual_R = np.diag([self.noise.visual_xy**2, self.noise.visual_xy**2,
                                  self.noise.visual_z**2] + [self.noise.visual_angle**2] * 3)
        self.reset()

    # ------------------------------------------------------------------ state and bookkeeping
    def reset(self, *, position: NDArray[np.float64] | None = None, yaw: float = 0.0,
              t: float = 0.0, reset_map: bool = True) -> None:
        """Restart the filter at ``position`` (3,) m world and ``yaw`` rad, time ``t`` (s).

        Without ``position`` the drone is at the world origin's x, y and its z is taken from the
        first altitude reading (the floor at the start is the world's z = 0). ``reset_map`` also
        forgets the visual map alignment and the scale samples.
        """
        x = np.zeros(STATE_DIM)
        if position is not None:
            x[0:3] = np.asarray(position, dtype=float)
        x[YAW] = yaw
        self.ekf.x, self.ekf.P = x, _initial_covariance()
        self._z_from_altitude = position is None
        self.t_filter = t
        self.navdata_observer.reset()
        # last pose t, its source, gated-streak source, streak length, the streak's newest poses as
        # (innovation (6,), R (6, 6), filter pose covariance (6, 6)) for the re-lock test
        self._aux = (-math.inf, "none", "", 0, ())
        self._events: list[list] = []  # [t, kind, payload, checkpoint, outcome]
        self._times: list[float] = []
        self._n_applied = 0  # events[:n] are applied (have checkpoints), the rest are pending
        self._base = self._checkpoint()
        self._commands_t: list[float] = []
        self._commands_u: list = []
        self.corrections: deque[Correction] = deque(maxlen=2000)
        self._accepted: dict[str, int] = {}
        self._gated: dict[str, int] = {}
        self.late_dropped = 0
        self.pushed_forward = 0
        self.relocks = 0
        self._t_newest_nav = -math.inf
        if reset_map:
            self.alignment.reset()
            self.map_scale.reset()
            self._world_fused = False
            self._map_id = 0
            self.map_resets = 0

    def _checkpoint(self) -> tuple:
        # DroneEkf never mutates x or P in place (every step assigns new arrays): no copies needed.
        return (self.t_filter, self.ekf.x, self.ekf.P, self.navdata_observer.snapshot(), self._aux)

    def _restore(self, cp: tuple) -> None:
        self.t_filter, self.ekf.x, self.ekf.P, obs, self._aux = cp
        self.navdata_observer.restore(obs)

    @property
    def active_source(self) -> str:
        """Source of the newest accepted pose if it is younger than ``tracking_timeout_s``."""
        self._catch_up()
        t_pose, source = self._aux[0], self._aux[1]
        return source if self.t_filter - t_pose <= self.config.tracking_timeout_s else "none"

    @property
    def accepted(self) -> dict[str, int]:
        """Measurements applied, per source ("navdata", "world", "object", ...)."""
        self._catch_up()
        return self._accepted

    @property
    def gated(self) -> dict[str, int]:
        """Measurements rejected by the Mahalanobis gate, per source."""
        self._catch_up()
        return self._gated

    @property
    def floor_steps(self) -> int:
        self._catch_up()
        return self.navdata_observer.altitude.floor_steps

    @property
    def kicks(self) -> int:
        self._catch_up()
        return self.navdata_observer.altitude.kicks

    @property
    def map_scale_error(self) -> float | None:
        """Relative standard error of the world map's scale, for the autopilot's gain factor:
        None with a ``known_map_scale`` (metric source), else ``map_scale.accuracy`` (inf until
        estimated)."""
        return None if self.known_map_scale is not None else self.map_scale.accuracy

    def state(self) -> StateEstimate:
        """The filter's latest estimate (at the capture time of the newest measurement)."""
        self._catch_up()
        return StateEstimate(self.t_filter, self.ekf.x.copy(), self.ekf.P.copy(), self.active_source)

    def predict(self, t: float) -> StateEstimate:
        """The state at ``t`` (s; the autopilot asks for now + ``control_delay_s``) by prediction
        with the commands sent, from the newest measurement. The filter is not changed, unless it
        is more than ``max_lag_s`` behind ``t`` (then it is pushed forward, see the module doc)."""
        t = check_time("Estimator.predict", t)
        self._catch_up()
        if t - self.t_filter > self.config.max_lag_s:
            self._push_forward(t - self.config.control_delay_s)
        cp = self._checkpoint()
        source = self.active_source
        self._advance(t, self.config.lookahead_step_s)
        est = StateEstimate(t, self.ekf.x, self.ekf.P, source)
        self._restore(cp)
        return est

    def _push_forward(self, t: float) -> None:
        if t <= self.t_filter:
            return
        self._advance(t)
        self._events.clear()
        self._times.clear()
        self._n_applied = 0
        self._base = self._checkpoint()
        self.pushed_forward += 1

    # ------------------------------------------------------------------ inputs
    def add_command(self, t_sent: float, command: Command) -> None:
        """A command sent at ``t_sent`` (s); it acts ``control_delay_s`` later."""
        _check_type("Estimator.add_command", command, Command)
        t_eff = check_time("Estimator.add_command", t_sent) + self.config.control_delay_s
        u = command_vector(command)
        i = bisect.bisect_right(self._commands_t, t_eff)
        self._commands_t.insert(i, t_eff)
        self._commands_u.insert(i, u)
        excess = len(self._commands_t) - self.config.max_commands
        if excess > 0:
            del self._commands_t[:excess], self._commands_u[:excess]
        # A command acting in the already-filtered past (only with a control delay shorter than
        # the navdata delay): the measurements after it are re-filtered.
        self._n_applied = min(self._n_applied, bisect.bisect_right(self._times, t_eff))

    def add_navdata(self, sample: NavdataSample) -> None:
        """One navdata packet (capture time ``sample.t_capture``)."""
        _check_type("Estimator.add_navdata", sample, NavdataSample)
        check_time("Estimator.add_navdata (t_capture)", sample.t_capture)
        if self._z_from_altitude and sample.altitude > 0.0 and not self._events:
            x = self.ekf.x.copy()
            x[Z] = sample.altitude
            self.ekf.x = x
            self._z_from_altitude = False
            self._base = self._checkpoint()
        t = sample.t_capture
        if t > self._t_newest_nav:
            self._t_newest_nav = t
            self.map_scale.add_altitude(t, sample.altitude, roll=sample.roll, pitch=sample.pitch)
        self._insert([t, _NAV, sample, None, None])

    def add_visual_pose(self, pose: VisualPose) -> None:
        """A pose of the world visual source (map frame, up to scale).

        It builds the map alignment (first frames), feeds the scale estimator, and once the map is
        aligned and the scale good (or known) corrects the filter at its capture time — from then
        on for as long as the map lasts, even if the scale's accuracy later wobbles past its bound. A pose in a
        new map (``pose.map_id`` changed: the source re-initialised) starts the alignment and the
        scale estimation again (a ``known_map_scale`` is kept: it is the source's promise).
        """
        _check_type("Estimator.add_visual_pose", pose, VisualPose)
        t = check_time("Estimator.add_visual_pose (t_capture)", pose.t_capture)
        map_id = getattr(pose, "map_id", 0)
        if map_id != self._map_id:
            self._map_id = map_id
            self.alignment.reset()
            self.map_scale.reset()
            self._world_fused = False
            self.map_resets += 1
        x_then = self._state_near(t)
        body_to_world = pose_to_transform(x_then[0:3], x_then[ROLL], x_then[PITCH], x_then[YAW])
        scale = self.known_map_scale if self.known_map_scale is not None else self.map_scale.scale
        self.alignment.track(pose, body_to_world, scale)
        if not pose.tracking or not self.alignment.aligned:
            if not pose.tracking:
                self.map_scale.add_visual(t, math.nan, False)
            return
        if self.known_map_scale is None:
            if self.map_scale.add_visual(t, self.alignment.height_map(pose.position_map), True):
                self.alignment.set_scale(self.map_scale.scale, pose.position_map,
                                         keep_present=self._world_fused)
            if not self.map_scale.good and not self._world_fused:
                # Fusion starts once the scale is good; afterwards it continues in this map even
                # when a new sample briefly loosens the accuracy (the scale keeps refining; a
                # localisation dropping out mid-flight over a 2 % -> 3 % wobble is worse).
                return
        if not self.alignment.usable:
            return
        p, roll, pitch, yaw = self.alignment.body_pose_world(pose)
        z = np.array([p[0], p[1], p[2], roll, pitch, yaw])
        self._world_fused = True
        self._insert([t, _POSE, (z, self._visual_R, "world"), None, None])

    def add_object_pose(self, t_capture: float, camera_to_object: Mat4, object_to_world: Mat4,
                        covariance: NDArray[np.float64], *, camera: str = "front",
                        source: str = "object",
                        landmark_covariance: NDArray[np.float64] | None = None) -> None:
        """A camera pose relative to a landmark (see `object_pose.object_pose_observation`).

        Parameters
        ----------
        t_capture : float
            Capture time of the image (s).
        camera_to_object : ndarray (4, 4)
            Camera pose in the landmark frame (homography or PnP).
        object_to_world : ndarray (4, 4)
            The landmark's stored world pose.
        covariance : ndarray (6, 6)
            Covariance of the relative pose, (dt m, dtheta rad) in the landmark frame.
        camera : str
            "front" or "bottom".
        source : str
            Label in `corrections` and `active_source` ("object", "pad", "face", ...).
        landmark_covariance : ndarray (6, 6), optional
            Covariance of the landmark's stored pose ``object_to_world``, (dt m, dtheta rad) in
            the world frame; propagated to first order into the observation's noise
            (`object_pose.object_pose_observation`). Default None: the landmark is exact.
        """
        t_capture = check_time("Estimator.add_object_pose", t_capture)
        if camera not in self.camera_to_body:
            raise ValueError(f"Estimator.add_object_pose: camera must be 'front' or 'bottom'; got {camera!r}")
        z, R = object_pose_observation(camera_to_object, object_to_world, covariance,
                                       self.camera_to_body[camera], landmark_covariance)
        self._insert([t_capture, _POSE, (z, R, source), None, None])

    def _relock_consistent(self, candidates: tuple) -> bool:
        """Whether the newest gated poses of one source agree with each other (re-lock test).

        ``candidates`` holds, for each pose, its innovation ``d_i`` (6,) against the filter,
        its noise ``R_i`` and the filter's pose covariance ``P_i`` then. A source that really
        moved its frame (a landmark stored off, a map re-initialised, a wrong floor-step
        decision) shows the same offset in every innovation; a burst of outliers does not. The
        test is the chi-square test of homogeneity: with ``C_i = R_i + P_i`` (the innovation's
        own covariance: the pose noise plus the filter's error then) and the weighted mean
        ``d = (sum C_i^-1)^-1 sum C_i^-1 d_i``,
        ``sum (d_i - d)' C_i^-1 (d_i - d)`` is chi-square with ``6 (k - 1)`` dof; the poses
        agree when it is inside the gate probability. Angle differences are wrapped.

        The filter's error is not the same at every candidate: the 200 Hz navdata renews its roll
        and pitch (1 deg noise) within tens of ms, so ``P_i`` enters in full. Counting only the
        growth of the filter's uncertainty since the first candidate (``C_i = R_i + (P_i - P_0)``,
        zero in a steady state) would make every run of consistent tight poses (0.1 deg, 1 mm:
        the calibrated pad) look inhomogeneous through the filter's own 1 deg wobble, and a
        landmark stored 10 cm off would stay gated for good (tests/estimation/test_height_sources.py).
        ``P_i`` in full counts the error's common part twice, which only loosens the test; a burst
        of outliers (~1 m, ~20 deg apart) is far outside it either way (tests/estimation/test_relock.py).
        """
        k = len(candidates)
        if k < 2:
            return True
        infos, weighted = [], np.zeros(6)
        ref = candidates[-1][0]
        ds = []
        for d, R, P in candidates:
            d = d.copy()
            d[3:] = ref[3:] + (d[3:] - ref[3:] + math.pi) % (2.0 * math.pi) - math.pi
            info = np.linalg.inv(R + P)
            infos.append(info)
            weighted += info @ d
            ds.append(d)
        mean = np.linalg.solve(sum(infos), weighted)
        stat = sum(float((d - mean) @ info @ (d - mean)) for d, info in zip(ds, infos))
        return stat <= self._homogeneity_threshold(6 * (k - 1))

    def _homogeneity_threshold(self, dof: int) -> float:
        threshold = self._relock_thresholds.get(dof)
        if threshold is None:
            threshold = self._relock_thresholds[dof] = gate_threshold(dof, self.config.gate_probability)
        return threshold

    # ------------------------------------------------------------------ delayed fusion
    def _state_near(self, t: float) -> NDArray[np.float64]:
        """The state after the newest applied measurement at or before ``t`` (10,)."""
        i = min(bisect.bisect_right(self._times, t), self._n_applied)
        if i == 0:
            return self._base[1]
        return self._events[i - 1][3][1]

    def _insert(self, event: list) -> None:
        """Insert a measurement at its capture time; it is applied lazily by `_catch_up`.

        Applying lazily (when the state is asked for) means a packet that arrived before an
        older visual pose is usually filtered once, after the pose is in place, instead of
        once on arrival and again in the re-filtering.
        """
        t = event[0]
        newest = self._times[-1] if self._times else self._base[0]
        if t < self._base[0] or t < newest - self.config.horizon_s:
            self.late_dropped += 1
            return
        i = bisect.bisect_right(self._times, t)
        self._events.insert(i, event)
        self._times.insert(i, t)
        if i < self._n_applied:
            self._n_applied = i
        if len(self._events) - self._n_applied > self.config.max_pending:
            self._catch_up()

    def _catch_up(self) -> None:
        """Apply the pending measurements: restore the checkpoint before the first of them and
        filter forward (re-filtering whatever an out-of-order measurement invalidated)."""
        n = self._n_applied
        if n == len(self._events):
            return
        self._restore(self._events[n - 1][3] if n > 0 else self._base)
        for event in self._events[n:]:
            self._apply(event)
        self._n_applied = len(self._events)
        self._trim()

    def _trim(self) -> None:
        limit = self.t_filter - self.config.horizon_s
        n = min(bisect.bisect_left(self._times, limit), self._n_applied)
        if n > 0:
            self._base = self._events[n - 1][3]
            del self._events[:n], self._times[:n]
            self._n_applied -= n
            keep_from = bisect.bisect_right(self._commands_t, self._base[0]) - 1
            if keep_from > 0:
                del self._commands_t[:keep_from], self._commands_u[:keep_from]

    def _advance(self, t: float, max_step: float | None = None) -> None:
        """Predict from ``t_filter`` to ``t`` with the commands in effect (steps <= max_step_s)."""
        max_age = self.ekf.params.max_command_age_s
        max_step = max_step or self.config.max_step_s
        times, commands = self._commands_t, self._commands_u
        t_now = self.t_filter
        propagate = self.ekf.propagate
        # Fast path (most navdata packets): one step, no command change inside it.
        if t_now < t <= t_now + max_step:
            i = bisect.bisect_right(times, t_now) - 1
            if (i + 1 >= len(times) or times[i + 1] >= t) and (i < 0 or t <= times[i] + max_age):
                propagate(commands[i] if i >= 0 else None, t - t_now)
                self.t_filter = t
                return
        while t_now < t - 1e-9:
            i = bisect.bisect_right(times, t_now) - 1
            seg_end = t
            if i + 1 < len(times):
                seg_end = min(seg_end, times[i + 1])
            if i >= 0 and t_now - times[i] <= max_age:
                u = commands[i]
                seg_end = min(seg_end, times[i] + max_age)
            else:
                u = None
            seg_end = max(seg_end, t_now + 1e-6)
            n = max(1, math.ceil((seg_end - t_now) / max_step - 1e-9))
            dt = (seg_end - t_now) / n
            for _ in range(n):
                propagate(u, dt)
            t_now = seg_end
        self.t_filter = max(self.t_filter, t)

    def _count(self, event: list, outcome: str, source: str) -> None:
        old = event[4]
        if old == outcome:
            return
        if old is not None:
            table = self._accepted if old == "accepted" else self._gated
            table[source] -= 1
        table = self._accepted if outcome == "accepted" else self._gated
        table[source] = table.get(source, 0) + 1
        event[4] = outcome

    def _apply(self, event: list) -> None:
        t, kind, payload = event[0], event[1], event[2]
        self._advance(t)
        ekf = self.ekf
        if kind == _NAV:
            tracking = t - self._aux[0] <= self.config.tracking_timeout_s
            m = self.navdata_observer.measure(payload, ekf.x, math.sqrt(ekf.P[VZ, VZ]),
                                              float(ekf.P[YAW, YAW]), tracking=tracking,
                                              z_var=float(ekf.P[Z, Z]),
                                              yaw_rate_var=float(ekf.P[YAW_RATE, YAW_RATE]))
            result = ekf.correct_selected(m.z, m.index, m.R, angle_rows=m.angle_rows)
            self._count(event, "accepted" if result.accepted else "gated", "navdata")
            if not math.isnan(m.turn_yaw):
                # A turn the model missed (navdata_model): raise var(yaw), then observe ungated.
                P = ekf.P.copy()
                P[YAW, YAW] += m.turn_dv * m.turn_dv
                ekf.P = P
                ekf.correct_scalar(m.turn_yaw, YAW, m.turn_var, angle=True, gate=False)
            if not math.isnan(m.alt_z):
                if m.alt_dv != 0.0:
                    # Vertical motion the model missed (a kick): raise var(vz), then observe.
                    P = ekf.P.copy()
                    P[VZ, VZ] += m.alt_dv * m.alt_dv
                    ekf.P = P
                ekf.correct_scalar(m.alt_z, Z, m.alt_std * m.alt_std, gate=m.alt_dv == 0.0)
        else:
            z, R, source = payload
            t_pose, last_source, streak_source, streak, candidates = self._aux
            y = z - ekf.x.take(_POSE_INDEX)
            y[3:] = (y[3:] + math.pi) % (2.0 * math.pi) - math.pi
            P_pose = ekf.P.take(_POSE_INDEX, 0).take(_POSE_INDEX, 1)
            if streak_source != source:
                streak, candidates = 0, ()
            candidates = (candidates + ((y, R, P_pose),))[-(self.config.relock_after + 1):]
            relock = streak >= self.config.relock_after and self._relock_consistent(candidates)
            if relock:
                # The filter has been inconsistent with this source for relock_after poses that
                # agree with each other: it is overconfident. Open its covariance by the
                # innovation so this pose re-locks it.
                P = ekf.P.copy()
                P[_POSE_INDEX, _POSE_INDEX] += y * y
                ekf.P = P
            result = ekf.correct_selected(z, _POSE_INDEX, R, angle_rows=_POSE_ANGLE_ROWS,
                                          gate=not relock)
            if result.accepted:
                if relock and event[4] is None:
                    self.relocks += 1
                self._aux = (t, source, "", 0, ())
                self.navdata_observer.check_pose(float(z[2]), float(R[2, 2]), float(ekf.x[Z]), t=t,
                                                 vz=float(ekf.x[VZ]), z_filter_var=float(ekf.P[Z, Z]),
                                                 confirmed=relock)
                self.navdata_observer.note_pose(float(ekf.x[YAW]), float(ekf.P[YAW, YAW]), t)
            else:
                self._aux = (t_pose, last_source, source, streak + 1, candidates)
            if event[4] is None:
                self.corrections.append(Correction(t, source, result.accepted, result.mahalanobis2))
            self._count(event, "accepted" if result.accepted else "gated", source)
        event[3] = self._checkpoint()
