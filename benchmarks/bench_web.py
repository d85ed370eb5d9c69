"""The web page's costs (`labdrone.executive.web`): latency, CPU, and what it does to the tick.

Measurements, on the simulator's own front-camera frames (640x360 grey, the oscilloscope in view):

- ``latency``: frame hand-over by the tick thread's `FrameTap` (the frame listener, called as soon
  as the executive has the frame) to the page connection: ``sent`` when the hub's ``send_bytes``
  returned (bytes in the socket), ``received`` when a WebSocket client in another process has the
  whole message (both on CLOCK_MONOTONIC); median and 95th percentile over ~10 s at 30 fps. The
  goal is a median <= 50 ms.
- ``cpu``: the process CPU the page costs at 30 fps (a feeder thread standing in for the tick:
  it copies the frame and hands it over) with 0, 1 and 10 watchers (clients in another process,
  their CPU not counted), minus the feeder alone with no server: % of one core; and the JPEG
  encode time per frame.
- ``tick``: a real simulated session of ``trees/student_mission.xml`` waiting
  on the pad, paced to the wall clock at 30 Hz: tick-period jitter (std, 95th/99th percentile of
  |period - 33.3 ms|, max) and the tick's busy time, without the web page (no frames rendered:
  nobody asked) and with the page and 1 and 10 watchers (every frame rendered, handed over).

Usage: ``python benchmarks/bench_web.py [--json] [--seconds S]``

Figures (08:19 UTC, 2 shared vCPUs, load average 8.8 from other work; 10 s each):

===============================================================  ===============================
hand-over -> bytes in the socket (median / p95)                  1.2 / 6.0 ms
hand-over -> received by a client process (median / p95)         1.3 / 5.0 ms  (goal <= 50 ms)
JPEG encode, 640x360 grey, quality 80 (median)                   0.53 ms
CPU at 30 fps, 0 / 1 / 10 watchers (% of one core)               0.6 / 2.7 / 3.5
tick jitter std, no page / page + 1 / page + 10 watchers         4.9 / 4.8 / 5.9 ms
tick jitter p99, same                                            11.5 / 18.3 / 17.6 ms
tick busy (median), same; of which the web taps                  0.57 / 9.0 / 11.4 ms; 0.16 ms
===============================================================  ===============================

The JPEG is made once per frame whatever the number of watchers, so ten cost little more than
one. The tick's busy time with the page is the simulator rendering every camera frame (without a
listener nobody asks for frames while the drone waits on the pad); the taps themselves (a frame
copy, the snapshot) take 0.16 ms. The jitter is the shared machine's: the same without the page.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TREE = ROOT / "labdrone" / "trees" / "student_mission.xml"
FPS = 30.0

_CLIENT = r"""
import asyncio, json, struct, sys, time
import aiohttp
url, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
async def one(s, k, out):
    async with s.ws_connect(url + "ws", max_msg_size=0) as ws:
        await ws.send_json({"op": "hello", "token": None})
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msg = await ws.receive(timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if msg.type == aiohttp.WSMsgType.BINARY:
                if k == 0:
                    h = struct.unpack(">I", msg.data[:4])[0]
                    out.append((json.loads(msg.data[4:4 + h])["seq"], time.monotonic()))
            elif msg.type != aiohttp.WSMsgType.TEXT:
                break
async def main():
    out = []
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as s:
        await asyncio.gather(*(one(s, k, out) for k in range(n)))
    print(json.dumps(out))
asyncio.run(main())
"""


def sim_frames(n: int = 60) -> list[np.ndarray]:
    """Front-camera frames of the simulator hovering in front of the oscilloscope."""
    from labdrone.drone.types import CameraId
    from labdrone.executive.session import open_session

    session = open_session("sim")
    drone = session.services.drone
    frames, t = [], 0.0
    drone.select_camera(CameraId.FRONT)
    while len(frames) < n and t < 30:
        t += 1 / FPS
        drone.step_to(t)
        f = drone.latest_frame()
        if f is not None:
            frames.append(f.image.copy())
    session.close()
    return frames


def start_hub(*, max_watchers: int = 50):
    """A live-mode hub without a mission (frames only) and its server on a free loopback port."""
    from labdrone.executive.web.access import AccessControl
    from labdrone.executive.web.handover import Mailbox
    from labdrone.executive.web.server import PageInfo, WebHub, WebServer

    frames, states = Mailbox(), Mailbox()
    access = AccessControl(control_timeout_s=300, max_connections=max_watchers, monotonic=time.monotonic,
                           unix_time=time.time)
    hub = WebHub(info=PageInfo("live", "bench", ("oscilloscope",), 20.0, 0), svg=None, frames=frames,
                 states=states, access=access, channel=None, secret=None)
    return frames, WebServer(hub, host="127.0.0.1", port=0).start()


class Feeder:
    """A 30 Hz thread standing in for the tick: each period, one frame copied and handed over."""

    def __init__(self, box, images: list[np.ndarray]) -> None:
        from labdrone.executive.web.state import FrameItem

        self._item = FrameItem
        self.box, self.images = box, images
        self.handed: dict[int, float] = {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        k, t0 = 0, time.monotonic()
        while not self._stop.is_set():
            k += 1
            image = self.images[k % len(self.images)]
            now = time.monotonic()
            self.handed[k] = now
            corners = np.array([[280.0, 90], [420, 90], [420, 180], [280, 180]])
            if self.box is not None:
                self.box.put(self._item(k / FPS, k, "front", image.copy(), corners, "INSPECT", "oscilloscope", now))
            else:
                image.copy()
            delay = t0 + k / FPS - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def start(self) -> "Feeder":
        self.thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.thread.join()


def clients(url: str, n: int, seconds: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _CLIENT, url, str(n), str(seconds)], stdout=subprocess.PIPE,
                            text=True)


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


def bench_latency(images, seconds: float) -> dict:
    box, server = start_hub()
    feeder = Feeder(box, images).start()
    proc = clients(server.url, 1, seconds)
    received = json.loads(proc.communicate(timeout=seconds + 60)[0])
    feeder.stop()
    sent = list(server.hub.stats().latency_s)
    encode = list(server.hub.stats().encode_s)
    server.stop()
    recv = [t - feeder.handed[seq] for seq, t in received[int(FPS):] if seq in feeder.handed]  # after 1 s warm-up
    return {"frames_received": len(received), "sent_median_ms": 1e3 * statistics.median(sent),
            "sent_p95_ms": 1e3 * pct(sent, 0.95), "received_median_ms": 1e3 * statistics.median(recv),
            "received_p95_ms": 1e3 * pct(recv, 0.95), "jpeg_encode_median_ms": 1e3 * statistics.median(encode)}


def bench_cpu(images, seconds: float) -> dict:
    def cpu_share(run) -> float:
        c0, w0 = time.process_time(), time.monotonic()
        run()
        return 100.0 * (time.process_time() - c0) / (time.monotonic() - w0)

    feeder = Feeder(None, images).start()
    alone = cpu_share(lambda: time.sleep(seconds))
    feeder.stop()
    out = {"feeder_alone_pct": alone}
    for n in (0, 1, 10):
        box, server = start_hub()
        feeder = Feeder(box, images).start()
        proc = clients(server.url, n, seconds + 2) if n else None
        time.sleep(1.5)  # connections up
        share = cpu_share(lambda: time.sleep(seconds))
        if proc is not None:
            proc.communicate(timeout=seconds + 60)
        feeder.stop()
        stats = server.hub.stats()
        server.stop()
        out[f"watchers_{n}_pct"] = share - alone
        out[f"watchers_{n}_frames_sent"] = stats.frames_sent
    return out


def bench_tick(seconds: float) -> dict:
    from labdrone.behaviours.registry import drone_registry
    from labdrone.bt.blackboard import Blackboard
    from labdrone.bt.builder import load_tree
    from labdrone.executive.mission_session import MissionSetup, mission_entries
    from labdrone.executive.runner import Runner
    from labdrone.executive.session import open_session
    from labdrone.executive.web import attach_web

    def session_run(web: bool, watchers: int) -> dict:
        os.environ.setdefault("LABDRONE_WEB_SECRET", "bench-secret-bench-secret")
        session = open_session("sim", mission=MissionSetup(web="127.0.0.1:0" if web else None), realtime=True)
        mission = session.services.mission
        mission.blackboard = Blackboard()
        for key, value in mission_entries(mission).items():
            mission.blackboard.set(key, value)
        registry = drone_registry()
        tree = load_tree(str(TREE), registry=registry, services=session.services, blackboard=mission.blackboard)
        live = attach_web("127.0.0.1:0", session=session, tree=tree, registry=registry, out=io.StringIO()) if web else None
        starts, ends, taps = [], [], []
        if live is not None:  # the taps' own cost on the tick thread (the rest of busy is rendering)
            frame_tap, state_tap = live.frame_tap, live.state_tap

            def timed_frame(frame, view):
                c = time.perf_counter()
                frame_tap(frame, view)
                taps.append(time.perf_counter() - c)

            def timed_state(t):
                c = time.perf_counter()
                state_tap(t)
                taps.append(time.perf_counter() - c)

            live.frame_tap = timed_frame
            session.after_tick[session.after_tick.index(state_tap)] = timed_state
        session.before_tick.insert(0, lambda t: starts.append(time.perf_counter()))
        session.after_tick.append(lambda t: ends.append(time.perf_counter()))
        runner = Runner(tree.root, services=session.services, before_tick=session.before_tick,
                        after_tick=session.after_tick, max_time=seconds + 8)
        thread = threading.Thread(target=runner.run, daemon=True)
        thread.start()
        proc = clients(live.url, watchers, seconds + 4) if web and watchers else None
        thread.join()
        if proc is not None:
            proc.communicate(timeout=60)
        session.close()
        n0 = int(4 * FPS)  # after the first 4 s (start-up, connections)
        s = starts[n0:]
        periods = [b - a for a, b in zip(s, s[1:])]
        dev = [abs(p - 1 / FPS) for p in periods]
        busy = [e - b for b, e in zip(starts[n0:], ends[n0:])]
        return {"period_median_ms": 1e3 * statistics.median(periods), "jitter_std_ms": 1e3 * statistics.pstdev(periods),
                "jitter_p95_ms": 1e3 * pct(dev, 0.95), "jitter_p99_ms": 1e3 * pct(dev, 0.99),
                "jitter_max_ms": 1e3 * max(dev), "busy_median_ms": 1e3 * statistics.median(busy),
                "taps_median_ms": 1e3 * statistics.median(taps) if taps else 0.0,
                "taps_p99_ms": 1e3 * pct(taps, 0.99) if taps else 0.0,
                "late_ticks": sum(p > 2 / FPS for p in periods)}

    return {"no_web": session_run(False, 0), "web_1_watcher": session_run(True, 1),
            "web_10_watchers": session_run(True, 10)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each measurement (default 10 s)")
    args = parser.parse_args()
    import cv2

    cv2.setNumThreads(1)
    images = sim_frames()
    result = {"frame": list(images[0].shape), "latency": bench_latency(images, args.seconds),
              "cpu": bench_cpu(images, args.seconds), "tick": bench_tick(args.seconds),
              "load_average": os.getloadavg()[0]}
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    lat, cpu = result["latency"], result["cpu"]
    print(f"frame {result['frame']}, load average {result['load_average']:.1f}")
    print(f"latency hand-over -> sent: median {lat['sent_median_ms']:.1f} ms, p95 {lat['sent_p95_ms']:.1f} ms")
    print(f"latency hand-over -> received by a client: median {lat['received_median_ms']:.1f} ms, "
          f"p95 {lat['received_p95_ms']:.1f} ms (goal <= 50 ms median); JPEG {lat['jpeg_encode_median_ms']:.2f} ms")
    for n in (0, 1, 10):
        print(f"CPU at 30 fps, {n:2d} watchers: {cpu[f'watchers_{n}_pct']:.1f} % of one core")
    for name, t in result["tick"].items():
        print(f"tick {name:16s} period {t['period_median_ms']:.1f} ms, jitter std {t['jitter_std_ms']:.2f} ms, "
              f"p95 {t['jitter_p95_ms']:.2f} ms, p99 {t['jitter_p99_ms']:.2f} ms, max {t['jitter_max_ms']:.1f} ms; "
              f"busy {t['busy_median_ms']:.2f} ms (web taps {t['taps_median_ms']:.3f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
