"""Linear analysis of the four loops with python-control: margins and step-response figures.

Plant (per axis, linearised at hover from the prediction model, thesis eq. 3.2-3.6 with
``PredictionParams``; level flight, so the body-frame axes decouple):

- x (forward): u_pitch -> tilt  c3*c4 / (s + c3) -> velocity  c1*c2 / (s + c1) -> position 1/s
  (sin(tilt) ~ tilt; y is the same with u = -u_roll).
- z: u_gaz -> vz  c7*c8 / (s + c7) -> z 1/s (the autopilot divides descending commands by the
  model's descend gain k = 2, so this one linear plant holds both ways).
- yaw: u_yaw -> yaw rate  c5*c6 / (s + c5) -> yaw 1/s.

The command delay ``tau`` (plus half a control period for the zero-order hold of a controller
running at ``rate_hz``) is a Padé approximation in the python-control figures, and exact
(``exp(-j w tau)``) in the cross-check figures computed from the frequency response.

Controller: ``u = kp e + ki int(e) - kd v`` with ``e = r - y`` and ``v = dy/dt`` the *measured*
velocity. Broken at the plant input, the loop is ``L = (kp + ki/s + kd s) G`` (the D acts on
``y`` exactly as it would on ``-e``), so margins are those of a textbook PID; but the reference
does not go through the D term, so the step response is
``y/r = (kp + ki/s) G / (1 + L)``: no derivative kick, a slower, smoother rise.
The analysis ignores the estimator's prediction to "now + delay", which in flight removes part of
the delay: the figures are the conservative (uncompensated) case.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import control as ct
import numpy as np
from numpy.typing import NDArray

from labdrone.autopilot.checks import check_nonnegative, check_positive
from labdrone.autopilot.gains import AXES, AutopilotGains, AxisGains, check_axis
from labdrone.drone.types import FirmwareLimits
from labdrone.estimation.params import PredictionParams

__all__ = [
    "DEFAULT_DELAY_S",
    "DEFAULT_RATE_HZ",
    "AxisPlant",
    "effective_delay",
    "firmware_scaled_params",
    "LoopAnalysis",
    "axis_plant",
    "loop_polynomials",
    "loop_transfer",
    "reference_transfer",
    "exact_margins",
    "analyse_axis",
    "analyse_gains",
    "DelayMargins",
    "margins_over_delays",
    "sweep_delays",
]

DEFAULT_DELAY_S = 0.1  # tum's default control delay (reference/tum-ardrone.md)
DEFAULT_RATE_HZ = 30.0  # AR.Drone command rate, DESIGN.md tick rate


@dataclass(frozen=True)
class AxisPlant:
    """``G(s) = gain * prod(a_i / (s + a_i)) / s``: command -> position (or yaw) of one axis.

    Attributes
    ----------
    axis : str
        "x", "y", "z" or "yaw".
    gain : float
        Steady-state rate per unit command (m/s or rad/s per unit), the product of the chain.
    lag_rates : tuple of float
        Rates a_i (1/s) of the first-order lags in the chain.
    """

    axis: str
    gain: float
    lag_rates: tuple[float, ...]

    @property
    def numerator(self) -> NDArray[np.float64]:
        return np.array([self.gain * float(np.prod(self.lag_rates))])

    @property
    def denominator(self) -> NDArray[np.float64]:
        den = np.array([1.0, 0.0])  # the integrator: rate -> position
        for a in self.lag_rates:
            den = np.polymul(den, [1.0, a])
        return den

    def tf(self) -> ct.TransferFunction:
        """The plant as a python-control transfer function (no delay)."""
        return ct.tf(self.numerator, self.denominator)


def axis_plant(axis: str, params: PredictionParams = PredictionParams()) -> AxisPlant:
    """Linearised plant of ``axis`` from the prediction-model constants (thesis eq. 3.2-3.6)."""
    check_axis(axis)
    if axis in ("x", "y"):
        # dtilt/dt = c3 (c4 u - tilt); dv/dt = c1 (c2 sin(tilt) - v)
        return AxisPlant(axis, params.tilt_per_command * params.c2, (params.c3, params.c1))
    if axis == "z":
        # dvz/dt = c7 (c8 u - vz)
        return AxisPlant(axis, params.c8, (params.c7,))
    # dpsidot/dt = c5 (c6 u - psidot)
    return AxisPlant(axis, params.yaw_rate_per_command, (params.c5,))


def firmware_scaled_params(
    params: PredictionParams = PredictionParams(), limits: FirmwareLimits = FirmwareLimits()
) -> PredictionParams:
    """The model with its command gains taken from the firmware's PCMD scaling instead of the fit
    (`PredictionParams.for_firmware`: c4, c6, c8 from ``limits``, the lags kept).

    tum's fitted c4 = 24 deg of tilt per unit command is twice ``control:euler_angle_max`` = 0.21
    rad (12 deg) that ardrone_autonomy sets; c6 = 90 deg/s and c8 = 0.6 m/s are close to
    ``control_yaw`` = 1.75 rad/s and ``control_vz_max`` = 0.7 m/s. Which one a given drone follows
    depends on its configuration, so the gains are checked against both.
    """
    return PredictionParams.for_firmware(limits, base=params)


def _pade(delay_s: float, order: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if delay_s <= 0.0:
        return np.array([1.0]), np.array([1.0])
    num, den = ct.pade(delay_s, order)
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


def _controller(gains: AxisGains, factor: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Numerator and denominator of ``factor * (kp + ki/s + kd s)`` (improper; only used in L): the
    in-flight factor scales P, D and the integral's rate (`PidAxis`)."""
    kp, ki, kd = factor * gains.kp, factor * gains.ki, factor * gains.kd
    if ki > 0.0:
        return np.array([kd, kp, ki]), np.array([1.0, 0.0])
    return np.array([kd, kp]), np.array([1.0])


def effective_delay(delay_s: float, rate_hz: float | None) -> float:
    """Command delay plus half a control period (zero-order hold), in s."""
    delay_s = check_nonnegative("effective_delay: delay_s", delay_s)
    if rate_hz is None:
        return delay_s
    return delay_s + 0.5 / check_positive("effective_delay: rate_hz (or None)", rate_hz)


def loop_polynomials(
    plant: AxisPlant, gains: AxisGains, *, delay_s: float, pade_order: int = 4, factor: float = 1.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(num_L, den_L, num_r) with ``L = num_L / den_L`` and ``y/r = num_r / (den_L + num_L)``.

    ``delay_s`` is the total delay (already including any zero-order-hold share).
    """
    c_num, c_den = _controller(gains, factor)
    d_num, d_den = _pade(delay_s, pade_order)
    g_num = plant.numerator
    g_den = plant.denominator
    num_l = np.polymul(np.polymul(c_num, g_num), d_num)
    den_l = np.polymul(np.polymul(c_den, g_den), d_den)
    # reference path: kp + ki/s (no D), same denominator c_den as the feedback path
    r_num = np.array([factor * gains.kp, factor * gains.ki]) if gains.ki > 0.0 else np.array([factor * gains.kp])
    num_r = np.polymul(np.polymul(r_num, g_num), d_num)
    return num_l, den_l, num_r


def loop_transfer(
    plant: AxisPlant, gains: AxisGains, *, delay_s: float, pade_order: int = 4, factor: float = 1.0
) -> ct.TransferFunction:
    """Open loop ``L(s)`` broken at the plant input (Padé delay)."""
    num_l, den_l, _ = loop_polynomials(plant, gains, delay_s=delay_s, pade_order=pade_order, factor=factor)
    return ct.tf(num_l, den_l)


def reference_transfer(
    plant: AxisPlant, gains: AxisGains, *, delay_s: float, pade_order: int = 4, factor: float = 1.0
) -> ct.TransferFunction:
    """Closed loop from setpoint to position ``(kp + ki/s) G / (1 + L)`` (D on the measurement)."""
    num_l, den_l, num_r = loop_polynomials(plant, gains, delay_s=delay_s, pade_order=pade_order, factor=factor)
    n = max(len(den_l), len(num_l))
    den_cl = np.pad(den_l, (n - len(den_l), 0)) + np.pad(num_l, (n - len(num_l), 0))
    return ct.tf(num_r, den_cl)


def _open_loop_response(
    plant: AxisPlant, gains: AxisGains, w: NDArray[np.float64], *, delay_s: float, factor: float
) -> NDArray[np.complex128]:
    """``L(j w)`` with the exact delay ``exp(-j w delay)``."""
    c_num, c_den = _controller(gains, factor)
    jw = 1j * w
    c = np.polyval(c_num, jw) / np.polyval(c_den, jw)
    g = np.polyval(plant.numerator, jw) / np.polyval(plant.denominator, jw)
    return c * g * np.exp(-jw * delay_s)


def exact_margins(
    plant: AxisPlant,
    gains: AxisGains,
    *,
    delay_s: float,
    factor: float = 1.0,
    w: NDArray[np.float64] | None = None,
) -> dict[str, float]:
    """Margins of the loop with the exact delay, from its frequency response on a dense grid.

    Returns ``gain_margin_db`` (at the first -180 deg crossing above the gain crossover, inf if
    none), ``phase_margin_deg`` and ``crossover_rad_s`` (the gain crossover with the smallest phase
    margin), and ``delay_margin_s`` (extra delay that would make the loop marginal:
    min over crossovers of PM_i / w_i). Used to check the Padé figures and to bound the delay.
    """
    if w is None:
        w = np.logspace(-3, 3, 60001)
    resp = _open_loop_response(plant, gains, w, delay_s=delay_s, factor=factor)
    mag = np.abs(resp)
    phase = np.unwrap(np.angle(resp))
    # Anchor the unwrapped phase on the low-frequency asymptote: -90 deg per integrator in the loop
    # (the plant's, and the controller's when ki > 0).
    n_int = 2 if gains.ki > 0.0 else 1
    phase -= 2.0 * math.pi * round((phase[0] + n_int * math.pi / 2) / (2.0 * math.pi))
    phase_deg = np.degrees(phase)
    crossings = np.nonzero(np.diff(np.sign(mag - 1.0)) != 0)[0]
    pm, wc, dm = math.inf, math.nan, math.inf
    for i in crossings:
        frac = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        wi = w[i] + frac * (w[i + 1] - w[i])
        pmi = 180.0 + phase_deg[i] + frac * (phase_deg[i + 1] - phase_deg[i])
        if pmi < pm:
            pm, wc = pmi, wi
        dm = min(dm, math.radians(pmi) / wi if pmi > 0.0 else 0.0)
    gm_db = math.inf
    above = phase_deg + 180.0
    down = np.nonzero((above[:-1] >= 0.0) & (above[1:] < 0.0))[0]
    for i in down:
        if not math.isnan(wc) and w[i + 1] < wc:
            continue
        frac = above[i] / (above[i] - above[i + 1])
        m = mag[i] + frac * (mag[i + 1] - mag[i])
        gm_db = -20.0 * math.log10(m)
        break
    return {"gain_margin_db": gm_db, "phase_margin_deg": pm, "crossover_rad_s": wc, "delay_margin_s": dm}


@dataclass(frozen=True)
class LoopAnalysis:
    """Figures of one axis' loop (units in the names; margins of the Padé model by python-control,
    ``exact_*`` from the frequency response with the true delay)."""

    axis: str
    kp: float
    ki: float
    kd: float
    factor: float
    delay_s: float
    effective_delay_s: float
    pade_order: int
    stable: bool
    gain_margin_db: float
    phase_margin_deg: float
    gain_crossover_rad_s: float
    phase_crossover_rad_s: float
    exact_gain_margin_db: float
    exact_phase_margin_deg: float
    delay_margin_s: float
    max_stable_delay_s: float
    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    peak_time_s: float

    def as_dict(self) -> dict[str, float | str | int | bool]:
        return asdict(self)


def _db(gm: float) -> float:
    if gm is None or not math.isfinite(gm) or gm <= 0.0:
        return math.inf
    return 20.0 * math.log10(gm)


def analyse_axis(
    axis: str,
    gains: AutopilotGains = AutopilotGains(),
    *,
    delay_s: float = DEFAULT_DELAY_S,
    rate_hz: float | None = DEFAULT_RATE_HZ,
    params: PredictionParams = PredictionParams(),
    pade_order: int = 4,
    factor: float = 1.0,
    step: bool = True,
) -> LoopAnalysis:
    """Margins and unit-step figures of one axis at a command delay (s) and control rate (Hz).

    ``factor`` scales the loop as the in-flight gain reduction does (e.g. 0.75 when lost; P, D
    and the integral's rate, `PidAxis`).
    Rise time is 10-90 %, settling to within 2 %, overshoot in % of the step; ``step=False``
    skips the step response (its figures are then nan), e.g. for delay sweeps.
    """
    check_axis(axis)
    if pade_order < 1:
        raise ValueError(f"pade_order must be >= 1; got {pade_order!r}")
    plant = axis_plant(axis, params)
    g = gains.axis(axis)
    tau = effective_delay(delay_s, rate_hz)
    num_l, den_l, _ = loop_polynomials(plant, g, delay_s=tau, pade_order=pade_order, factor=factor)
    L = ct.tf(num_l, den_l)
    T = reference_transfer(plant, g, delay_s=tau, pade_order=pade_order, factor=factor)
    poles = np.roots(np.asarray(T.den[0][0], dtype=float))
    stable = bool(np.all(poles.real < 0.0))
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(L)
    exact = exact_margins(plant, g, delay_s=tau, factor=factor)
    if stable and step:
        slowest = float(np.min(np.abs(poles.real)))
        t_final = min(max(10.0 / slowest, 5.0), 120.0)
        t = np.linspace(0.0, t_final, 6000)
        info = ct.step_info(T, T=t, SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
        rise, overshoot = float(info["RiseTime"]), float(info["Overshoot"])
        settling, peak_t = float(info["SettlingTime"]), float(info["PeakTime"])
    else:
        rise = overshoot = settling = peak_t = math.nan
    # The exact delay margin is measured at the effective delay; the ZOH share is not a command delay.
    max_delay = delay_s + exact["delay_margin_s"] if stable else 0.0
    return LoopAnalysis(
        axis=axis,
        kp=g.kp,
        ki=g.ki,
        kd=g.kd,
        factor=factor,
        delay_s=delay_s,
        effective_delay_s=tau,
        pade_order=pade_order,
        stable=stable,
        gain_margin_db=_db(gm),
        phase_margin_deg=float(pm) if pm is not None and math.isfinite(pm) else math.inf,
        gain_crossover_rad_s=float(wgc) if wgc is not None else math.nan,
        phase_crossover_rad_s=float(wpc) if wpc is not None else math.nan,
        exact_gain_margin_db=exact["gain_margin_db"],
        exact_phase_margin_deg=exact["phase_margin_deg"],
        delay_margin_s=exact["delay_margin_s"],
        max_stable_delay_s=max_delay,
        rise_time_s=rise,
        overshoot_pct=overshoot,
        settling_time_s=settling,
        peak_time_s=peak_t,
    )


def analyse_gains(
    gains: AutopilotGains = AutopilotGains(),
    *,
    delay_s: float = DEFAULT_DELAY_S,
    rate_hz: float | None = DEFAULT_RATE_HZ,
    params: PredictionParams = PredictionParams(),
    pade_order: int = 4,
    factor: float = 1.0,
    step: bool = True,
) -> dict[str, LoopAnalysis]:
    """`analyse_axis` for x, y, z and yaw."""
    return {
        axis: analyse_axis(axis, gains, delay_s=delay_s, rate_hz=rate_hz, params=params,
                           pade_order=pade_order, factor=factor, step=step)
        for axis in AXES
    }


_SWEEP_W = np.logspace(-3.0, 3.0, 12001)  # 0.05 % steps in w: margins within 0.05 deg / 0.05 dB of the dense grid


@dataclass(frozen=True)
class DelayMargins:
    """One loop at one command delay: exact-delay margins (`exact_margins`) and closed-loop
    stability (poles of the Padé model), at ``delay_s`` plus half a control period."""

    delay_s: float
    stable: bool
    phase_margin_deg: float
    gain_margin_db: float
    crossover_rad_s: float


def sweep_delays(max_delay_s: float, *, step_s: float = 0.01) -> tuple[float, ...]:
    """0, ``step_s``, ... up to and including ``max_delay_s`` (s)."""
    max_delay_s = check_nonnegative("sweep_delays: max_delay_s", max_delay_s)
    step_s = check_positive("sweep_delays: step_s", step_s)
    n = int(math.floor(max_delay_s / step_s + 1e-9))
    delays = [round(i * step_s, 9) for i in range(n + 1)]
    if max_delay_s - delays[-1] > 1e-9:
        delays.append(max_delay_s)
    return tuple(delays)


def margins_over_delays(
    axis: str,
    gains: AutopilotGains,
    *,
    delays_s: tuple[float, ...],
    rate_hz: float | None = DEFAULT_RATE_HZ,
    params: PredictionParams = PredictionParams(),
    pade_order: int = 4,
    factor: float = 1.0,
) -> tuple[DelayMargins, ...]:
    """`DelayMargins` of one axis' loop at each command delay of ``delays_s`` (s): the delay sweep
    ``labdrone tune --check`` runs. Faster than `analyse_axis` per delay (no step response, no
    python-control margins), so a whole mission's loops sweep 0-200 ms in about a second."""
    check_axis(axis)
    plant = axis_plant(axis, params)
    g = gains.axis(axis)
    out = []
    for delay_s in delays_s:
        tau = effective_delay(delay_s, rate_hz)
        num_l, den_l, _ = loop_polynomials(plant, g, delay_s=tau, pade_order=pade_order, factor=factor)
        n = max(len(den_l), len(num_l))
        den_cl = np.pad(den_l, (n - len(den_l), 0)) + np.pad(num_l, (n - len(num_l), 0))
        stable = bool(np.all(np.roots(np.trim_zeros(den_cl, "f")).real < 0.0))
        m = exact_margins(plant, g, delay_s=tau, factor=factor, w=_SWEEP_W)
        out.append(DelayMargins(delay_s=float(delay_s), stable=stable, phase_margin_deg=float(m["phase_margin_deg"]),
                                gain_margin_db=float(m["gain_margin_db"]), crossover_rad_s=float(m["crossover_rad_s"])))
    return tuple(out)
