"""The AR.Drone 2.0 emulator as its own process, as a lab operator starts it."""

from __future__ import annotations

import random
import socket
import subprocess
import sys
import time

import pytest

from labdrone.drone.ardrone2.truth_channel import TRUTH_PORT_OFFSET


def free_port_base() -> int:
    """A navdata port whose emulator layout (navdata UDP, video TCP +1, AT UDP +2, FTP TCP -3,
    truth TCP +4) is free on loopback now."""
    for _ in range(50):
        base = random.randint(20000, 60000)
        layout = ((base, socket.SOCK_DGRAM), (base + 1, socket.SOCK_STREAM), (base + 2, socket.SOCK_DGRAM),
                  (base - 3, socket.SOCK_STREAM), (base + TRUTH_PORT_OFFSET, socket.SOCK_STREAM))
        socks = []
        try:
            for port, kind in layout:
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free loopback port layout for the emulator")


@pytest.fixture
def emulator(tmp_path):
    """The emulator process (seed 0) on a free port layout; yields its port base."""
    base = free_port_base()
    log = tmp_path / "emulator.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "labdrone.drone.ardrone2.emulator", "--port-base", str(base),
                                 "--host", "127.0.0.1", "--seed", "0"], stdout=out, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 60.0
        while "AR.Drone 2.0 emulator on" not in log.read_text() and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.2)  # waiting for another process to bind its ports (no clock of ours to step)
        assert "ground truth tcp" in log.read_text(), log.read_text()
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
