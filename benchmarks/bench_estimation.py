"""Estimator cost: one EKF step, one delayed visual update, a 10-minute flight replay.

Usage: ``python benchmarks/bench_estimation.py [--json] [--minutes M]``

- ``step_us``: one navdata step of `DroneEkf` (predict 5 ms + 6-row gated Joseph update), median;
  ``filterpy_step_us``: filterpy's own ``ExtendedKalmanFilter`` predict + update, 10 states,
  6 measurements (linear F, the same sizes), median.
- ``delayed_visual_update_us``: `Estimator.add_visual_pose` for a pose captured 150 ms before the
  newest navdata, i.e. re-filtering 30 buffered 200 Hz packets, median.
- ``replay_realtime_factor``: a synthetic flight (200 Hz navdata, 30 Hz world visual poses, 30 Hz
  commands, tum delays, map scale estimated on the fly) fed in arrival order with a 30 Hz
  ``predict(now + control delay)``: flight seconds per second of CPU time of this process.

Times are CPU time of this process (``time.process_time``), not wall time: the development
machine is shared, and wall time there measures the neighbours. The wall time of the replay is
printed too.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time

import cv2
import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from labdrone.drone.types import VisualPose
from labdrone.estimation.ekf import DroneEkf
from labdrone.estimation.estimator import Estimator
from labdrone.estimation.model import ProcessNoise
from labdrone.estimation.synthetic import FlightScript, generate_flight, replay

cv2.setNumThreads(1)

Q_TRUTH = ProcessNoise(accel_xy=0.1, accel_z=0.1, tilt=0.01, yaw_accel=0.1)


def _median_us(fn, *, repeats: int, number: int) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(number):
            fn()
        samples.append((time.process_time() - t0) / number * 1e6)
    return statistics.median(samples)


def bench_step() -> tuple[float, float]:
    rng = np.random.default_rng(0)
    index = np.array([3, 4, 6, 7, 8, 2])
    R = np.diag([0.04, 0.04, 3e-4, 3e-4, 3e-4, 2.5e-3])
    ours = DroneEkf()
    u = (0.1, -0.2, 0.3, 0.05)
    z = rng.normal(0, 0.01, 6)

    def our_step():
        ours.propagate(u, 0.005)
        ours.correct_selected(ours.x[index] + z, index, R, angle_rows=(4,))

    ref = ExtendedKalmanFilter(dim_x=10, dim_z=6)
    ref.F = np.eye(10)
    ref.F[0:3, 3:6] = 0.005 * np.eye(3)  # constant velocity over 5 ms
    ref.Q = np.eye(10) * 1e-4
    ref.R = R
    H = np.zeros((6, 10))
    H[np.arange(6), index] = 1.0
    zc = z[:, None]

    def filterpy_step():
        ref.predict()
        ref.update(zc, lambda s: H, lambda s: H @ s)

    return (_median_us(our_step, repeats=15, number=400),
            _median_us(filterpy_step, repeats=15, number=400))


def bench_delayed_visual() -> tuple[float, int]:
    """add_visual_pose for a pose 150 ms older than the newest navdata (30 packets re-filtered)."""
    fl = generate_flight(FlightScript(duration=6.0), seed=1, process_noise_truth=Q_TRUTH)
    est = Estimator(process_noise=Q_TRUTH, known_map_scale=fl.script.map_scale)
    est.reset(position=np.array(fl.script.start[:3]), yaw=fl.script.start[3])
    t_cut = 5.0
    # Feed everything before t_cut in capture order (poses stop 0.3 s before the cut, so the last
    # 150 ms of navdata are buffered after the newest pose).
    items = [(t, 0, c) for t, c in fl.commands if t <= t_cut]
    items += [(n.t_capture, 1, n) for n in fl.navdata if n.t_capture <= t_cut]
    items += [(p.t_capture, 2, p) for _, p in fl.visual if p.t_capture < t_cut - 0.3]
    for t, kind, item in sorted(items, key=lambda a: (a[0], a[1])):
        if kind == 0:
            est.add_command(t, item)
        elif kind == 1:
            est.add_navdata(item)
        else:
            est.add_visual_pose(item)
    poses = [p for _, p in fl.visual]
    newest = est.state().t
    late = min(poses, key=lambda p: abs(p.t_capture - (newest - 0.15)))
    late = VisualPose(t_capture=newest - 0.15, position_map=late.position_map,
                      camera_to_map=late.camera_to_map, tracking=True, quality=1.0, source=late.source)
    est.state()  # everything buffered is applied: the pose below forces a re-filter
    n_buffered = sum(1 for n in fl.navdata if late.t_capture < n.t_capture <= t_cut)
    samples = []
    trials = [copy.deepcopy(est) for _ in range(60)]
    for i in range(0, 60, 10):  # 10 updates per CPU-time sample (the clock's resolution)
        t0 = time.process_time()
        for trial in trials[i:i + 10]:
            trial.add_visual_pose(late)
            trial.state()
        samples.append((time.process_time() - t0) / 10 * 1e6)
    if trial.accepted.get("world", 0) != est.accepted.get("world", 0) + 1:
        raise RuntimeError("bench_delayed_visual: the delayed pose was not applied")
    return statistics.median(samples), n_buffered


def bench_replay(minutes: float) -> tuple[float, float, dict]:
    duration = 60.0 * minutes
    # a long flight: the default set-points cycle, with an up/down start for the map scale
    base = FlightScript().setpoints
    setpoints = [(0.0, (0.0, 0.0, 1.0, 0.0)), (2.0, (0.0, 0.0, 1.8, 0.0)), (6.0, (0.0, 0.0, 0.8, 0.0)),
                 (10.0, (0.0, 0.0, 1.8, 0.0)), (14.0, (0.0, 0.0, 0.8, 0.0))]
    t = 18.0
    while t < duration:
        for _, target in base[1:]:
            setpoints.append((t, target))
            t += 7.0
    script = FlightScript(duration=duration, setpoints=tuple(setpoints))
    t0 = time.perf_counter()
    fl = generate_flight(script, seed=2, process_noise_truth=Q_TRUTH)
    t_gen = time.perf_counter() - t0
    est = Estimator(noise=fl.sensor_noise.measurement_noise(), process_noise=Q_TRUTH, frames_to_align=10)
    est.reset(position=np.array(script.start[:3]), yaw=script.start[3])
    t0, c0 = time.perf_counter(), time.process_time()
    res = replay(fl, est)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    truth = np.array([fl.truth_at(tt + 0.1) for tt in res.t])
    err = np.linalg.norm(res.predicted[:, :3] - truth[:, :3], axis=1)
    info = {"scale_rel_error": est.map_scale.scale / script.map_scale - 1.0,
            "position_rmse_m": float(np.sqrt(np.mean(err[res.t > 30.0] ** 2))),
            "world_poses_accepted": est.accepted.get("world", 0),
            "navdata_accepted": est.accepted.get("navdata", 0), "generation_s": t_gen, "wall_s": wall}
    return duration / cpu, cpu, info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--minutes", type=float, default=10.0, help="replayed flight length")
    args = parser.parse_args()
    step_us, filterpy_us = bench_step()
    delayed_us, n_buffered = bench_delayed_visual()
    factor, cpu, info = bench_replay(args.minutes)
    figures = {
        "step_us": round(step_us, 2),
        "filterpy_step_us": round(filterpy_us, 2),
        "step_vs_filterpy": round(step_us / filterpy_us, 3),
        "delayed_visual_update_us": round(delayed_us, 1),
        "delayed_visual_refiltered_packets": n_buffered,
        "replay_minutes": args.minutes,
        "replay_cpu_s": round(cpu, 2),
        "replay_wall_s": round(info["wall_s"], 2),
        "replay_realtime_factor": round(factor, 1),
        "replay_position_rmse_m": round(info["position_rmse_m"], 4),
        "replay_scale_rel_error": round(info["scale_rel_error"], 5),
    }
    if args.json:
        print(json.dumps(figures))
        return
    print(f"EKF navdata step (predict + 6-row gated Joseph update): {step_us:8.1f} us CPU (median)")
    print(f"filterpy ExtendedKalmanFilter predict + update (10x6):  {filterpy_us:8.1f} us CPU (median)")
    print(f"delayed visual update, 150 ms of 200 Hz navdata ({n_buffered} packets) re-filtered: "
          f"{delayed_us:8.1f} us CPU (median)")
    print(f"replay of a {args.minutes:g}-minute flight: {cpu:.2f} s CPU = {factor:.1f}x real time "
          f"({info['wall_s']:.2f} s wall; generation {info['generation_s']:.1f} s, not counted)")
    print(f"  position RMSE {info['position_rmse_m']:.3f} m, map scale error {100 * info['scale_rel_error']:+.2f} %, "
          f"{info['world_poses_accepted']} world poses, {info['navdata_accepted']} navdata packets")


if __name__ == "__main__":
    main()
