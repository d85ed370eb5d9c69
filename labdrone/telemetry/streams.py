"""Building the telemetry messages from a `VehicleSnapshot`, and scheduling them at their rates.

One function of the snapshot per message (`StreamEncoder`), the frame conversions all from
`labdrone.telemetry.export`. `StreamSchedule` decides, on the executive clock, which streams are
due; rates change at run time through SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np
from pymavlink.dialects.v20 import development as mavlink2

from labdrone.estimation.state import StateEstimate
from labdrone.telemetry.export import (
    FrdPose,
    body_rates_frd,
    compass_heading,
    frd_pose,
    ned_velocity,
    odometry_covariances,
    world_to_geodetic,
)
from labdrone.telemetry.snapshot import STANDARD_MODES, LabOrigin, LandedState, VehicleSnapshot

__all__ = ["DEFAULT_RATES_HZ", "SOURCE_CODES", "StreamEncoder", "StreamSchedule", "check_rates"]

M = mavlink2
MSG = MappingProxyType(
    {
        "HEARTBEAT": M.MAVLINK_MSG_ID_HEARTBEAT,
        "ATTITUDE": M.MAVLINK_MSG_ID_ATTITUDE,
        "ATTITUDE_QUATERNION": M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        "LOCAL_POSITION_NED": M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        "ODOMETRY": M.MAVLINK_MSG_ID_ODOMETRY,
        "GLOBAL_POSITION_INT": M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        "VFR_HUD": M.MAVLINK_MSG_ID_VFR_HUD,
        "SYS_STATUS": M.MAVLINK_MSG_ID_SYS_STATUS,
        "BATTERY_STATUS": M.MAVLINK_MSG_ID_BATTERY_STATUS,
        "EXTENDED_SYS_STATE": M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        "HOME_POSITION": M.MAVLINK_MSG_ID_HOME_POSITION,
        "ESTIMATOR_STATUS": M.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
        "NAMED_VALUE_FLOAT": M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
        "CURRENT_MODE": M.MAVLINK_MSG_ID_CURRENT_MODE,
    }
)

# Default stream rates (Hz). Attitude/position at 10 Hz is what QGC's instruments need; the
# status messages at 1 Hz; HOME_POSITION rarely (it also goes out on request and on change).
DEFAULT_RATES_HZ: Mapping[str, float] = MappingProxyType(
    {
        "HEARTBEAT": 1.0,
        "ATTITUDE": 10.0,
        "ATTITUDE_QUATERNION": 10.0,
        "LOCAL_POSITION_NED": 10.0,
        "ODOMETRY": 10.0,
        "GLOBAL_POSITION_INT": 5.0,
        "VFR_HUD": 4.0,
        "SYS_STATUS": 1.0,
        "BATTERY_STATUS": 1.0,
        "EXTENDED_SYS_STATE": 1.0,
        "HOME_POSITION": 0.2,
        "ESTIMATOR_STATUS": 1.0,
        "NAMED_VALUE_FLOAT": 1.0,
        "CURRENT_MODE": 0.5,
    }
)

# NAMED_VALUE_FLOAT "loc_src": which localisation source corrected the EKF last.
SOURCE_CODES: Mapping[str, int] = MappingProxyType({"none": 0, "world": 1, "object": 2, "face": 3})

_NAVDATA_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
    | M.MAV_SYS_STATUS_SENSOR_LASER_POSITION  # the ultrasound altimeter
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION  # the firmware's own attitude loop
)
_VISION = M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
_TRACKER = M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL  # object-relative position control
_BATTERY = M.MAV_SYS_STATUS_SENSOR_BATTERY
_AHRS = M.MAV_SYS_STATUS_AHRS  # the EKF
_U16_UNKNOWN = 65535


def check_rates(rates: Mapping[str, float], *, max_rate_hz: float) -> dict[str, float]:
    """Validate stream rates: known message names, 0 (off) or in (0, max_rate_hz] Hz."""
    out = {}
    for name, rate in rates.items():
        if name not in MSG:
            raise ValueError(f"stream rates: unknown stream {name!r}; known: {sorted(MSG)}")
        r = float(rate)
        if not (math.isfinite(r) and 0.0 <= r <= max_rate_hz):
            raise ValueError(f"stream rates: {name} must be 0 (off) or in (0, {max_rate_hz}] Hz; got {rate!r}")
        out[name] = r
    return out


class StreamSchedule:
    """Next due time of each stream on the executive clock; due streams keep their average rate.

    Streams due at nearly the same time go out on the same tick: when a tick sends anything, a
    stream due within ``min(early_fraction * period, max_early_s)`` goes out with it, early. The
    next due time still advances from the nominal one, so the average rate is exact; single
    intervals vary by up to that much. At the default rates on 30 Hz ticks this puts the 4 Hz
    VFR_HUD on the 10 Hz ticks instead of ten extra ticks a second that wake the whole send path
    (each costs more than its message: benchmarks/bench_telemetry.py).
    """

    def __init__(
        self, rates_hz: Mapping[str, float], *, early_fraction: float = 0.25, max_early_s: float = 0.1
    ) -> None:
        if not 0.0 <= early_fraction < 0.5:
            raise ValueError(f"StreamSchedule.early_fraction: expected a fraction in [0, 0.5); got {early_fraction!r}")
        if not (math.isfinite(max_early_s) and max_early_s >= 0.0):
            raise ValueError(f"StreamSchedule.max_early_s: expected a time >= 0 (s); got {max_early_s!r}")
        self._early = float(early_fraction)
        self._max_early = float(max_early_s)
        self._rate: dict[str, float] = {}
        self._timing: dict[str, tuple[float, float]] = {}  # streams on: (period, early window) (s)
        self._next: dict[str, float | None] = {}
        for name, rate in rates_hz.items():
            self.set_rate(name, rate)

    def rate(self, name: str) -> float:
        return self._rate.get(name, 0.0)

    def set_rate(self, name: str, rate_hz: float) -> None:
        """Change a stream's rate (0 = off); the next one goes out at the next `due` call."""
        rate = float(rate_hz)
        self._rate[name] = rate
        self._next[name] = None
        if rate > 0.0:
            period = 1.0 / rate
            self._timing[name] = (period, min(self._early * period, self._max_early))
        else:
            self._timing.pop(name, None)
        self._earliest = -math.inf  # no stream is due before this time

    def due(self, now: float) -> list[str]:
        """Streams to send at ``now`` (s); advances their next due times by one period."""
        if now < self._earliest:
            return []  # most ticks: nothing due (checked once, not per stream)
        out = []
        earliest = math.inf
        next_due = self._next
        for name, (period, window) in self._timing.items():
            nxt = next_due[name]
            # Something is due now (now >= earliest): take the nearly due ones along.
            if nxt is None or now >= nxt - window:
                out.append(name)
                nxt = now + period if nxt is None else nxt + period
                # Fell more than a period behind (a stalled tick): restart from now, no burst.
                if nxt <= now:
                    nxt = now + period
                next_due[name] = nxt
            if nxt < earliest:
                earliest = nxt
        self._earliest = earliest
        return out


class StreamEncoder:
    """Encodes the telemetry messages (``MAVLink_message`` objects, not yet sent).

    Parameters
    ----------
    mav : pymavlink MAVLink
        Used only for its ``*_encode`` methods.
    origin : LabOrigin
        Geodetic anchor of the world frame.
    boot_time : float
        Executive clock time (s) of "boot" (``time_boot_ms`` = 0).
    link_quality : callable () -> tuple(int, int)
        (drop rate in c%, error count) of the ground link, for SYS_STATUS.
    """

    def __init__(
        self,
        mav: mavlink2.MAVLink,
        *,
        origin: LabOrigin,
        boot_time: float,
        link_quality: Callable[[], tuple[int, int]] = lambda: (0, 0),
    ) -> None:
        self.mav = mav
        self.origin = origin
        self.boot_time = boot_time
        self._link_quality = link_quality
        self._reset_counter = 0
        self._last_source: str | None = None
        self._text_id = 0
        # The pose streams of one tick share one export (a tick sends several at 10 Hz).
        self._memo_e: StateEstimate | None = None
        self._memo_prev: StateEstimate | None = None
        self._memo_pose: FrdPose | None = None
        self._memo_rates: tuple[float, float, float] | None = None

    # -- helpers ----------------------------------------------------------------------------
    def _ms(self, t: float) -> int:
        return int(max(0.0, t - self.boot_time) * 1000.0) & 0xFFFFFFFF

    def _us(self, t: float) -> int:
        return int(max(0.0, t - self.boot_time) * 1e6)

    def _export(self, e: StateEstimate, prev: StateEstimate | None) -> tuple[FrdPose, tuple[float, float, float]]:
        # Identity checks on held references (not id()), so a recycled address cannot alias.
        if e is not self._memo_e:
            self._memo_e, self._memo_pose, self._memo_prev, self._memo_rates = e, frd_pose(e), None, None
        if self._memo_rates is None or prev is not self._memo_prev:
            self._memo_prev = prev
            self._memo_rates = body_rates_frd(prev, e)
        return self._memo_pose, self._memo_rates

    # -- messages ---------------------------------------------------------------------------
    def heartbeat(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """HEARTBEAT: quadrotor, generic autopilot, custom_mode = stage id."""
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if s.armed else 0)
        if s.stage.name == "EMERGENCY":
            status = M.MAV_STATE_EMERGENCY
        elif s.failsafe:
            status = M.MAV_STATE_CRITICAL
        elif s.armed or s.landed is not LandedState.ON_GROUND:
            status = M.MAV_STATE_ACTIVE
        else:
            status = M.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC, base, s.stage.id, status)

    def attitude(self, s: VehicleSnapshot, prev: StateEstimate | None) -> mavlink2.MAVLink_message:
        """ATTITUDE: FRD Euler angles (rad), body FRD rates (rad/s)."""
        pose, w = self._export(s.estimate, prev)
        return self.mav.attitude_encode(self._ms(s.t), pose.roll, pose.pitch, pose.yaw, *w)

    def attitude_quaternion(self, s: VehicleSnapshot, prev: StateEstimate | None) -> mavlink2.MAVLink_message:
        """ATTITUDE_QUATERNION: (w, x, y, z) body FRD -> earth FRD."""
        pose, w = self._export(s.estimate, prev)
        return self.mav.attitude_quaternion_encode(self._ms(s.t), *pose.quaternion, *w, [0.0, 0.0, 0.0, 0.0])

    def local_position_ned(self, s: VehicleSnapshot, prev: StateEstimate | None) -> mavlink2.MAVLink_message:
        """LOCAL_POSITION_NED: earth-fixed FRD position (m) and velocity (m/s)."""
        pose, _ = self._export(s.estimate, prev)
        return self.mav.local_position_ned_encode(self._ms(s.t), *pose.position, *pose.velocity)

    def odometry(self, s: VehicleSnapshot, prev: StateEstimate | None) -> mavlink2.MAVLink_message:
        """ODOMETRY: LOCAL_FRD pose, BODY_FRD velocity, EKF covariances, VIO estimator."""
        e = s.estimate
        pose, w = self._export(e, prev)
        pose_cov, vel_cov = odometry_covariances(prev, e)
        if self._last_source is not None and e.source != self._last_source:
            self._reset_counter = (self._reset_counter + 1) % 256  # a source switch jumps the pose
        self._last_source = e.source
        sigma_h = math.sqrt(max(0.0, float(e.P[0, 0] + e.P[1, 1])))
        # -1 = failed (no source corrects the EKF); else 100 at 0 m falling to 1 at >= 1 m (1 sigma).
        quality = -1 if e.source == "none" else max(1, min(100, int(round(100.0 * (1.0 - sigma_h)))))
        return self.mav.odometry_encode(
            self._us(s.t),
            M.MAV_FRAME_LOCAL_FRD,
            M.MAV_FRAME_BODY_FRD,
            *pose.position,
            list(pose.quaternion),
            *pose.velocity_body,
            *w,
            pose_cov,
            vel_cov,
            self._reset_counter,
            M.MAV_ESTIMATOR_TYPE_VIO,
            quality,
        )

    def global_position_int(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """GLOBAL_POSITION_INT synthesised from the lab origin (degE7, mm, cm/s, cdeg)."""
        e = s.estimate
        lat, lon, alt = world_to_geodetic(e.position, self.origin)
        v_ned = ned_velocity(e.velocity, self.origin)
        hdg = int(round(math.degrees(compass_heading(e.yaw, self.origin)) * 100.0)) % 36000
        return self.mav.global_position_int_encode(
            self._ms(s.t),
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000.0)),
            int(round((float(e.position[2]) - s.home_world[2]) * 1000.0)),
            *[min(32767, max(-32768, int(round(v * 100.0)))) for v in v_ned],
            hdg,
        )

    def vfr_hud(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """VFR_HUD: ground speed (no airspeed sensor: airspeed = ground speed), heading, altitude AMSL.

        Throttle is 0: the navdata the estimator uses carries no motor command.
        """
        e = s.estimate
        vx, vy, vz = e.x[3:6].tolist()
        ground = math.hypot(vx, vy)
        heading = int(round(math.degrees(compass_heading(e.yaw, self.origin)))) % 360
        alt = self.origin.alt_m + float(e.position[2])
        return self.mav.vfr_hud_encode(ground, ground, heading, 0, alt, vz)

    def sys_status(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """SYS_STATUS: navdata / vision / tracker / battery health; battery % (voltage unknown)."""
        h = s.health
        present = _NAVDATA_SENSORS | _VISION | _TRACKER | _BATTERY | _AHRS
        enabled = _NAVDATA_SENSORS | _VISION | _BATTERY | _AHRS | (_TRACKER if h.tracker_enabled else 0)
        healthy = (
            M.MAV_SYS_STATUS_GEOFENCE  # no fence, so never breached (MAVProxy reads 0 as "fence breach")
            | (_NAVDATA_SENSORS if h.navdata else 0)
            | (_VISION if h.vision else 0)
            | (_TRACKER if h.tracker or not h.tracker_enabled else 0)
            | (0 if s.battery_low else _BATTERY)
            | (_AHRS if s.estimate is not None else 0)
        )
        drop_cpct, errors = self._link_quality()
        return self.mav.sys_status_encode(
            present, enabled, healthy, 0, _U16_UNKNOWN, -1, int(round(s.battery * 100.0)),
            min(drop_cpct, 10000), min(errors, 65535), 0, 0, 0, 0,
        )

    def battery_status(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """BATTERY_STATUS: remaining %, charge state LOW when the low flag is up (no cell voltages)."""
        charge = M.MAV_BATTERY_CHARGE_STATE_LOW if s.battery_low else M.MAV_BATTERY_CHARGE_STATE_OK
        return self.mav.battery_status_encode(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, [_U16_UNKNOWN] * 10,
            -1, -1, -1, int(round(s.battery * 100.0)), 0, charge,
        )

    def extended_sys_state(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """EXTENDED_SYS_STATE: landed state."""
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, int(s.landed))

    def home_position(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """HOME_POSITION: the landing pad, geodetic and in local FRD."""
        home = np.asarray(s.home_world, dtype=float)
        lat, lon, alt = world_to_geodetic(home, self.origin)
        x, y, z = home[0], -home[1], -home[2]
        return self.mav.home_position_encode(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
            float(x), float(y), float(z), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self._us(s.t),
        )

    def estimator_status(self, s: VehicleSnapshot) -> mavlink2.MAVLink_message:
        """ESTIMATOR_STATUS: solution flags and 1-sigma accuracies; innovation ratios NaN (not exposed)."""
        e = s.estimate
        flags = M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT | M.ESTIMATOR_POS_VERT_AGL
        flags |= M.ESTIMATOR_POS_HORIZ_REL if e.source != "none" else M.ESTIMATOR_CONST_POS_MODE
        h_acc = math.sqrt(max(0.0, float(e.P[0, 0] + e.P[1, 1])))
        v_acc = math.sqrt(max(0.0, float(e.P[2, 2])))
        nan = math.nan
        return self.mav.estimator_status_encode(self._us(s.t), flags, nan, nan, nan, nan, nan, nan, h_acc, v_acc)

    def named_values(self, s: VehicleSnapshot) -> list[mavlink2.MAVLink_message]:
        """NAMED_VALUE_FLOAT: ``loc_src`` (SOURCE_CODES) and every snapshot named value."""
        values: dict[str, float] = {}
        if s.estimate is not None:
            values["loc_src"] = float(SOURCE_CODES.get(s.estimate.source, -1))
        values.update({k: float(v) for k, v in s.named_values.items()})
        ms = self._ms(s.t)
        return [self.mav.named_value_float_encode(ms, k.encode("ascii"), v) for k, v in values.items()]

    def current_mode(self, s: VehicleSnapshot, intended: int | None) -> mavlink2.MAVLink_message:
        """CURRENT_MODE: standard mode of the stage (or NON_STANDARD), custom_mode = stage id,
        intended = a requested stage."""
        target = s.stage.id if intended is None else intended
        return self.mav.current_mode_encode(STANDARD_MODES.get(s.stage.name, 0), s.stage.id, target)

    def statustext(self, severity: int, text: str) -> list[mavlink2.MAVLink_message]:
        """STATUSTEXT, split in 50-character chunks sharing an id when longer (MAVLink 2)."""
        raw = text.encode("ascii", "replace")
        if len(raw) <= 50:
            return [self.mav.statustext_encode(severity, raw)]
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")  # a full last chunk needs an empty terminator
        self._text_id = self._text_id % 65535 + 1
        msg_id = self._text_id
        return [self.mav.statustext_encode(severity, c, msg_id, i) for i, c in enumerate(chunks)]

    def encode(self, name: str, s: VehicleSnapshot, *, prev: StateEstimate | None, intended: int | None) -> list:
        """The messages of stream ``name`` for this snapshot ([] if it needs a missing estimate)."""
        if name == "HEARTBEAT":
            return [self.heartbeat(s)]
        if name == "SYS_STATUS":
            return [self.sys_status(s)]
        if name == "BATTERY_STATUS":
            return [self.battery_status(s)]
        if name == "EXTENDED_SYS_STATE":
            return [self.extended_sys_state(s)]
        if name == "HOME_POSITION":
            return [self.home_position(s)]
        if name == "NAMED_VALUE_FLOAT":
            return self.named_values(s)
        if name == "CURRENT_MODE":
            return [self.current_mode(s, intended)]
        if s.estimate is None:
            return []
        if name == "ATTITUDE":
            return [self.attitude(s, prev)]
        if name == "ATTITUDE_QUATERNION":
            return [self.attitude_quaternion(s, prev)]
        if name == "LOCAL_POSITION_NED":
            return [self.local_position_ned(s, prev)]
        if name == "ODOMETRY":
            return [self.odometry(s, prev)]
        if name == "GLOBAL_POSITION_INT":
            return [self.global_position_int(s)]
        if name == "VFR_HUD":
            return [self.vfr_hud(s)]
        if name == "ESTIMATOR_STATUS":
            return [self.estimator_status(s)]
        raise KeyError(f"StreamEncoder.encode: unknown stream {name!r}")
