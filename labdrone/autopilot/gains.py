"""PID gains of the four loops (x, y, z, yaw) and the factors that scale them in flight.

Units are SI and the sign conventions of ``labdrone.drone.types.Command``: each loop's output is a
normalised command per unit of error (m or rad), per unit of measured rate (m/s or rad/s) for the
D term and per unit of integrated error (m s or rad s) for the I term. The x and y loops act on the
error rotated into the body frame (forward, left), so their gains are body-axis gains.

``AutopilotGains()`` holds the shipped, tuned travel gains; `precision_gains` the set the mission
holds a landmark-relative view with (the inspection, the pad), scheduled on the link's command
delay (`PRECISION_SCHEDULE`); `flown_gain_sets` both, with the in-flight factors each flies at:
what ``labdrone tune --check`` analyses at every delay from 0 to 200 ms.
``AutopilotGains.tum_reference()`` is the tum_ardrone defaults (``cfg/AutopilotParams.cfg``,
reference/tum-ardrone.md) converted to these units, kept for comparison. The tuning and its
margins are in ``loop_analysis`` and ``docs/tuning.md``; ``tests/autopilot/test_margins.py`` holds
the flown gains to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Mapping

from labdrone.autopilot.checks import check_at_least, check_finite

__all__ = ["AxisGains", "AutopilotGains", "AXES", "PARAMETER_TABLE", "PRECISION_SCHEDULE", "check_axis",
           "precision_gains", "flown_gain_sets"]

AXES: tuple[str, ...] = ("x", "y", "z", "yaw")


def check_axis(axis: str) -> str:
    """Return ``axis`` if it names one of the four loops, else raise ``ValueError``."""
    if axis not in AXES:
        raise ValueError(f"unknown autopilot axis; expected one of {AXES}, got {axis!r}")
    return axis


@dataclass(frozen=True)
class AxisGains:
    """Gains and limits of one loop.

    Attributes
    ----------
    kp : float
        Command per unit of error (1/m, or 1/rad for yaw).
    ki : float
        Command per unit of integrated error (1/(m s), 1/(rad s)); 0 disables the integral.
    kd : float
        Command per unit of measured rate (s/m, s/rad); applied to the estimated velocity (or yaw
        rate) with a minus sign, never to a difference of errors.
    integral_limit : float
        Largest magnitude of the integral's contribution ``ki * I`` to the command (normalised).
    output_min, output_max : float
        Limits of the loop's command (normalised, inside [-1, 1]).
    integral_zone : float
        The integral only accumulates while ``|error|`` is below this (m or rad; inf: always).
        It trims a steady bias near the target without winding up during a long approach
        (integral separation), which is what makes an integral on x/y affordable.
    """

    kp: float
    ki: float
    kd: float
    integral_limit: float
    output_min: float
    output_max: float
    integral_zone: float = math.inf

    def __post_init__(self) -> None:
        zone = float(self.integral_zone)
        if math.isnan(zone) or zone <= 0.0:
            raise ValueError(f"AxisGains.integral_zone must be > 0 (inf: always integrate); got {self.integral_zone!r}")
        for name in ("kp", "ki", "kd", "integral_limit"):
            check_at_least(f"AxisGains.{name}", getattr(self, name), 0.0)
        lo = check_at_least("AxisGains.output_min", self.output_min, -1.0)
        hi = check_finite("AxisGains.output_max", self.output_max)
        if not lo < 0.0 < hi <= 1.0:
            raise ValueError(
                "AxisGains output limits must satisfy -1 <= output_min < 0 < output_max <= 1; "
                f"got output_min={self.output_min!r}, output_max={self.output_max!r}"
            )


def _horizontal() -> AxisGains:
    # loop_analysis at 100 ms command delay + half a 30 Hz period: PM 54 deg, GM 15 dB, PM 45 deg
    # at 200 ms. tum (kp 0.5, kd 0.35, no integral) has PM 43 deg here. The integral, active only
    # within 0.2 m of the target (integral separation), trims a tilt bias: in the simulator
    # (attitude trim, navdata biases) the hover offset drops from ~7 cm to ~4 cm; a 0.05 m/s^2
    # draught is removed instead of leaving 3.4 cm. Its cost: ~7 % overshoot on steps inside the
    # zone (a 1 m goto: < 2 %). The limit 0.5 is PredictionParams.tilt_command_clip: beyond it
    # the model (and tum) saturates.
    return AxisGains(kp=0.35, ki=0.03, kd=0.35, integral_limit=0.1, output_min=-0.5, output_max=0.5,
                     integral_zone=0.2)


def _vertical() -> AxisGains:
    # tum: kp 0.6, ki 0.001, kd 0.1 with gaz in [-0.25, 0.8] after its rise factor 2.5 (crossover
    # 0.33 rad/s, rise 4.3 s). We invert the model's doubled descent gain instead of a rise factor
    # (see Autopilot), so one linear plant holds both ways: PM 63 deg, GM 34 dB, rise 2.5 s,
    # overshoot 8 %, settling 8.9 s. The small ki takes up a steady gaz bias (battery sag,
    # ground effect) within the integral cap 0.2 (tum's), near the target only (0.3 m).
    return AxisGains(kp=1.2, ki=0.01, kd=0.5, integral_limit=0.2, output_min=-0.25, output_max=0.8,
                     integral_zone=0.3)


def _yaw() -> AxisGains:
    # tum: 0.05 per degree = 2.86 per rad (PM 50 deg, GM 7.7 dB, 3 dB left at 200 ms). kp 1.8 and a
    # little D on the yaw rate: PM 69 deg, GM 13 dB (8 dB at 200 ms), rise 0.45 s, no overshoot.
    # The command is limited to 0.5 (45 deg/s in the model, 50 deg/s with the firmware's
    # control_yaw): tum's fast pure rotations made PTAM lose tracking.
    return AxisGains(kp=1.8, ki=0.0, kd=0.05, integral_limit=0.0, output_min=-0.5, output_max=0.5,
                     integral_zone=math.radians(20.0))


# Ground-station tunables (MAVLink param_id <= 16 chars): name -> (axis or None, field, min, max,
# unit, description). Plain data, so the telemetry side builds its ParamSpecs from it without this
# package importing telemetry.
_AXIS_FIELDS = (
    ("KP", "kp", 0.0, 10.0, ("1/m", "1/rad"), "proportional gain"),
    ("KI", "ki", 0.0, 2.0, ("1/(m s)", "1/(rad s)"), "integral gain"),
    ("KD", "kd", 0.0, 5.0, ("s/m", "s/rad"), "derivative gain on the estimated rate"),
    ("ILIM", "integral_limit", 0.0, 1.0, ("", ""), "largest integral contribution"),
    ("MIN", "output_min", -1.0, 0.0, ("", ""), "lowest command"),
    ("MAX", "output_max", 0.0, 1.0, ("", ""), "highest command"),
    ("IZONE", "integral_zone", 0.01, 100.0, ("m", "rad"), "error below which the integral runs"),
)
PARAMETER_TABLE: Mapping[str, tuple[str | None, str, float, float, str, str]] = MappingProxyType({
    **{
        f"PID_{axis.upper()}_{suffix}": (axis, name, lo, hi, units[axis == "yaw"], f"{axis} loop {text}")
        for axis in AXES
        for suffix, name, lo, hi, units, text in _AXIS_FIELDS
    },
    "AP_LOST_FACTOR": (None, "lost_factor", 0.1, 1.0, "", "gain factor while localisation is lost"),
    "AP_MIN_SCALE_F": (None, "min_scale_factor", 0.1, 1.0, "", "gain factor at a poor map scale"),
    "AP_SCALE_GOOD": (None, "scale_error_good", 0.0, 1.0, "", "scale rel. error with full gains"),
    "AP_SCALE_POOR": (None, "scale_error_poor", 0.001, 10.0, "", "scale rel. error with min gains"),
    "AP_UNWIND": (None, "unwind_rate", 1.0, 10.0, "", "integral unwind speed-up on sign change"),
})


@dataclass(frozen=True)
class AutopilotGains:
    """The four loops' gains and the in-flight gain factors.

    Attributes
    ----------
    x, y : AxisGains
        Body forward and body left loops (output: pitch, and minus roll).
    z : AxisGains
        Height loop (output: gaz).
    yaw : AxisGains
        Heading loop (output: yaw command).
    lost_factor : float
        Factor on every loop's P and D terms while the localisation source is lost (tum: 0.75,
        thesis §3.4.4 "reducing all the PID parameters by a factor"); the integral is not scaled
        (`PidAxis`).
    min_scale_factor : float
        Gain factor when the map scale is poor. tum multiplies by its scale accuracy in [0, 1]
        without a floor; a factor near 0 would leave the drone uncontrolled, so we stop here.
    scale_error_good, scale_error_poor : float
        The map scale's relative standard error (the estimator's ``map_scale.accuracy``) at or
        below which the gains are full, and at or above which (or unknown: inf, nan) they are
        ``min_scale_factor``; linear in between. 0.03 is the estimator's "scale good" threshold.
    unwind_rate : float
        How much faster the integral decays when the error has the opposite sign (tum: 2.5).
    """

    x: AxisGains = field(default_factory=_horizontal)
    y: AxisGains = field(default_factory=_horizontal)
    z: AxisGains = field(default_factory=_vertical)
    yaw: AxisGains = field(default_factory=_yaw)
    lost_factor: float = 0.75
    min_scale_factor: float = 0.5
    scale_error_good: float = 0.03
    scale_error_poor: float = 0.3
    unwind_rate: float = 2.5

    def __post_init__(self) -> None:
        for name in ("lost_factor", "min_scale_factor"):
            v = check_at_least(f"AutopilotGains.{name}", getattr(self, name), 0.0)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"AutopilotGains.{name} must be in (0, 1]; got {v!r}")
        check_at_least("AutopilotGains.unwind_rate", self.unwind_rate, 1.0)
        good = check_at_least("AutopilotGains.scale_error_good", self.scale_error_good, 0.0)
        poor = check_at_least("AutopilotGains.scale_error_poor", self.scale_error_poor, 0.0)
        if not poor > good:
            raise ValueError(
                f"AutopilotGains.scale_error_poor must exceed scale_error_good; got {poor!r} <= {good!r}"
            )

    def scale_factor(self, scale_error: float) -> float:
        """Gain factor for a map scale of relative standard error ``scale_error`` (see attributes)."""
        e = float(scale_error)
        if not math.isfinite(e) or e >= self.scale_error_poor:
            return self.min_scale_factor
        if e <= self.scale_error_good:
            return 1.0
        w = (e - self.scale_error_good) / (self.scale_error_poor - self.scale_error_good)
        return 1.0 - w * (1.0 - self.min_scale_factor)

    def axis(self, name: str) -> AxisGains:
        """The gains of loop ``name`` ("x", "y", "z" or "yaw")."""
        return getattr(self, check_axis(name))

    def with_axis(self, name: str, **changes: float) -> "AutopilotGains":
        """A copy with some fields of one loop changed, e.g. ``with_axis("z", kp=0.8)``."""
        known = {f.name for f in fields(AxisGains)}
        unknown = set(changes) - known
        if unknown:
            raise ValueError(f"unknown AxisGains field(s) {sorted(unknown)}; expected some of {sorted(known)}")
        return replace(self, **{check_axis(name): replace(self.axis(name), **changes)})

    def to_params(self) -> dict[str, float]:
        """The gains as ground-station parameters (names and units in `PARAMETER_TABLE`)."""
        return {
            name: float(getattr(self.axis(axis) if axis else self, attr))
            for name, (axis, attr, *_rest) in PARAMETER_TABLE.items()
        }

    def with_params(self, values: Mapping[str, float]) -> "AutopilotGains":
        """A copy with some parameters (by `PARAMETER_TABLE` name) changed; bounds checked."""
        unknown = sorted(set(values) - set(PARAMETER_TABLE))
        if unknown:
            raise ValueError(f"unknown autopilot parameter(s) {unknown}; expected names from PARAMETER_TABLE")
        gains = self
        for name, value in values.items():
            axis, attr, lo, hi, _unit, _text = PARAMETER_TABLE[name]
            v = float(value)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"autopilot parameter {name} must be in [{lo}, {hi}]; got {value!r}")
            gains = gains.with_axis(axis, **{attr: v}) if axis else replace(gains, **{attr: v})
        return gains

    @classmethod
    def tum_reference(cls) -> "AutopilotGains":
        """tum_ardrone's defaults in our units (yaw 0.05/deg -> 2.865/rad; caps as its code; it has
        no integral zone, written as 100 so the values fit the parameter bounds)."""
        horizontal = AxisGains(kp=0.5, ki=0.0, kd=0.35, integral_limit=0.1, output_min=-1.0, output_max=1.0,
                               integral_zone=100.0)
        return cls(
            x=horizontal,
            y=horizontal,
            z=AxisGains(kp=0.6, ki=0.001, kd=0.1, integral_limit=0.2, output_min=-0.25, output_max=0.8,
                        integral_zone=100.0),
            yaw=AxisGains(kp=math.degrees(0.05), ki=0.0, kd=0.0, integral_limit=0.0,
                          output_min=-1.0, output_max=1.0, integral_zone=100.0),
        )



# The precision holds' gains by the command delay the mission declares (the delay its estimator
# compensates): (largest delay (s) the set is flown at, (kp, ki, kd) on x and y). Each set keeps
# PM >= 45 deg and GM >= 6 dB on the lab's plant up to its delay and beyond (see precision_gains).
PRECISION_SCHEDULE: tuple[tuple[float, tuple[float, float, float]], ...] = (
    (0.10, (1.0, 0.05, 0.9)),
    (0.20, (0.7, 0.05, 0.85)),
)


def precision_gains(travel: AutopilotGains | None = None, *, delay_s: float = 0.1) -> AutopilotGains:
    """The horizontal loops stiffened for holding a view of a landmark (the inspection, the pad),
    for a link whose command delay is ``delay_s`` (s; the delay the mission declares and its
    estimator compensates, ``EstimatorConfig.control_delay_s``; default tum's 100 ms).

    Holding within centimetres is a disturbance-rejection problem: a gust of 0.05 m/s (the lab's
    default, 2 s time constant) pushes with drag * 0.05 = 0.02 m/s^2, which the loop can only
    answer with a tilt, i.e. a standing error of (0.02 / g) / (euler_angle_max * kp). With the
    travel gains (kp 0.35) that is 3 cm per standard deviation of the gust, so 2-sigma gusts push
    the drone past the 5 cm of a centred inspection, in slow circles around the stand-off point.

    x and y get the first set of `PRECISION_SCHEDULE` whose delay is at least ``delay_s``; the
    integral zone and limits, z, yaw and the factors stay those of ``travel`` (default
    `AutopilotGains()`). The D term sets the crossover (kd times the tilt gain, about 1.8-2 rad/s);
    kp is as high as the phase left at that crossover allows, and each 100 ms of delay costs 11 deg
    of it. On the plant the lab's drone flies -- tilt per unit command from
    ``control:euler_angle_max`` (0.21 rad, 12 deg; ``loop_analysis.firmware_scaled_params``), not
    tum's fitted 24 deg -- with the command delay plus half a 30 Hz period (PM, GM):

    ====================  ================  ================  ================  ===============
    set (kp, ki, kd)      0 ms              100 ms            200 ms            PM >= 45 up to
    ====================  ================  ================  ================  ===============
    1.0, 0.05, 0.9        58.9 deg 29.4 dB  47.4 deg 13.0 dB  35.9 deg 7.9 dB   120 ms
    0.7, 0.05, 0.85       66.7 deg 30.2 dB  56.3 deg 14.1 dB  46.0 deg 9.1 dB   205 ms
    ====================  ================  ================  ================  ===============

    So up to 100 ms (tum's default and the simulator's link) the stiffer set flies, with 20 ms of
    headroom for the link's jitter; up to 200 ms the softer one, whose linear gust response is
    1.1 cm RMS instead of 0.9 cm (in the simulator campaign its hold was looser: centred 89-96 %
    instead of 97-100 % on the seeds where the stiffer set was tightest). Beyond 200 ms no set
    is given: ``ValueError``. On tum's 24 deg plant (twice the tilt) the sets keep PM 31 and
    39 deg at 100 ms: stable, ringing. ki stays small: a larger integral removes a standing 2 cm
    offset but winds up on the approach and oscillates.
    """
    travel = AutopilotGains() if travel is None else travel
    d = check_at_least("precision_gains: delay_s", delay_s, 0.0)
    chosen = next((kpid for upto, kpid in PRECISION_SCHEDULE if d <= upto + 1e-9), None)
    if chosen is None:
        raise ValueError(f"precision_gains: no gain set keeps 45 deg of phase margin at a command delay of "
                         f"{d * 1e3:.0f} ms; expected <= {PRECISION_SCHEDULE[-1][0] * 1e3:.0f} ms")
    kp, ki, kd = chosen

    def stiff(axis: AxisGains) -> AxisGains:
        return replace(axis, kp=kp, ki=ki, kd=kd)

    return replace(travel, x=stiff(travel.x), y=stiff(travel.y))


def flown_gain_sets(travel: AutopilotGains | None = None, *,
                    delay_s: float) -> dict[str, tuple[AutopilotGains, tuple[float, ...]]]:
    """Every gain set the mission flies at a command delay of ``delay_s`` (s), by name, with the
    in-flight factors it flies at.

    ``"travel"``: ``travel`` (default `AutopilotGains()`) at 1, ``lost_factor`` (localisation
    lost), ``min_scale_factor`` (a poor map scale) and their product (both; `Autopilot.gain_factor`).
    ``"precision"``: `precision_gains` of it for ``delay_s``, flown on metric homography poses (no
    scale factor) at 1 and ``lost_factor``.
    """
    travel = AutopilotGains() if travel is None else travel
    lost = travel.lost_factor
    factors = sorted({1.0, lost, travel.min_scale_factor, lost * travel.min_scale_factor}, reverse=True)
    return {"travel": (travel, tuple(factors)),
            "precision": (precision_gains(travel, delay_s=delay_s), (1.0, lost))}
