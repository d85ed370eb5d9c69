"""The simulator's own settings: the ``[sim]`` section of the lab description.

Everything the simulator does that the real drone would do to the executive without asking is
configured here: the plant's true parameters (deliberately *not* the estimator's tum_ardrone
constants), wind and scheduled kicks, sensor noise/bias/delays, packet loss, video faults, the
battery and the simulated SLAM sensor model. Every section and key is optional; the defaults below
are a plausible AR.Drone 2.0 in an indoor lab. Keys and units follow the TOML (``delay_s``,
``noise_deg``); the simulator converts to SI at its edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from labdrone.config_reader import LabConfigError, TableReader

__all__ = [
    "PHYSICS_STEP_S",
    "KICK_AXES",
    "KICK_KINDS",
    "check_navdata_rate",
    "navdata_period_steps",
    "DynamicsConfig",
    "WindConfig",
    "KickConfig",
    "NavdataConfig",
    "BatteryConfig",
    "VideoConfig",
    "CommandLinkConfig",
    "OutageConfig",
    "SlamSensorConfig",
    "SimConfig",
    "parse_sim_config",
]

PHYSICS_STEP_S = 0.005  # the plant and the firmware's sensor loop step (the AR.Drone's 200 Hz loop)
KICK_AXES = ("x", "y", "z", "yaw")
KICK_KINDS = ("velocity", "displacement", "push")
_RATE_RTOL = 1e-6


def check_navdata_rate(rate_hz: float, *, where: str = "sim.navdata.rate_hz") -> float:
    """``rate_hz`` if navdata can be sent at it, else `ValueError` naming ``where``.

    The firmware samples its sensors every `PHYSICS_STEP_S` (200 Hz) and sends every n-th sample
    (the real AR.Drone: 200 Hz in full mode, slower in demo mode), so only 200 / n Hz exist.
    """
    v = float(rate_hz)
    base = 1.0 / PHYSICS_STEP_S
    n = round(base / v) if math.isfinite(v) and v > 0.0 else 0
    if n < 1 or abs(base / n - v) > _RATE_RTOL * v:
        near = sorted({base / max(1, math.floor(base / v)), base / max(1, math.ceil(base / v))}) \
            if math.isfinite(v) and v > 0.0 else [base]
        raise ValueError(
            f"{where}: expected {base:g} Hz / n for an integer n >= 1 (the firmware's sensor loop runs every "
            f"{PHYSICS_STEP_S * 1000:g} ms and sends every n-th sample), e.g. {', '.join(f'{r:.4g}' for r in near)}; "
            f"got {rate_hz!r}"
        )
    return v


def navdata_period_steps(rate_hz: float) -> int:
    """Physics steps between two navdata packets at a rate `check_navdata_rate` accepts."""
    return round(1.0 / (PHYSICS_STEP_S * float(rate_hz)))


@dataclass(frozen=True)
class DynamicsConfig:
    """The true plant: the AR.Drone's on-board attitude, yaw-rate and climb-rate loops.

    tum_ardrone (the estimator's model) uses lags 1/c3 = 0.14 s (tilt), 1/c5 = 0.04 s (yaw rate),
    1/c7 = 1.25 s (climb) and linear drag c1 = 0.58 1/s; the defaults here differ on purpose, and
    the effects below the drag are absent from that model.
    """

    tilt_time_constant_s: float = 0.18
    yaw_rate_time_constant_s: float = 0.07
    climb_time_constant_s: float = 0.35
    drag_linear_per_s: float = 0.42
    drag_quadratic_per_m: float = 0.08
    tilt_thrust_compensation: float = 0.75  # share of the tilt lift loss the firmware makes up
    climb_loss_per_m_s: float = 0.08  # share of the commanded climb lost per m/s of airspeed
    hover_brake_time_constant_s: float = 0.9  # firmware hover: flow-based velocity hold
    altitude_max_m: float = 3.0  # control:altitude_max
    takeoff_altitude_m: float = 0.85
    takeoff_climb_m_s: float = 0.7
    landing_descent_m_s: float = 0.45
    drone_radius_m: float = 0.29  # indoor hull, 0.52 m across plus margin
    crash_vz_m_s: float = 1.2  # touching the floor faster than this is a crash
    # The real firmware descends faster than it climbs for the same |gaz|; tum_ardrone's model
    # (PredictionParams.descend_gain) says 2. The truth here is 1.7 on purpose: the controller
    # inverts the model's 2, and the test flights see what a model error of 15 % does.
    descent_gain: float = 1.7  # vz* = gaz * control:control_vz_max * (descent_gain if gaz < 0 else 1)


@dataclass(frozen=True)
class WindConfig:
    """Air moving in the room (m/s, world): a mean plus first-order (Gauss-Markov) gusts."""

    mean_m_s: tuple[float, float] = (0.0, 0.0)
    gust_std_m_s: float = 0.05
    gust_time_constant_s: float = 2.0


@dataclass(frozen=True)
class KickConfig:
    """A disturbance at ``t_s`` (s), like the thesis' manual kicks (§3.8.1).

    ``kind = "velocity"`` (an impulse): an instant change of the world velocity, ``delta`` in m/s
    (axis x, y or z), or of the yaw rate, ``delta`` in deg/s (axis yaw). ``kind = "displacement"``
    (a person pushing or turning the drone by hand): the drone is moved by ``delta`` m along the
    world axis x, y or z, or turned by ``delta`` deg (axis yaw), at rest relative to where it was
    going (its velocity and rates are kept; the firmware then holds the new place).
    ``kind = "push"`` (a person shoving it): the same ``delta`` (m or deg) over ``duration_s`` (s)
    on a smooth profile (`labdrone.drone.sim.dynamics.Plant.push`), so that the accelerometer,
    gyro, flow and ultrasound see it as real motion; a displacement is invisible to them.
    """

    t_s: float
    axis: str
    delta: float
    kind: str = "velocity"
    duration_s: float = 0.0

    def __post_init__(self) -> None:
        if self.axis not in KICK_AXES:
            raise ValueError(f"KickConfig.axis: expected one of {KICK_AXES}; got {self.axis!r}")
        if self.kind not in KICK_KINDS:
            raise ValueError(f"KickConfig.kind: expected one of {KICK_KINDS}; got {self.kind!r}")
        if not (math.isfinite(self.t_s) and math.isfinite(self.delta)):
            raise ValueError(f"KickConfig: t_s and delta must be finite; got {self.t_s!r}, {self.delta!r}")
        if self.kind == "push" and not 0.0 < self.duration_s <= 5.0:
            raise ValueError(f"KickConfig: a push needs 0 < duration_s <= 5 s; got {self.duration_s!r}")

    @property
    def unit(self) -> str:
        """The unit of ``delta``: m/s, deg/s, m or deg."""
        if self.kind == "velocity":
            return "deg/s" if self.axis == "yaw" else "m/s"
        return "deg" if self.axis == "yaw" else "m"


@dataclass(frozen=True)
class NavdataConfig:
    """Navdata as the drone sends it: rate, link delay/jitter/loss and the sensor errors.

    ``rate_hz`` is 200 Hz / n (`check_navdata_rate`): the firmware sends every n-th sample of its
    200 Hz loop.
    """

    rate_hz: float = 200.0
    delay_s: float = 0.032
    jitter_s: float = 0.004
    loss: float = 0.01
    attitude_noise_deg: float = 0.15
    attitude_bias_deg: tuple[float, float] = (0.3, -0.25)  # roll, pitch
    yaw_noise_deg: float = 0.1
    yaw_drift_deg_s: float = 0.03
    velocity_noise_m_s: float = 0.04
    velocity_bias_m_s: tuple[float, float] = (0.02, -0.015)
    velocity_scale_error: float = 0.04
    flow_min_contrast: float = 6.0  # floor texture std (grey levels) the optical flow needs
    altitude_noise_m: float = 0.006
    ultrasound_range_m: float = 6.0
    accel_noise_m_s2: float = 0.08
    # New ultrasound readings per second; between them the packets repeat the last one. 0: a new
    # reading in every packet. The AR.Drone's sonar runs at ~25 Hz (the synthetic flights'
    # altitude_rate_hz, labdrone.estimation.synthetic): a fast vertical push then jumps the
    # altitude by more than a floor-step threshold between two readings (thesis §3.8.1).
    ultrasound_rate_hz: float = 0.0


@dataclass(frozen=True)
class BatteryConfig:
    """Battery: linear drain while the motors run, low-battery flag below ``low_fraction``."""

    initial_fraction: float = 1.0
    flight_time_s: float = 900.0
    low_fraction: float = 0.2


@dataclass(frozen=True)
class VideoConfig:
    """Video link and image faults."""

    delay_s: float = 0.1
    jitter_s: float = 0.015
    drop_probability: float = 0.02
    corrupt_probability: float = 0.005
    noise_std: float = 2.0  # grey levels
    exposure_drift: float = 0.12  # relative gain amplitude of the auto-exposure wander
    exposure_period_s: float = 23.0
    exposure_time_s: float = 0.008  # motion blur length = f * |omega| * exposure_time
    rolling_shutter_s: float = 0.03  # top-to-bottom readout time of the CMOS sensors (0: global shutter)


@dataclass(frozen=True)
class OutageConfig:
    """A period during which no command reaches the drone (com watchdog, then it lands)."""

    t_s: float
    duration_s: float


@dataclass(frozen=True)
class CommandLinkConfig:
    """AT command link: delay, jitter, packet loss (a lost PCMD leaves the previous one active),
    scheduled outages and the firmware's com watchdog timings."""

    delay_s: float = 0.1
    jitter_s: float = 0.01
    loss: float = 0.02
    watchdog_s: float = 0.05  # no command for longer sets the com-watchdog bit
    hover_after_s: float = 0.25  # silence after which the firmware stops obeying the last PCMD: hover
    lost_s: float = 2.0  # then the drone counts the link lost and lands
    outages: tuple[OutageConfig, ...] = ()


@dataclass(frozen=True)
class SlamSensorConfig:
    """The simulated SLAM sensor model (stands in for PTAM; it does no vision).

    The map frame is the world seen through ``scale`` (map units per metre), rotated by
    ``yaw_deg`` and shifted by ``offset`` (map units). Tracking is lost when more than
    ``featureless_fraction`` of the front image is blocks of grey-level std below
    ``min_contrast``, or when |yaw rate| exceeds ``lost_yaw_rate_deg_s``; it recovers in the same
    map after ``relocalise_s`` of good conditions, or starts a new map (new scale, offset) if the
    loss lasted longer than ``reinit_after_s``. Near a planar instrument (PTAM's failure, thesis
    §3.4.5, §3.8.3) it degrades with the share of the front image the instrument panels cover:
    from ``planar_onset_share`` to ``planar_lost_share`` the position/angle noise grows by up to
    ``planar_noise_gain`` times, the drift per metre by ``planar_drift_gain`` times, and the pose
    jumps (steps of std ``planar_jump_m`` in the drift, ``planar_jump_rate_hz`` of them per second
    at full degradation); above ``planar_lost_share`` tracking is lost. The defaults (1.0: no
    view can be more than covered) leave it off. ``enabled = false`` flies the simulator without
    it: no world source at all, as on the real AR.Drone 2.0 (no PTAM on board), so the map-less
    mission can be tested where there is ground truth.
    """

    enabled: bool = True
    scale: float = 0.43
    offset: tuple[float, float, float] = (0.31, -0.12, 0.05)
    yaw_deg: float = 17.0
    position_noise_m: float = 0.012
    angle_noise_deg: float = 0.4
    drift_per_m: float = 0.01
    featureless_fraction: float = 0.6
    min_contrast: float = 5.0
    lost_yaw_rate_deg_s: float = 55.0
    relocalise_s: float = 0.8
    reinit_after_s: float = 4.0
    reinit_scale_range: tuple[float, float] = (0.25, 2.5)
    planar_onset_share: float = 1.0
    planar_lost_share: float = 1.0
    planar_noise_gain: float = 0.0
    planar_drift_gain: float = 0.0
    planar_jump_m: float = 0.0
    planar_jump_rate_hz: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.planar_onset_share <= self.planar_lost_share <= 1.0:
            raise ValueError("SlamSensorConfig: need 0 < planar_onset_share <= planar_lost_share <= 1; got "
                             f"{self.planar_onset_share!r}, {self.planar_lost_share!r}")


@dataclass(frozen=True)
class SimConfig:
    """The whole ``[sim]`` section; ``seed`` makes every random draw reproducible."""

    seed: int = 0
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    kicks: tuple[KickConfig, ...] = ()
    navdata: NavdataConfig = field(default_factory=NavdataConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    command: CommandLinkConfig = field(default_factory=CommandLinkConfig)
    slam: SlamSensorConfig = field(default_factory=SlamSensorConfig)


def _nonneg(r: TableReader, name: str, default: float, hi: float | None = None) -> float:
    return r.float(name, default, lo=0.0, hi=hi)


def _pos(r: TableReader, name: str, default: float, hi: float | None = None) -> float:
    return r.float(name, default, lo=0.0, hi=hi, lo_open=True)


def _prob(r: TableReader, name: str, default: float) -> float:
    return r.float(name, default, lo=0.0, hi=0.5)


def _navdata_rate(r: TableReader, default: float) -> float:
    v = r.float("rate_hz", default, lo=5.0, hi=1.0 / PHYSICS_STEP_S)
    try:
        return check_navdata_rate(v, where=r.key("rate_hz"))
    except ValueError as exc:
        raise LabConfigError(f"{r.file}: {exc}") from None


def parse_sim_config(r: TableReader) -> SimConfig:
    """Validate the ``[sim]`` table (a `labdrone.config_reader.TableReader`); absent keys take defaults."""
    d = r.table("dynamics", required=False)
    dd = DynamicsConfig()
    dyn = DynamicsConfig(
        tilt_time_constant_s=_pos(d, "tilt_time_constant_s", dd.tilt_time_constant_s, 2.0),
        yaw_rate_time_constant_s=_pos(d, "yaw_rate_time_constant_s", dd.yaw_rate_time_constant_s, 2.0),
        climb_time_constant_s=_pos(d, "climb_time_constant_s", dd.climb_time_constant_s, 5.0),
        drag_linear_per_s=_nonneg(d, "drag_linear_per_s", dd.drag_linear_per_s, 5.0),
        drag_quadratic_per_m=_nonneg(d, "drag_quadratic_per_m", dd.drag_quadratic_per_m, 5.0),
        tilt_thrust_compensation=_nonneg(d, "tilt_thrust_compensation", dd.tilt_thrust_compensation, 1.0),
        climb_loss_per_m_s=_nonneg(d, "climb_loss_per_m_s", dd.climb_loss_per_m_s, 0.5),
        hover_brake_time_constant_s=_pos(d, "hover_brake_time_constant_s", dd.hover_brake_time_constant_s, 10.0),
        altitude_max_m=_pos(d, "altitude_max_m", dd.altitude_max_m, 20.0),
        takeoff_altitude_m=d.float("takeoff_altitude_m", dd.takeoff_altitude_m, lo=0.3, hi=2.0),
        takeoff_climb_m_s=_pos(d, "takeoff_climb_m_s", dd.takeoff_climb_m_s, 3.0),
        landing_descent_m_s=_pos(d, "landing_descent_m_s", dd.landing_descent_m_s, 3.0),
        drone_radius_m=_pos(d, "drone_radius_m", dd.drone_radius_m, 1.0),
        crash_vz_m_s=_pos(d, "crash_vz_m_s", dd.crash_vz_m_s, 10.0),
        descent_gain=d.float("descent_gain", dd.descent_gain, lo=0.5, hi=4.0),
    )
    d.finish()

    w = r.table("wind", required=False)
    wd = WindConfig()
    wind = WindConfig(
        mean_m_s=w.vec("mean_m_s", 2, list(wd.mean_m_s), lo=-5.0, hi=5.0),  # type: ignore[arg-type]
        gust_std_m_s=_nonneg(w, "gust_std_m_s", wd.gust_std_m_s, 3.0),
        gust_time_constant_s=_pos(w, "gust_time_constant_s", wd.gust_time_constant_s, 60.0),
    )
    w.finish()

    kicks = []
    for k in r.tables("kicks"):
        axis = k.str("axis", choices=KICK_AXES)
        kind = k.str("kind", "velocity", choices=KICK_KINDS)
        # |delta| limits: 10 m/s, 360 deg/s, 2 m (the room is a few metres), 180 deg
        limit = {("velocity", False): 10.0, ("velocity", True): 360.0, ("displacement", False): 2.0,
                 ("displacement", True): 180.0, ("push", False): 2.0, ("push", True): 180.0}[(kind, axis == "yaw")]
        duration = k.float("duration_s", 0.3, lo=0.02, hi=5.0) if kind == "push" else 0.0
        kicks.append(KickConfig(t_s=k.float("t_s", lo=0.0), axis=axis, kind=kind,
                                delta=k.float("delta", lo=-limit, hi=limit), duration_s=duration))
        k.finish()

    n = r.table("navdata", required=False)
    nd = NavdataConfig()
    nav = NavdataConfig(
        rate_hz=_navdata_rate(n, nd.rate_hz),
        delay_s=_nonneg(n, "delay_s", nd.delay_s, 1.0),
        jitter_s=_nonneg(n, "jitter_s", nd.jitter_s, 0.5),
        loss=_prob(n, "loss", nd.loss),
        attitude_noise_deg=_nonneg(n, "attitude_noise_deg", nd.attitude_noise_deg, 10.0),
        attitude_bias_deg=n.vec("attitude_bias_deg", 2, list(nd.attitude_bias_deg), lo=-10.0, hi=10.0),  # type: ignore[arg-type]
        yaw_noise_deg=_nonneg(n, "yaw_noise_deg", nd.yaw_noise_deg, 10.0),
        yaw_drift_deg_s=n.float("yaw_drift_deg_s", nd.yaw_drift_deg_s, lo=-5.0, hi=5.0),
        velocity_noise_m_s=_nonneg(n, "velocity_noise_m_s", nd.velocity_noise_m_s, 2.0),
        velocity_bias_m_s=n.vec("velocity_bias_m_s", 2, list(nd.velocity_bias_m_s), lo=-1.0, hi=1.0),  # type: ignore[arg-type]
        velocity_scale_error=n.float("velocity_scale_error", nd.velocity_scale_error, lo=-0.5, hi=0.5),
        flow_min_contrast=_nonneg(n, "flow_min_contrast", nd.flow_min_contrast, 128.0),
        altitude_noise_m=_nonneg(n, "altitude_noise_m", nd.altitude_noise_m, 1.0),
        ultrasound_range_m=_pos(n, "ultrasound_range_m", nd.ultrasound_range_m, 20.0),
        accel_noise_m_s2=_nonneg(n, "accel_noise_m_s2", nd.accel_noise_m_s2, 10.0),
        ultrasound_rate_hz=_nonneg(n, "ultrasound_rate_hz", nd.ultrasound_rate_hz, 1.0 / PHYSICS_STEP_S),
    )
    n.finish()

    b = r.table("battery", required=False)
    bd = BatteryConfig()
    bat = BatteryConfig(
        initial_fraction=b.float("initial_fraction", bd.initial_fraction, lo=0.0, hi=1.0),
        flight_time_s=_pos(b, "flight_time_s", bd.flight_time_s, 36000.0),
        low_fraction=b.float("low_fraction", bd.low_fraction, lo=0.0, hi=1.0),
    )
    b.finish()

    v = r.table("video", required=False)
    vd = VideoConfig()
    vid = VideoConfig(
        delay_s=_nonneg(v, "delay_s", vd.delay_s, 2.0),
        jitter_s=_nonneg(v, "jitter_s", vd.jitter_s, 0.5),
        drop_probability=_prob(v, "drop_probability", vd.drop_probability),
        corrupt_probability=_prob(v, "corrupt_probability", vd.corrupt_probability),
        noise_std=_nonneg(v, "noise_std", vd.noise_std, 50.0),
        exposure_drift=_nonneg(v, "exposure_drift", vd.exposure_drift, 0.9),
        exposure_period_s=_pos(v, "exposure_period_s", vd.exposure_period_s, 3600.0),
        exposure_time_s=_nonneg(v, "exposure_time_s", vd.exposure_time_s, 0.1),
        rolling_shutter_s=_nonneg(v, "rolling_shutter_s", vd.rolling_shutter_s, 0.1),
    )
    v.finish()

    c = r.table("command", required=False)
    cd = CommandLinkConfig()
    outages = []
    for o in c.tables("outages"):
        outages.append(OutageConfig(t_s=o.float("t_s", lo=0.0), duration_s=_pos(o, "duration_s", 1.0, 3600.0)))
        o.finish()
    cmd = CommandLinkConfig(
        delay_s=_nonneg(c, "delay_s", cd.delay_s, 2.0),
        jitter_s=_nonneg(c, "jitter_s", cd.jitter_s, 0.5),
        loss=_prob(c, "loss", cd.loss),
        watchdog_s=_pos(c, "watchdog_s", cd.watchdog_s, 1.0),
        hover_after_s=_pos(c, "hover_after_s", cd.hover_after_s, 10.0),
        lost_s=_pos(c, "lost_s", cd.lost_s, 60.0),
        outages=tuple(outages),
    )
    c.finish()

    s = r.table("slam", required=False)
    sd = SlamSensorConfig()
    rng = s.vec("reinit_scale_range", 2, list(sd.reinit_scale_range), lo=0.01, hi=100.0)
    if rng[0] >= rng[1]:
        raise s.error("reinit_scale_range", "[min, max] with min < max", list(rng))
    onset = s.float("planar_onset_share", sd.planar_onset_share, lo=0.0, hi=1.0, lo_open=True)
    lost = s.float("planar_lost_share", sd.planar_lost_share, lo=0.0, hi=1.0, lo_open=True)
    if onset > lost:
        raise s.error("planar_onset_share", f"<= planar_lost_share ({lost:g})", onset)
    slam = SlamSensorConfig(
        enabled=s.bool("enabled", sd.enabled),
        scale=s.float("scale", sd.scale, lo=0.01, hi=100.0),
        offset=s.vec("offset", 3, list(sd.offset)),  # type: ignore[arg-type]
        yaw_deg=s.float("yaw_deg", sd.yaw_deg, lo=-180.0, hi=180.0),
        position_noise_m=_nonneg(s, "position_noise_m", sd.position_noise_m, 1.0),
        angle_noise_deg=_nonneg(s, "angle_noise_deg", sd.angle_noise_deg, 20.0),
        drift_per_m=_nonneg(s, "drift_per_m", sd.drift_per_m, 0.5),
        featureless_fraction=s.float("featureless_fraction", sd.featureless_fraction, lo=0.0, hi=1.0, lo_open=True),
        min_contrast=_nonneg(s, "min_contrast", sd.min_contrast, 128.0),
        lost_yaw_rate_deg_s=_pos(s, "lost_yaw_rate_deg_s", sd.lost_yaw_rate_deg_s, 1000.0),
        relocalise_s=_nonneg(s, "relocalise_s", sd.relocalise_s, 60.0),
        reinit_after_s=_pos(s, "reinit_after_s", sd.reinit_after_s, 600.0),
        reinit_scale_range=(rng[0], rng[1]),
        planar_onset_share=onset, planar_lost_share=lost,
        planar_noise_gain=_nonneg(s, "planar_noise_gain", sd.planar_noise_gain, 100.0),
        planar_drift_gain=_nonneg(s, "planar_drift_gain", sd.planar_drift_gain, 1000.0),
        planar_jump_m=_nonneg(s, "planar_jump_m", sd.planar_jump_m, 2.0),
        planar_jump_rate_hz=_nonneg(s, "planar_jump_rate_hz", sd.planar_jump_rate_hz, 30.0),
    )
    s.finish()

    sim = SimConfig(
        seed=r.int("seed", 0, lo=0), dynamics=dyn, wind=wind, kicks=tuple(sorted(kicks, key=lambda k: k.t_s)),
        navdata=nav, battery=bat, video=vid, command=cmd, slam=slam,
    )
    r.finish()
    return sim
