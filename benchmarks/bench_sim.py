"""Simulator benchmark: frame rendering time and a 120 s flight's wall time.

    python benchmarks/bench_sim.py            # readable figures
    python benchmarks/bench_sim.py --json     # one JSON object: figure -> value

Figures (issue 3 "Done when"): one 640x360 front frame renders in <= 5 ms; a 120 s flight with the
front camera at 30 fps simulates in <= 20 s of wall time (>= 6x real time); the ground truth it
keeps (MB per simulated minute). Single OpenCV thread.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

import cv2
import numpy as np

from labdrone.drone.sim import SimDrone
from labdrone.drone.sim.render import Renderer
from labdrone.drone.types import Command
from labdrone.geometry import concat, pose_to_transform
from labdrone.lab import default_lab_path, load_lab


def _poses(lab, camera, n=60, seed=0):
    """Camera poses along plausible mission views: towards the instruments, the teacher, the room."""
    rng = np.random.default_rng(seed)
    cam = lab.camera(camera)
    out = []
    for _ in range(n):
        pos = np.array([rng.uniform(-0.5, 4.5), rng.uniform(-2.0, 2.0), rng.uniform(0.8, 2.0)])
        body = pose_to_transform(pos, rng.normal(0, 0.05), rng.normal(0, 0.05), rng.uniform(-math.pi, math.pi))
        out.append(concat(cam.camera_to_body, body))
    return out


def bench_render(lab, renderer, camera, repeats=5):
    poses = _poses(lab, camera)
    for p in poses[:5]:
        renderer.render(camera, p)  # warm up
    times = []
    for p in poses:
        t0 = time.perf_counter()
        for _ in range(repeats):
            renderer.render(camera, p, t=1.0)
        times.append((time.perf_counter() - t0) / repeats * 1e3)
    return statistics.median(times), max(times)


def _goto(drone, goal):
    def command(_t):
        s = drone.truth.at(drone.t)
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        dx, dy = goal[0] - s.position[0], goal[1] - s.position[1]
        ex, ey = c * dx + sn * dy, -sn * dx + c * dy
        vx = c * s.velocity[0] + sn * s.velocity[1]
        vy = -sn * s.velocity[0] + c * s.velocity[1]
        eyaw = (goal[3] - s.yaw + math.pi) % (2 * math.pi) - math.pi
        return Command(pitch=float(np.clip(0.5 * ex - 0.8 * vx, -0.4, 0.4)),
                       roll=float(np.clip(-(0.5 * ey - 0.8 * vy), -0.4, 0.4)),
                       gaz=float(np.clip(goal[2] - s.position[2], -1, 1)), yaw=float(np.clip(eyaw, -0.6, 0.6)))
    return command


def bench_flight(lab, duration=120.0):
    """A mission-like 120 s flight driven at the executive's 30 Hz tick, fetching every front frame."""
    drone = SimDrone(lab, seed=1)
    plan = [(0.0, None), (1.0, "takeoff"), (6.0, (2.5, 0.6, 1.05, 0.0)), (30.0, (4.05, 0.9, 1.05, 0.0)),
            (60.0, (3.0, 0.0, 1.3, 2.0)), (80.0, (2.0, -1.2, 1.2, -1.57)), (100.0, (0.0, 0.0, 1.6, 0.0)),
            (114.0, "land")]
    frames = navdata = poses = 0
    t, dt, step = 0.0, 1.0 / 30.0, 0
    command = None
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while t < duration - 1e-9:
        t = (step + 1) * dt
        step += 1
        for t_at, what in plan:
            if abs(t - t_at) < dt / 2:
                if what == "takeoff":
                    drone.takeoff()
                elif what == "land":
                    drone.land()
                    command = None
                elif what is not None:
                    command = _goto(drone, what)
        drone.send(command(t) if command else Command.hover_command())
        drone.step_to(t)
        navdata += len(drone.poll_navdata())
        poses += len(drone.poll_visual_poses())
        if drone.latest_frame() is not None:
            frames += 1
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return {"wall_s": wall, "cpu_s": cpu, "frames": frames, "navdata": navdata, "poses": poses,
            "collisions": len(drone.truth.events_of("collision")), "truth_bytes": drone.truth.nbytes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    lab = load_lab(default_lab_path())
    renderer = Renderer(lab)
    front_med, front_max = bench_render(lab, renderer, "front")
    bottom_med, bottom_max = bench_render(lab, renderer, "bottom")
    flight = bench_flight(lab)
    figures = {
        "render_front_640x360_median_ms": round(front_med, 3),
        "render_front_640x360_max_ms": round(front_max, 3),
        "render_bottom_320x240_median_ms": round(bottom_med, 3),
        "flight_120s_front_30fps_wall_s": round(flight["wall_s"], 2),
        "flight_real_time_factor": round(120.0 / flight["wall_s"], 2),
        "flight_120s_front_30fps_cpu_s": round(flight["cpu_s"], 2),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "flight_frames_delivered": flight["frames"],
        "flight_navdata_delivered": flight["navdata"],
        "flight_slam_poses": flight["poses"],
        "flight_collisions": flight["collisions"],
        "flight_truth_mb_per_min": round(flight["truth_bytes"] / 1e6 / 2.0, 3),
    }
    if args.json:
        print(json.dumps(figures))
        return
    print("LabDrone simulator benchmark (1 OpenCV thread)")
    print(f"  front 640x360 render   median {front_med:6.2f} ms   max {front_max:6.2f} ms   (target <= 5 ms)")
    print(f"  bottom 320x240 render  median {bottom_med:6.2f} ms   max {bottom_max:6.2f} ms")
    print(f"  120 s flight, front camera 30 fps: {flight['wall_s']:.2f} s wall = "
          f"{120.0 / flight['wall_s']:.1f}x real time   (target <= 20 s, >= 6x)")
    print(f"    process CPU time {flight['cpu_s']:.2f} s (wall time includes other processes' share; "
          f"1-min load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    print(f"    delivered: {flight['frames']} frames, {flight['navdata']} navdata, {flight['poses']} SLAM poses; "
          f"collisions: {flight['collisions']}")
    print(f"    ground truth held: {flight['truth_bytes'] / 1e6:.2f} MB for 120 s "
          f"({flight['truth_bytes'] / 1e6 / 2.0:.2f} MB per simulated minute, numpy columns)")


if __name__ == "__main__":
    main()
