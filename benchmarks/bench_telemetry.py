"""CPU cost of MAVLink telemetry at the default stream rates (issue 6: at most 1% of one core).

Two measurements, each repeated and reported as the median; CPU time is read per thread
(``pthread_getcpuclockid``) for the tick thread's ``publish``/``poll_commands`` calls plus the
bridge's reader thread, so the benchmark's own ground-station sink is not counted:

- ``simulated``: 60 s of 30 Hz executive ticks driven by a fake clock as fast as possible; CPU
  time / 60 simulated seconds is the fraction of one core telemetry costs at the real tick rate.
- ``realtime``: 5 s of real 30 Hz ticks (sleeping between them); CPU time / 5 s, which also
  counts the reader thread's idle wake-ups.

Packets go to a loopback UDP socket that reads them (as a ground station would).

Usage: ``python benchmarks/bench_telemetry.py [--json] [--repeats N] [--realtime-runs N]``

Figures (2 shared vCPUs of a VM, other work running: load average 1.5-2; three invocations each,
old and new interleaved; real time = median of five 5 s runs, range in brackets):

=====================  ==================================  ==================================
                       before (6f674c6)                    after (a19c6b1)
=====================  ==================================  ==================================
real time, % of core   0.711 (0.69-0.90), 0.700, 0.767     0.431 (0.42-0.44), 0.410, 0.462
simulated, % of core   0.245, 0.205, 0.213                 0.112, 0.091, 0.136
simulated, µs / tick   82, 68, 71                          37, 30, 45
reader thread, %       0.025, 0.027, 0.030                 0.000, 0.000, 0.000
=====================  ==================================  ==================================

The real-time figure depends on what else the host runs, by up to 2x for the same code: in a
quieter spell (17:56 UTC) the same pair measured 1.42 / 1.25 % before and 0.86 / 0.77 % after
(an idle vCPU is descheduled between ticks and every tick starts on cold caches). Compare runs
taken together, not across sessions.

(The brief's earlier 1.08 / 0.90 / 0.97 % were single 5 s runs of the old code.) What the
profile showed and what changed: the real-time figure is ~4x the simulated one because each tick
wakes from a 33 ms sleep with cold caches, so the cost is the code a tick touches, not its
arithmetic. (1) The FRD export ran ~25 small numpy calls per 10 Hz tick (frame helpers, 3x3
products, triu indexing), ~40 % of a due tick's cold cost: now closed forms on floats
(`telemetry.export`). (2) pymavlink's ``msg.pack`` + ``MAVLink.send`` (header object, bytearrays, CRC object,
version checks) per frame: `telemetry.framing.Framer` frames the same bytes in ~half the time.
(3) The reader thread polled select() with a 0.2 s timeout: it now blocks until data or a
wake-up (socketpair), 0 wake-ups when idle. (4) The 4 Hz VFR_HUD woke the send path on ten extra
ticks a second: nearly due streams now share the 10 Hz ticks (`StreamSchedule`, early by at most
25 % of a period / 0.1 s, average rates exact). (5) Idle ticks (two in three) look before they
work: input waiting, announced fields changed, commands pending. Messages were already batched
into one datagram per tick and streams already ran on a next-due schedule. Tried and dropped:
building the stream frames from field tuples without pymavlink message objects (-5 %, not worth
a second encoder path).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import threading
import time

import cv2
import numpy as np

from labdrone.estimation.state import StateEstimate
from labdrone.telemetry import BridgeOptions, Health, LandedState, MavlinkBridge, Stage, VehicleSnapshot

TICK_HZ = 30.0


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


class WallClock:
    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0


_SINK_CODE = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
s.settimeout(0.5)
n = 0
while True:
    try:
        s.recv(65536)
        n += 1
    except socket.timeout:
        if sys.stdin.closed:
            break
"""


class Sink:
    """A ground station in its own process (so its work is not counted) that drains the packets."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _SINK_CODE], stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True
        )
        self.port = int(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()


def _snapshot(t: float, rng: np.random.Generator) -> VehicleSnapshot:
    x = np.zeros(10)
    x[:3] = [1.0 + 0.1 * np.sin(t), 0.5, 1.2]
    x[3:6] = rng.normal(0.0, 0.05, 3)
    x[6:9] = [0.02 * np.sin(3 * t), 0.03 * np.cos(3 * t), 0.2 * t]
    P = np.diag([0.01, 0.01, 0.004, 0.02, 0.02, 0.01, 1e-4, 1e-4, 4e-4, 1e-3])
    return VehicleSnapshot(
        t=t, estimate=StateEstimate(t, x, P, "object"), stage=Stage(3, "INSPECT"), armed=True,
        landed=LandedState.IN_AIR, battery=0.8, health=Health(tracker_enabled=True), instrument=0,
        named_values={"map_scale": 1.03, "trk_score": 0.92, "m_confuse": 0.2, "m_frustr": 0.1},
    )


def _thread_cpu(thread: threading.Thread) -> float:
    """CPU time (s) consumed so far by another thread of this process (Linux/POSIX)."""
    return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))


def bench_simulated(seconds: float = 60.0) -> tuple[float, float, int]:
    """(fraction of one core, µs per tick, MAVLink frames sent) for ``seconds`` of simulated ticks."""
    sink = Sink()
    clock = FakeClock()
    rng = np.random.default_rng(0)
    bridge = MavlinkBridge(clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{sink.port}"))
    n = int(seconds * TICK_HZ)
    snaps = [_snapshot(k / TICK_HZ, rng) for k in range(n)]  # built outside the timing
    reader = bridge.link._thread
    tick_cpu = 0.0
    reader0 = _thread_cpu(reader)
    for k, snap in enumerate(snaps):
        clock.t = k / TICK_HZ
        c0 = time.thread_time()
        bridge.publish(snap)
        bridge.poll_commands()
        tick_cpu += time.thread_time() - c0
    cpu = tick_cpu + _thread_cpu(reader) - reader0
    sent = bridge.stats().tx_packets
    bridge.close()
    sink.close()
    return cpu / seconds, cpu / n * 1e6, sent


def bench_realtime(seconds: float = 5.0) -> tuple[float, float]:
    """(fraction of one core of tick + reader threads, of the reader thread alone) over
    ``seconds`` of real 30 Hz ticks (sleep included)."""
    sink = Sink()
    clock = WallClock()
    rng = np.random.default_rng(1)
    bridge = MavlinkBridge(clock, options=BridgeOptions(url=f"udpout:127.0.0.1:{sink.port}"))
    snaps = [_snapshot(k / TICK_HZ, rng) for k in range(int(seconds * TICK_HZ) + 2)]
    reader = bridge.link._thread
    tick_cpu = 0.0
    reader0, t0 = _thread_cpu(reader), time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        c0 = time.thread_time()
        bridge.publish(snaps[min(k, len(snaps) - 1)])
        bridge.poll_commands()
        tick_cpu += time.thread_time() - c0
        k += 1
        time.sleep(max(0.0, t0 + k / TICK_HZ - time.monotonic()))
    reader_cpu = _thread_cpu(reader) - reader0
    elapsed = time.monotonic() - t0
    bridge.close()
    sink.close()
    return (tick_cpu + reader_cpu) / elapsed, reader_cpu / elapsed


def main() -> None:
    cv2.setNumThreads(1)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object figure -> value")
    parser.add_argument("--repeats", type=int, default=3, help="simulated runs (60 simulated s each)")
    parser.add_argument("--realtime-runs", type=int, default=5, help="real-time runs (5 s each)")
    args = parser.parse_args()
    sim = [bench_simulated() for _ in range(args.repeats)]
    real = [bench_realtime() for _ in range(args.realtime_runs)]
    totals = [r[0] for r in real]
    figures = {
        "simulated_core_fraction": statistics.median(s[0] for s in sim),
        "simulated_us_per_tick": statistics.median(s[1] for s in sim),
        "frames_per_simulated_s": statistics.median(s[2] for s in sim) / 60.0,
        "realtime_core_fraction": statistics.median(totals),
        "realtime_core_fraction_min": min(totals),
        "realtime_core_fraction_max": max(totals),
        "realtime_reader_core_fraction": statistics.median(r[1] for r in real),
    }
    if args.json:
        print(json.dumps(figures))
        return
    print(f"MAVLink telemetry at the default rates, 30 Hz ticks (medians: {args.repeats} simulated runs, "
          f"{args.realtime_runs} real-time runs)")
    print(f"  simulated: {figures['simulated_core_fraction'] * 100:.3f} % of one core "
          f"({figures['simulated_us_per_tick']:.0f} µs per tick, {figures['frames_per_simulated_s']:.0f} frames/s)")
    print(f"  real time: {figures['realtime_core_fraction'] * 100:.3f} % of one core (tick + reader threads; "
          f"runs {min(totals) * 100:.3f} .. {max(totals) * 100:.3f} %; reader alone "
          f"{figures['realtime_reader_core_fraction'] * 100:.4f} %)")
    print("  budget:    1.000 % of one core")


if __name__ == "__main__":
    main()
