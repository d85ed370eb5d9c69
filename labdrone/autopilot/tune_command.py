"""``labdrone tune``: margins and step figures of the loops the mission flies, over the link's delays.

Runnable on its own: ``python -m labdrone.autopilot.tune_command [--delay-ms 100] [--json]``.
The plant is the lab's by default (``--plant lab``: tum's model with the command gains of the
lab's ``[firmware]`` limits, `loop_analysis.firmware_scaled_params`; ``--lab TOML`` chooses the
lab). For each axis of the travel gains it prints the python-control figures of the linear loop
(Padé delay) at ``--delay-ms``: gain and phase margins, crossover, the delay the loop tolerates,
and the reference step response (rise, overshoot, settling); with ``--simulate`` also the step
of the closed-loop simulation on the nonlinear model (saturations, descend gain, true delay).
Then every gain set that flies (`gains.flown_gain_sets`: the travel gains and the precision
holds, each at its in-flight factors) over the command delays 0 .. ``--max-delay-ms``, each delay
with the gains flown at it (the precision holds are scheduled on the delay; past the schedule's
200 ms, where the mission refuses to fly, its softest set): phase and gain margin at 0, 100 and
200 ms and the worst of the sweep. ``--check`` exits 1 unless each of
them keeps PM >= 45 deg and GM >= 6 dB at every delay of the sweep, naming the loop, the axis,
the factor and the delay that fails.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from labdrone.autopilot.closed_loop import simulate_closed_loop, step_figures
from labdrone.autopilot.controller import Autopilot
from labdrone.autopilot.gains import AXES, PRECISION_SCHEDULE, AutopilotGains, AxisGains, flown_gain_sets
from labdrone.autopilot.loop_analysis import (DelayMargins, analyse_gains, firmware_scaled_params,
                                              margins_over_delays, sweep_delays)
from labdrone.autopilot.setpoint import Setpoint
from labdrone.estimation.params import PredictionParams

__all__ = ["add_arguments", "run", "main", "parse_gain_override", "FlownMargins", "flown_loop_margins",
           "check_flown_loops", "REQUIRED_PM_DEG", "REQUIRED_GM_DB"]

REQUIRED_PM_DEG = 45.0
REQUIRED_GM_DB = 6.0
_LOOPS = ("travel", "precision")
_REPORTED_DELAYS_MS = (0.0, 100.0, 200.0)

# Step sizes for --simulate: a goto (beyond the integral zone, saturating a little) and a small
# correction inside the integral zone.
_SIM_STEPS = MappingProxyType(
    {"x": (1.0, 0.15), "y": (1.0, 0.15), "z": (0.5, 0.15), "yaw": (math.radians(90.0), math.radians(10.0))}
)


def parse_gain_override(text: str) -> tuple[str | None, str, str, float]:
    """``"z.kp=0.8"`` -> (None, "z", "kp", 0.8): a travel gain (the precision set inherits z and
    yaw); ``"precision.x.kp=0.9"`` -> ("precision", "x", "kp", 0.9): a gain of one flown set only.
    Raises ``argparse.ArgumentTypeError`` when malformed."""
    try:
        key, value = text.split("=", 1)
        parts = key.strip().split(".")
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--set expects [LOOP.]AXIS.FIELD=VALUE (e.g. z.kp=0.8); got {text!r}") from None
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"--set expects [LOOP.]AXIS.FIELD=VALUE (e.g. z.kp=0.8); got {text!r}")
    loop = parts[0] if len(parts) == 3 else None
    axis, name = parts[-2], parts[-1]
    if loop is not None and loop not in _LOOPS:
        raise argparse.ArgumentTypeError(f"--set: unknown loop {loop!r} in {text!r}; expected one of {_LOOPS}")
    if axis not in AXES:
        raise argparse.ArgumentTypeError(f"--set: unknown axis {axis!r} in {text!r}; expected one of {AXES}")
    return loop, axis, name, number


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tune`` options to ``parser``."""
    parser.add_argument("--delay-ms", type=float, default=100.0,
                        help="command delay (ms) of the per-axis table and step figures, default 100")
    parser.add_argument("--rate-hz", type=float, default=30.0,
                        help="control rate (Hz): half a period is added as zero-order-hold delay; 0 = none")
    parser.add_argument("--pade-order", type=int, default=4, help="order of the Padé delay approximation")
    parser.add_argument("--gains", choices=("shipped", "tum"), default="shipped",
                        help="the mission's flown gains (travel and precision holds) or tum_ardrone's converted "
                             "defaults (one set)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], type=parse_gain_override,
                        metavar="[LOOP.]AXIS.FIELD=VALUE",
                        help="override one gain, e.g. --set z.kp=0.8 (travel) or --set precision.x.kd=0.7 (repeatable)")
    parser.add_argument("--plant", choices=("lab", "model", "firmware"), default="lab",
                        help="command gains of the plant: the lab's [firmware] limits (default), tum's fitted model "
                             "(c4, c6, c8) or the default firmware limits (euler_angle_max 0.21 rad, control_yaw "
                             "1.75 rad/s, control_vz_max 0.7 m/s)")
    parser.add_argument("--lab", metavar="TOML", default=None,
                        help="lab description whose [firmware] limits make --plant lab (default: the shipped one)")
    parser.add_argument("--factor", type=float, default=1.0,
                        help="in-flight gain factor of the per-axis table (0.75 = localisation lost); the sweep "
                             "covers every factor the mission flies")
    parser.add_argument("--max-delay-ms", type=float, default=200.0,
                        help="largest command delay (ms) of the sweep --check requires the margins over, default 200")
    parser.add_argument("--delay-step-ms", type=float, default=10.0, help="step of the delay sweep (ms), default 10")
    parser.add_argument("--simulate", action="store_true",
                        help="also step the closed-loop simulation on the nonlinear model")
    parser.add_argument("--check", action="store_true",
                        help=f"exit 1 unless every flown loop keeps PM >= {REQUIRED_PM_DEG:g} deg and GM >= "
                             f"{REQUIRED_GM_DB:g} dB at every delay from 0 to --max-delay-ms")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


GainSets = Callable[[float], dict[str, tuple[AutopilotGains, tuple[float, ...]]]]
"""Command delay (s) -> the gain sets flown there (name -> (gains, in-flight factors))."""


def _gain_sets(args: argparse.Namespace) -> GainSets:
    travel = AutopilotGains() if args.gains == "shipped" else AutopilotGains.tum_reference()
    for loop, axis, name, value in args.overrides:
        if loop is None:
            travel = travel.with_axis(axis, **{name: value})
    if args.gains == "tum":
        if any(loop is not None for loop, *_ in args.overrides):
            raise ValueError("--set LOOP.AXIS.FIELD needs --gains shipped (tum's defaults are one set)")
        return lambda delay_s: {"tum": (travel, (1.0,))}
    own = [(loop, axis, name, value) for loop, axis, name, value in args.overrides if loop is not None]

    def sets_at(delay_s: float) -> dict[str, tuple[AutopilotGains, tuple[float, ...]]]:
        sets = flown_gain_sets(travel, delay_s=min(delay_s, PRECISION_SCHEDULE[-1][0]))
        for loop, axis, name, value in own:
            gains, factors = sets[loop]
            sets[loop] = (gains.with_axis(axis, **{name: value}), factors)
        return sets

    return sets_at


def _plant(args: argparse.Namespace) -> PredictionParams:
    if args.plant == "model":
        return PredictionParams()
    if args.plant == "firmware":
        return firmware_scaled_params()
    from labdrone.lab import default_lab_path, load_lab

    return firmware_scaled_params(limits=load_lab(args.lab if args.lab is not None else default_lab_path()).firmware)


@dataclass(frozen=True)
class FlownMargins:
    """One flown loop at one command delay: the axis gains flown there and their `DelayMargins`."""

    gains: AxisGains
    margins: DelayMargins


def flown_loop_margins(
    sets_at: GainSets,
    *,
    delays_s: tuple[float, ...],
    params: PredictionParams,
    rate_hz: float | None = 30.0,
    pade_order: int = 4,
) -> dict[str, dict[str, dict[float, tuple[FlownMargins, ...]]]]:
    """loop -> axis -> factor -> the loop flown at each command delay of ``delays_s`` (s) and its
    margins there. ``sets_at(delay_s)`` gives the gain sets flown at a delay, as
    `gains.flown_gain_sets` does: the precision holds are scheduled on the delay, so each delay
    is analysed with the gains flown at it."""
    out: dict[str, dict[str, dict[float, list[FlownMargins]]]] = {}
    done: dict[tuple, DelayMargins] = {}  # the precision set shares z and yaw with travel
    for delay_s in delays_s:
        for loop, (gains, factors) in sets_at(delay_s).items():
            for axis in AXES:
                g = gains.axis(axis)
                for factor in factors:
                    key = (g, axis in ("x", "y"), factor, delay_s)
                    if key not in done:
                        (done[key],) = margins_over_delays(axis, gains, delays_s=(delay_s,), rate_hz=rate_hz,
                                                           params=params, pade_order=pade_order, factor=factor)
                    out.setdefault(loop, {}).setdefault(axis, {}).setdefault(factor, []).append(
                        FlownMargins(g, done[key]))
    return {loop: {axis: {f: tuple(v) for f, v in by_f.items()} for axis, by_f in axes.items()}
            for loop, axes in out.items()}


def check_flown_loops(margins: dict[str, dict[str, dict[float, tuple[FlownMargins, ...]]]]) -> list[str]:
    """What fails PM >= `REQUIRED_PM_DEG`, GM >= `REQUIRED_GM_DB` (and stability) in
    `flown_loop_margins`: one line per loop, axis and factor, at the first delay that fails."""
    problems = []
    for loop, axes in margins.items():
        for axis, by_factor in axes.items():
            for factor, sweep in by_factor.items():
                where = f"{loop} {axis}" + ("" if factor == 1.0 else f" at factor {factor:g}")
                for fm in sweep:
                    m = fm.margins
                    ms = f"{m.delay_s * 1e3:.0f} ms"
                    if not m.stable:
                        problems.append(f"{where}: unstable at {ms}")
                    elif m.phase_margin_deg < REQUIRED_PM_DEG:
                        problems.append(f"{where}: phase margin {m.phase_margin_deg:.1f} deg < {REQUIRED_PM_DEG:g} at {ms}")
                    elif m.gain_margin_db < REQUIRED_GM_DB:
                        problems.append(f"{where}: gain margin {m.gain_margin_db:.1f} dB < {REQUIRED_GM_DB:g} at {ms}")
                    else:
                        continue
                    break
    return problems


def _simulate_step(
    axis: str, step: float, gains: AutopilotGains, delay_s: float, rate_hz: float, params: PredictionParams
) -> dict[str, float]:
    ap = Autopilot(gains=gains, params=params)
    x0 = np.zeros(10)
    x0[2] = 1.0
    index = {"x": 0, "y": 1, "z": 2, "yaw": 8}[axis]
    goal = x0.copy()
    goal[index] += step
    ap.set_target(Setpoint(goal[0], goal[1], goal[2], goal[8]))
    run_ = simulate_closed_loop(ap, x0, duration_s=30.0, delay_s=delay_s, rate_hz=rate_hz, params=params)
    figures = step_figures(run_.t, run_.x[:, index], start=x0[index], goal=goal[index])
    figures["step"] = step
    figures["reached_s"] = run_.first_reached_s
    return figures


def _finite_or_none(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def _at(sweep: tuple[DelayMargins, ...], delay_ms: float) -> DelayMargins | None:
    return next((m for m in sweep if abs(m.delay_s * 1e3 - delay_ms) < 1e-6), None)


def _margins_json(fm: FlownMargins) -> dict[str, object]:
    m = fm.margins
    return {"delay_s": m.delay_s, "kp": fm.gains.kp, "ki": fm.gains.ki, "kd": fm.gains.kd, "stable": m.stable,
            "phase_margin_deg": _finite_or_none(m.phase_margin_deg), "gain_margin_db": _finite_or_none(m.gain_margin_db)}


def run(args: argparse.Namespace) -> int:
    """Print the figures; returns the exit code (2 on bad options, 1 on a failed --check)."""
    try:
        sets_at = _gain_sets(args)
        gains = next(iter(sets_at(args.delay_ms / 1e3).values()))[0]  # travel (or tum's): the per-axis table
        rate = args.rate_hz if args.rate_hz > 0 else None
        delay_s = args.delay_ms / 1e3
        max_delay_s = args.max_delay_ms / 1e3
        params = _plant(args)
        results = analyse_gains(gains, delay_s=delay_s, rate_hz=rate, pade_order=args.pade_order,
                                factor=args.factor, params=params)
        worst = analyse_gains(gains, delay_s=max_delay_s, rate_hz=rate, pade_order=args.pade_order,
                              factor=args.factor, params=params, step=False)
        delays = sweep_delays(max_delay_s, step_s=args.delay_step_ms / 1e3)
        flown = flown_loop_margins(sets_at, delays_s=delays, params=params, rate_hz=rate, pade_order=args.pade_order)
    except ValueError as exc:
        print(f"labdrone tune: {exc}", file=sys.stderr)
        return 2
    sim_rate = args.rate_hz if args.rate_hz > 0 else 30.0
    sims = {axis: [_simulate_step(axis, step, gains, delay_s, sim_rate, params) for step in _SIM_STEPS[axis]]
            for axis in AXES} if args.simulate else {}
    problems = check_flown_loops(flown)
    if args.json:
        out = {
            "delay_s": delay_s,
            "rate_hz": args.rate_hz,
            "pade_order": args.pade_order,
            "gains": args.gains,
            "plant": args.plant,
            "factor": args.factor,
            "axes": {
                axis: {
                    **{k: _finite_or_none(v) for k, v in r.as_dict().items()},
                    f"stable_at_{args.max_delay_ms:g}ms": worst[axis].stable,
                    f"phase_margin_deg_at_{args.max_delay_ms:g}ms": _finite_or_none(worst[axis].phase_margin_deg),
                    f"gain_margin_db_at_{args.max_delay_ms:g}ms": _finite_or_none(worst[axis].gain_margin_db),
                    **({"simulated_steps": [{k: _finite_or_none(v) for k, v in sim.items()} for sim in sims[axis]]}
                       if sims else {}),
                }
                for axis, r in results.items()
            },
            "loops": {
                loop: {axis: {f"{factor:g}": [_margins_json(fm) for fm in sweep] for factor, sweep in by_f.items()}
                       for axis, by_f in axes.items()}
                for loop, axes in flown.items()
            },
            "requirements": {"phase_margin_deg": REQUIRED_PM_DEG, "gain_margin_db": REQUIRED_GM_DB,
                             "max_delay_s": max_delay_s, "delays_s": list(delays), "met": not problems,
                             "problems": problems},
        }
        print(json.dumps(out, allow_nan=False))
    else:
        _print_tables(args, rate, results, worst, sims, flown)
        print("requirements met" if not problems else "requirements NOT met: " + "; ".join(problems))
    return 1 if (args.check and problems) else 0


def _print_tables(args: argparse.Namespace, rate: float | None, results: dict, worst: dict, sims: dict,
                  flown: dict) -> None:
    first = next(iter(flown))
    print(f"LabDrone loop analysis: {args.gains} gains on the {args.plant} plant, command delay {args.delay_ms:g} ms"
          + (f" + half a {args.rate_hz:g} Hz period" if rate else "")
          + f", Padé order {args.pade_order}, gain factor {args.factor:g}")
    print(f"{first} gains at {args.delay_ms:g} ms:")
    header = (f"{'axis':<5}{'kp':>7}{'ki':>7}{'kd':>7}{'PM deg':>9}{'GM dB':>8}{'wc rad/s':>10}"
              f"{'max delay ms':>14}{'rise s':>8}{'OS %':>7}{'settle s':>10}"
              f"{f'PM@{args.max_delay_ms:g}ms':>12}")
    print(header)
    for axis, r in results.items():
        w = worst[axis]
        print(f"{axis:<5}{r.kp:7.3f}{r.ki:7.3f}{r.kd:7.3f}{r.phase_margin_deg:9.1f}{r.gain_margin_db:8.1f}"
              f"{r.gain_crossover_rad_s:10.2f}{r.max_stable_delay_s * 1e3:14.0f}{r.rise_time_s:8.2f}"
              f"{r.overshoot_pct:7.1f}{r.settling_time_s:10.2f}"
              f"{(w.phase_margin_deg if w.stable else float('nan')):12.1f}")
    print("step figures: the linear loop with its integral always on (rise 10-90 %, settling 2 %);"
          " --simulate for the controller itself")
    if sims:
        print("closed-loop simulation of the controller on the nonlinear model (saturations, integral zone,"
              " true delay):")
        for axis, runs in sims.items():
            for s in runs:
                unit = "deg" if axis == "yaw" else "m"
                step = math.degrees(s["step"]) if axis == "yaw" else s["step"]
                print(f"  {axis:<4} step {step:g} {unit}: rise {s['rise_time_s']:.2f} s, overshoot "
                      f"{s['overshoot_pct']:.1f} %, settling {s['settling_time_s']:.2f} s, "
                      f"reached (0.2 m/5 deg then 2 s) at {s['reached_s']:.2f} s")
    shown = [d for d in _REPORTED_DELAYS_MS if d <= args.max_delay_ms + 1e-9]
    print(f"the loops that fly at command delays 0-{args.max_delay_ms:g} ms (each with the gains flown at that "
          "delay; exact delay + half a period): PM deg / GM dB")
    print(f"{'loop':<10}{'axis':<5}{'factor':>7}" + "".join(f"{f'{d:g} ms':>14}" for d in shown)
          + f"{'worst':>14}{'at':>8}   kp/ki/kd (delays flown)")
    for loop, axes in flown.items():
        for axis, by_factor in axes.items():
            for factor, sweep in by_factor.items():
                cells = []
                for d in shown:
                    fm = next((f for f in sweep if abs(f.margins.delay_s * 1e3 - d) < 1e-6), None)
                    cells.append(f"{'-':>14}" if fm is None else f"{_pair(fm.margins):>14}")
                low = min(sweep, key=lambda f: (f.margins.stable, min(f.margins.phase_margin_deg - REQUIRED_PM_DEG,
                                                                      f.margins.gain_margin_db - REQUIRED_GM_DB)))
                print(f"{loop:<10}{axis:<5}{factor:7.3g}" + "".join(cells)
                      + f"{_pair(low.margins):>14}{low.margins.delay_s * 1e3:6.0f}ms   " + _gain_ranges(sweep))


def _gain_ranges(sweep: tuple[FlownMargins, ...]) -> str:
    """'1/0.05/0.9 (0-100 ms), 0.7/0.05/0.85 (110-200 ms)': the gains flown and the delays they cover."""
    parts: list[tuple[AxisGains, float, float]] = []
    for fm in sweep:
        d = fm.margins.delay_s * 1e3
        if parts and parts[-1][0] == fm.gains:
            parts[-1] = (fm.gains, parts[-1][1], d)
        else:
            parts.append((fm.gains, d, d))
    return ", ".join(f"{g.kp:g}/{g.ki:g}/{g.kd:g} ({lo:.0f}-{hi:.0f} ms)" for g, lo, hi in parts)


def _pair(m: DelayMargins) -> str:
    return "unstable" if not m.stable else f"{m.phase_margin_deg:.1f}/{m.gain_margin_db:.1f}"


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point."""
    parser = argparse.ArgumentParser(prog="labdrone tune", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
