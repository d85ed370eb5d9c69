"""The ground link under a hostile flood (loopback, bounded in time).

A second process floods the bridge's UDP port at ~19 000 datagrams/s: 40 % random bytes, 30 %
valid ground heartbeats, 20 % bit-flipped frames, 10 % COMMAND_LONGs with random ids and
parameters, all from one socket. Meanwhile a ground station on another socket sends its 1 Hz
heartbeats, and the tick loop runs at 30 Hz doing 12 ms of CPU work per tick (about what a
simulated mission tick costs) before `publish`. Without a parse budget the reader thread parsed
~6 000 frames/s and handled them in the tick, stretching the 33 ms tick to ~44 ms, and a paced
simulated flight fell to a third of real time; the verdict must stay "link alive" and the tick
period must hold.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink.dialects.v20 import development as mavlink2

from labdrone.telemetry import BridgeOptions, LandedState, MavlinkBridge, Stage, VehicleSnapshot
from labdrone.telemetry.ground_watch import MAV_TYPE_GCS, GroundLinkWatch
from labdrone.telemetry.link import PeerBudget

from .conftest import TICK_S, make_estimate

FLOOD_S = 8.0
TICK_CPU_S = 0.012

FLOODER = r"""
import os, random, socket, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import development as mavlink2
port, rate = int(sys.argv[1]), float(sys.argv[2])
rng = random.Random(1)
mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
def frame(kind):
    if kind == "hb":
        return mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    p = [rng.uniform(-1e6, 1e6) for _ in range(7)]
    return mav.command_long_encode(1, 1, rng.randrange(65536), rng.randrange(5), *p).pack(mav)
pool = []
for _ in range(4000):
    r = rng.random()
    if r < 0.4:
        pool.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    elif r < 0.7:
        pool.append(frame("hb"))
    elif r < 0.9:
        b = bytearray(frame(rng.choice(("hb", "cmd"))))
        k = rng.randrange(8 * len(b))
        b[k // 8] ^= 1 << (k % 8)
        pool.append(bytes(b))
    else:
        pool.append(frame("cmd"))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
print("ready", flush=True)
t0, n = time.monotonic(), 0
while True:
    due = int((time.monotonic() - t0) * rate)
    while n < due:
        try:
            s.sendto(pool[n % len(pool)], ("127.0.0.1", port))
        except OSError:
            pass
        n += 1
    time.sleep(0.0005)
"""


class WallClock:
    def now(self) -> float:
        return time.monotonic()


def _work(cpu_s: float) -> None:
    """Spend ``cpu_s`` of this thread's CPU time (wall time grows when other threads hold the GIL)."""
    end = time.thread_time() + cpu_s
    x = 0
    while time.thread_time() < end:
        for i in range(200):
            x += i * i


def _tick_loop(bridge, clock, seconds: float, gcs=None, port: int = 0) -> tuple[np.ndarray, int, float | None]:
    """30 Hz ticks for ``seconds``: 12 ms of work, publish, the link verdict; the ground station
    (if given) sends its heartbeat each second. Returns (tick periods, ticks judged lost, time of
    the ground station's newest heartbeat as the bridge saw it)."""
    gcs_mav = mavlink2.MAVLink(None, srcSystem=250, srcComponent=190)
    periods, lost_ticks = [], 0
    t0 = prev = next_hb = time.monotonic()
    while time.monotonic() - t0 < seconds:
        start = time.monotonic()
        if gcs is not None and start >= next_hb:
            gcs.sendto(gcs_mav.heartbeat_encode(MAV_TYPE_GCS, 8, 0, 0, 0).pack(gcs_mav), ("127.0.0.1", port))
            next_hb += 1.0
        _work(TICK_CPU_S)
        t = clock.now()
        bridge.publish(VehicleSnapshot(t=t, estimate=make_estimate(t), stage=Stage(3, "INSPECT"), armed=True,
                                       landed=LandedState.IN_AIR, instrument=0))
        lost_ticks += bridge.ground_link_lost(t)
        now = time.monotonic()
        periods.append(now - prev)
        prev = now
        time.sleep(max(0.0, start + TICK_S - time.monotonic()))
    return np.array(periods[1:]), lost_ticks, bridge._watch._last.get((250, 190))


def test_heartbeats_keep_the_link_alive_and_the_tick_period_holds_under_a_flood():
    clock = WallClock()
    bridge = MavlinkBridge(clock, options=BridgeOptions(url="udpin:127.0.0.1:0"))
    port = bridge.link.local_port
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    flooder = None
    try:
        quiet, _, _ = _tick_loop(bridge, clock, 3.0, gcs, port)  # the same loop on a quiet link
        flooder = subprocess.Popen([sys.executable, "-c", FLOODER, str(port), "19000"],
                                   stdout=subprocess.PIPE, text=True)
        assert flooder.stdout.readline().strip() == "ready"
        flooded, lost_ticks, last_gcs = _tick_loop(bridge, clock, FLOOD_S, gcs, port)
        end = clock.now()
    finally:
        if flooder is not None:
            flooder.kill()
            flooder.wait()
        gcs.close()
        bridge.close()
    st = bridge.stats()
    # The flood really came: > 50 000 datagrams refused unparsed in 8 s (19 000/s x 8 s x 70 %
    # with the first second's burst budget), and valid frames kept arriving from it.
    assert st.rx_not_mavlink + st.rx_over_budget > 50_000, st
    assert st.rx_packets > 1000, st
    assert lost_ticks == 0
    # the real ground station's own heartbeats got through (one a second; allow one lost and a tick)
    assert last_gcs is not None and end - last_gcs < 2.0 + TICK_S
    # The tick period holds: the flooded median within 15 % of the quiet one's (the same loop
    # on the same machine a moment before: other load on a shared machine is not the flood's).
    # Without the parse budget it was 44 ms against 34 ms (+30 %); with it +0-11 % on a 2-core
    # machine with a load of 9 (each datagram still costs an interpreter-lock hand-over).
    assert np.median(flooded) <= 1.15 * np.median(quiet), (
        f"median tick {1e3 * np.median(flooded):.1f} ms flooded, {1e3 * np.median(quiet):.1f} ms quiet")


class FakeTime:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_peer_budget_caps_each_peer_and_the_total_and_forgets_the_oldest_peer():
    now = FakeTime()
    budget = PeerBudget(rate=500.0, burst=1000.0, total_rate=2000.0, max_peers=3, clock=now)
    assert sum(budget.take("flood") for _ in range(1500)) == 1000  # the burst, no time passed
    now.t += 1.0
    assert sum(budget.take("flood") for _ in range(1500)) == 500  # then the sustained rate
    assert budget.take("gcs")  # another peer has its own bucket
    for peer in ("a", "b", "c"):  # three more peers: "flood" was heard longest ago, forgotten
        budget.take(peer)
    assert "flood" not in budget._buckets and len(budget._buckets) == 3
    # the shared bucket: 4000 at once, then 2000/s whatever the number of peers
    spoof = PeerBudget(rate=500.0, burst=1000.0, total_rate=2000.0, max_peers=64, clock=now)
    taken = sum(spoof.take(("10.0.0.1", port)) for port in range(10_000))
    assert taken == 4000
    now.t += 0.5
    assert sum(spoof.take(("10.0.0.1", port)) for port in range(10_000, 12_000)) == 1000


def test_ground_watch_keeps_the_newest_heartbeat_of_a_bounded_set_of_stations():
    watch = GroundLinkWatch(timeout_s=5.0, max_sources=4)
    for k in range(100):  # spoofed system ids
        watch.heartbeat((k, 190), 10.0 + 0.01 * k)
    assert len(watch._last) == 4
    assert watch.last_heartbeat() == 10.99
    assert not watch.lost(15.9) and watch.lost(16.0)
    assert watch.heartbeat((255, 190), 12.0)  # a new station
    assert not watch.heartbeat((255, 190), 11.0)  # an older stamp does not move the newest back
    assert watch.last_heartbeat() == 12.0


def _heartbeat_frames(system: int, n: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=190)
    return b"".join(mav.heartbeat_encode(MAV_TYPE_GCS, 8, 0, 0, 4).pack(mav) for _ in range(n))


def test_a_tcp_client_flooding_is_read_at_its_byte_budget_losing_nothing_and_others_keep_up():
    """tcpin with a 64 KiB/s budget per client: a client that sends 256 KiB of heartbeats at once
    has at most its burst + rate x t + one 16 KiB read parsed at any time (the rest waits in the kernel,
    TCP's flow control holding the sender), and once the budget has caught up every frame it sent
    has arrived, none lost; a second client's 10 Hz heartbeats all arrive within 0.2 s meanwhile;
    a connection over ``max_tcp_clients`` is closed at once and counted."""
    import threading

    from labdrone.telemetry.link import Link, StreamBudget, parse_endpoint

    rate = burst = 65536.0
    link = Link(parse_endpoint("tcpin:127.0.0.1:0"), stream_budget=StreamBudget(rate=rate, burst=burst),
                max_tcp_clients=2, queue_size=100_000)
    flood_frames = _heartbeat_frames(200, 1)
    n_flood = 262144 // len(flood_frames)
    flood = socket.create_connection(("127.0.0.1", link.local_port))
    gcs = socket.create_connection(("127.0.0.1", link.local_port))
    counts = {200: 0, 201: 0}
    late = []
    try:
        deadline = time.monotonic() + 2.0
        while len(link._tcp_clients) < 2:
            assert time.monotonic() < deadline, "the two clients were not accepted"
            time.sleep(0.01)
        extra = socket.create_connection(("127.0.0.1", link.local_port))
        extra.settimeout(2.0)
        assert extra.recv(1) == b""  # closed at once: two clients are served
        extra.close()
        assert link.stats().rx_tcp_refused == 1
        sender = threading.Thread(target=flood.sendall, args=(_heartbeat_frames(200, n_flood),), daemon=True)
        t0 = time.monotonic()
        sender.start()
        gcs_frame = _heartbeat_frames(201, 1)
        next_beat, sent_beats, worst_excess = t0, [], 0.0
        while counts[200] < n_flood and time.monotonic() < t0 + 8.0:
            now = time.monotonic()
            if now >= next_beat and len(sent_beats) < 30:
                gcs.sendall(gcs_frame)
                sent_beats.append(now)
                next_beat += 0.1
            for m in link.receive(limit=100_000):
                counts[m.get_srcSystem()] += 1
                if m.get_srcSystem() == 201:
                    late.append(time.monotonic() - sent_beats[counts[201] - 1])
            parsed = counts[200] * len(flood_frames)
            worst_excess = max(worst_excess, parsed - (burst + rate * (time.monotonic() - t0) + 16384))
            time.sleep(0.005)
        elapsed = time.monotonic() - t0
        stats = link.stats()
    finally:
        link.close()
        flood.close()
        gcs.close()
    # 256 KiB at 64 KiB/s after a 64 KiB burst: ~3 s; 8 s is the bound for a loaded machine.
    assert counts[200] == n_flood, (counts, elapsed)  # nothing lost
    assert elapsed >= (n_flood * len(flood_frames) - burst) / rate - 0.25, elapsed  # it was held to the rate
    assert worst_excess <= 0.0, worst_excess
    assert stats.rx_tcp_throttled > 0 and stats.rx_bad == 0
    assert counts[201] == len(sent_beats) and max(late) < 0.2, (counts, max(late, default=None))
