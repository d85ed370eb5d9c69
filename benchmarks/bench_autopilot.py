"""Cost of the autopilot: one control step, a landmark setpoint, the loop analysis, the delay sweep of
every flown loop (``labdrone tune --check``), a closed-loop run.

Run: ``python benchmarks/bench_autopilot.py`` (readable medians) or ``--json`` (one JSON object,
figure -> value). The control step is what the 30 Hz tick pays; its budget is 33 ms, so the figure
to read is the fraction of the tick it takes.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import cv2
import numpy as np

from labdrone.autopilot import Autopilot, Setpoint, fronto_parallel_camera_to_object, landmark_setpoint
from labdrone.autopilot.closed_loop import simulate_closed_loop
from labdrone.autopilot.gains import flown_gain_sets
from labdrone.autopilot.loop_analysis import analyse_gains, firmware_scaled_params, sweep_delays
from labdrone.autopilot.tune_command import flown_loop_margins
from labdrone.geometry import FRONT_CAMERA_TO_BODY_ROTATION, camera_to_body, make_transform
from labdrone.estimation.state import StateEstimate


def _median_us(fn, *, repeat: int, number: int) -> float:
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number)
    return statistics.median(samples) * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)

    ap = Autopilot()
    ap.set_target(Setpoint(2.0, -1.0, 1.5, math.radians(120.0)))
    states = []
    for k in range(1000):
        x = np.zeros(10)
        x[0:3] = rng.uniform(-2, 2, 3)
        x[3:6] = rng.uniform(-0.5, 0.5, 3)
        x[8] = rng.uniform(-math.pi, math.pi)
        states.append(StateEstimate(t=k / 30 + 0.1, x=x, P=np.eye(10), source="world"))
    tick = {"k": 0}

    def control_step() -> None:
        # each repeat replays the 1000 states; the clock steps back once per repeat (not integrated)
        state = states[tick["k"] % len(states)]
        ap.update(state, state.t - 0.1, metric=True)
        tick["k"] += 1

    step_us = _median_us(control_step, repeat=15, number=1000)

    front = camera_to_body(FRONT_CAMERA_TO_BODY_ROTATION, np.array([0.2, 0.0, 0.0]))
    panel = make_transform(np.column_stack(((0, -1, 0), (0, 0, -1), (1, 0, 0))).astype(float),
                           np.array([3.0, 1.0, 1.5]))
    standoff = fronto_parallel_camera_to_object(1.0)
    landmark_us = _median_us(lambda: landmark_setpoint(panel, standoff, front), repeat=15, number=500)

    analysis_ms = _median_us(lambda: analyse_gains(), repeat=3, number=1) / 1e3
    plant, delays = firmware_scaled_params(), sweep_delays(0.2)
    sweep_ms = _median_us(lambda: flown_loop_margins(flown_gain_sets(), delays_s=delays, params=plant),
                          repeat=3, number=1) / 1e3

    def closed_loop() -> None:
        a = Autopilot()
        a.set_target(Setpoint(1.0, 0.5, 1.2, 0.5))
        x0 = np.zeros(10)
        x0[2] = 1.0
        simulate_closed_loop(a, x0, duration_s=20.0, delay_s=0.1)

    run_s = _median_us(closed_loop, repeat=3, number=1) / 1e6
    figures = {
        "control_step_us": step_us,
        "control_step_fraction_of_30hz_tick": step_us * 1e-6 * 30.0,
        "landmark_setpoint_us": landmark_us,
        "analyse_four_axes_ms": analysis_ms,
        "flown_loops_delay_sweep_ms": sweep_ms,
        "closed_loop_20s_run_s": run_s,
        "closed_loop_speedup_vs_real_time": 20.0 / run_s,
    }
    if args.json:
        print(json.dumps(figures))
    else:
        print("autopilot benchmark (medians, one core)")
        print(f"  one control step (Autopilot.update):   {step_us:8.1f} us  "
              f"({figures['control_step_fraction_of_30hz_tick'] * 100:.3f} % of a 30 Hz tick)")
        print(f"  landmark_setpoint:                     {landmark_us:8.1f} us")
        print(f"  loop analysis of the four axes:        {analysis_ms:8.1f} ms")
        print(f"  flown loops over 0-200 ms (21 delays): {sweep_ms:8.1f} ms")
        print(f"  closed-loop run, 20 s at 30 Hz:        {run_s * 1e3:8.1f} ms  "
              f"({figures['closed_loop_speedup_vs_real_time']:.0f}x real time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
