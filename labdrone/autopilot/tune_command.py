"""``labdrone tune``: margins and step figures of the four loops for the configured gains and delay.

Runnable on its own: ``python -m labdrone.autopilot.tune_command [--delay-ms 100] [--json]``.
For each axis it prints the python-control figures of the linear loop (Padé delay): gain and
phase margins, crossover, the delay the loop tolerates, and the reference step response (rise,
overshoot, settling); with ``--simulate`` also the step of the closed-loop simulation on the
nonlinear model (saturations, descend gain, true delay). ``--check`` exits 1 unless every axis
has the required margins at the delay and stays stable up to ``--max-delay-ms``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from types import MappingProxyType

import numpy as np

from labdrone.autopilot.closed_loop import simulate_closed_loop, step_figures
from labdrone.autopilot.controller import Autopilot
from labdrone.autopilot.gains import AXES, AutopilotGains
from labdrone.autopilot.loop_analysis import LoopAnalysis, analyse_gains, firmware_scaled_params
from labdrone.estimation.params import PredictionParams
from labdrone.autopilot.setpoint import Setpoint

__all__ = ["add_arguments", "run", "main", "parse_gain_override", "REQUIRED_PM_DEG", "REQUIRED_GM_DB"]

REQUIRED_PM_DEG = 45.0
REQUIRED_GM_DB = 6.0

# Step sizes for --simulate: a goto (beyond the integral zone, saturating a little) and a small
# correction inside the integral zone.
_SIM_STEPS = MappingProxyType(
    {"x": (1.0, 0.15), "y": (1.0, 0.15), "z": (0.5, 0.15), "yaw": (math.radians(90.0), math.radians(10.0))}
)


def parse_gain_override(text: str) -> tuple[str, str, float]:
    """``"z.kp=0.8"`` -> ("z", "kp", 0.8); raises ``argparse.ArgumentTypeError`` when malformed."""
    try:
        key, value = text.split("=", 1)
        axis, name = key.strip().split(".", 1)
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--set expects AXIS.FIELD=VALUE (e.g. z.kp=0.8); got {text!r}") from None
    if axis not in AXES:
        raise argparse.ArgumentTypeError(f"--set: unknown axis {axis!r} in {text!r}; expected one of {AXES}")
    return axis, name, number


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tune`` options to ``parser``."""
    parser.add_argument("--delay-ms", type=float, default=100.0, help="command delay (ms), default 100")
    parser.add_argument("--rate-hz", type=float, default=30.0,
                        help="control rate (Hz): half a period is added as zero-order-hold delay; 0 = none")
    parser.add_argument("--pade-order", type=int, default=4, help="order of the Padé delay approximation")
    parser.add_argument("--gains", choices=("shipped", "tum"), default="shipped",
                        help="start from the shipped gains or tum_ardrone's converted defaults")
    parser.add_argument("--set", dest="overrides", action="append", default=[], type=parse_gain_override,
                        metavar="AXIS.FIELD=VALUE", help="override one gain, e.g. --set z.kp=0.8 (repeatable)")
    parser.add_argument("--plant", choices=("model", "firmware"), default="model",
                        help="command gains of the plant: tum's fitted model (c4, c6, c8) or the "
                             "firmware's PCMD scaling (euler_angle_max, control_yaw, control_vz_max)")
    parser.add_argument("--factor", type=float, default=1.0,
                        help="in-flight gain factor to analyse (0.75 = localisation lost)")
    parser.add_argument("--max-delay-ms", type=float, default=200.0,
                        help="delay up to which --check requires stability (ms), default 200")
    parser.add_argument("--simulate", action="store_true",
                        help="also step the closed-loop simulation on the nonlinear model")
    parser.add_argument("--check", action="store_true",
                        help=f"exit 1 unless PM >= {REQUIRED_PM_DEG:g} deg and GM >= {REQUIRED_GM_DB:g} dB "
                             "and stable up to --max-delay-ms")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _gains(args: argparse.Namespace) -> AutopilotGains:
    gains = AutopilotGains() if args.gains == "shipped" else AutopilotGains.tum_reference()
    for axis, name, value in args.overrides:
        gains = gains.with_axis(axis, **{name: value})
    return gains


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


def _check(results: dict[str, LoopAnalysis], worst: dict[str, LoopAnalysis], max_delay_s: float) -> list[str]:
    problems = []
    for axis, r in results.items():
        if not r.stable:
            problems.append(f"{axis}: unstable at {r.delay_s * 1e3:.0f} ms")
            continue
        if r.phase_margin_deg < REQUIRED_PM_DEG:
            problems.append(f"{axis}: phase margin {r.phase_margin_deg:.1f} deg < {REQUIRED_PM_DEG:g}")
        if r.gain_margin_db < REQUIRED_GM_DB:
            problems.append(f"{axis}: gain margin {r.gain_margin_db:.1f} dB < {REQUIRED_GM_DB:g}")
        if not worst[axis].stable:
            problems.append(f"{axis}: unstable at {max_delay_s * 1e3:.0f} ms")
    return problems


def run(args: argparse.Namespace) -> int:
    """Print the figures; returns the exit code (2 on bad options, 1 on a failed --check)."""
    try:
        gains = _gains(args)
        rate = args.rate_hz if args.rate_hz > 0 else None
        delay_s = args.delay_ms / 1e3
        max_delay_s = args.max_delay_ms / 1e3
        params = PredictionParams() if args.plant == "model" else firmware_scaled_params()
        results = analyse_gains(gains, delay_s=delay_s, rate_hz=rate, pade_order=args.pade_order,
                                factor=args.factor, params=params)
        worst = analyse_gains(gains, delay_s=max_delay_s, rate_hz=rate, pade_order=args.pade_order,
                              factor=args.factor, params=params, step=False)
    except ValueError as exc:
        print(f"labdrone tune: {exc}", file=sys.stderr)
        return 2
    sim_rate = args.rate_hz if args.rate_hz > 0 else 30.0
    sims = {axis: [_simulate_step(axis, step, gains, delay_s, sim_rate, params) for step in _SIM_STEPS[axis]]
            for axis in AXES} if args.simulate else {}
    problems = _check(results, worst, max_delay_s)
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
            "requirements": {"phase_margin_deg": REQUIRED_PM_DEG, "gain_margin_db": REQUIRED_GM_DB,
                             "max_delay_s": max_delay_s, "met": not problems, "problems": problems},
        }
        print(json.dumps(out, allow_nan=False))
    else:
        print(f"LabDrone loop analysis: {args.gains} gains on the {args.plant} plant, command delay {args.delay_ms:g} ms"
              + (f" + half a {args.rate_hz:g} Hz period" if rate else "")
              + f", Padé order {args.pade_order}, gain factor {args.factor:g}")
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
        print("requirements met" if not problems else "requirements NOT met: " + "; ".join(problems))
    return 1 if (args.check and problems) else 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point."""
    parser = argparse.ArgumentParser(prog="labdrone tune", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
